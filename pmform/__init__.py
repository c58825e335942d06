"""pmform: formation control with obstacle avoidance for teams of robots, on pymunk.

>>> import pmform
>>> sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
>>> sc.n_agents, sc.leader
(4, 3)

Importing ``pmform`` is cheap: each public name is loaded from its module on first use
(PEP 562), so ``import pmform.scenario`` does not load pymunk or Numba.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from typing import TYPE_CHECKING

from .version import __version__ as __version__

if TYPE_CHECKING:  # hints only
    from collections.abc import Sequence
    from importlib.machinery import ModuleSpec
    from types import ModuleType
    from typing import Any

_HOME = {
    "PAPER_SCENARIO": "scenario", "Scenario": "scenario", "load_scenario": "scenario",
    "ScenarioError": "errors", "PmformError": "errors", "ScriptError": "errors",
    "OutputError": "errors", "RunFolderError": "errors",
    "SweepError": "errors", "InputError": "errors",
    "AddObstacle": "sim.events", "Event": "sim.events", "MoveObstacle": "sim.events",
    "RemoveObstacle": "sim.events", "SetFormation": "sim.events", "SetGains": "sim.events",
    "SetGoal": "sim.events",
    "Result": "output.result", "Controller": "sim.script", "Script": "sim.script",
    "View": "sim.script", "simulate": "sim.loop", "simulate_many": "sim.packed",
    "CheckReport": "scenario.stability",
    "check": "scenario.stability", "SweepSpec": "sweeps", "sweep": "sweeps",
}
"""Every public name and the module it lives in."""

_MODULES = {
    "graph": "core.graph", "formation": "core.formation", "potentials": "core.potentials",
    "motion": "core.motion", "theory": "core.theory", "modes": "core.modes",
    "contacts": "core.contacts", "stability": "scenario.stability", "result": "output.result",
    "metrics": "output.metrics", "render": "output.render", "folders": "output.folders",
    "world": "sim.world", "kernels": "sim.kernels", "control": "sim.control",
    "events": "sim.events", "script": "sim.script", "testing": "testing", "errors": "errors",
    "planar": "core.planar", "proximity": "sim.proximity", "executors": "sweeps.executors",
    "fields": "scenario.fields", "kinds": "core.kinds", "laws": "core.laws",
}
"""Short names of the modules: as attributes (``pmform.render.render_frames``, ``from pmform
import graph``) and as the module paths of the flat layout before the subpackages
(``from pmform.events import Event`` imports ``pmform.sim.events``)."""


class _ShortNames(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports ``pmform.<short name>`` as the module it names in :data:`_MODULES`."""

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        package, _, short = fullname.partition(".")
        if package == __name__ and short in _MODULES:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        return importlib.import_module(f".{_MODULES[spec.name.partition('.')[2]]}", __name__)

    def exec_module(self, module: ModuleType) -> None:
        """The module was executed under its own name already."""


sys.meta_path.append(_ShortNames())

__all__ = ["PAPER_SCENARIO", "AddObstacle", "CheckReport", "Controller", "Event", "InputError",
           "MoveObstacle",
           "OutputError", "PmformError", "RemoveObstacle", "Result", "RunFolderError",
           "Scenario", "ScenarioError", "ScriptError", "Script", "SetFormation", "SetGains",
           "SetGoal", "SweepError", "SweepSpec", "View", "check", "load_scenario", "simulate",
           "simulate_many", "sweep", "testing"]


def __getattr__(name: str) -> Any:
    if name in _HOME:
        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    elif name in _MODULES:
        value = importlib.import_module(f".{_MODULES[name]}", __name__)
    else:
        raise AttributeError(f"module 'pmform' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if TYPE_CHECKING:  # what static checkers and IDEs see
    from . import testing
    from .errors import (
        InputError,
        OutputError,
        PmformError,
        RunFolderError,
        ScenarioError,
        ScriptError,
        SweepError,
    )
    from .output.result import Result
    from .scenario import PAPER_SCENARIO, Scenario, load_scenario
    from .scenario.stability import CheckReport, check
    from .sim.events import (
        AddObstacle,
        Event,
        MoveObstacle,
        RemoveObstacle,
        SetFormation,
        SetGains,
        SetGoal,
    )
    from .sim.loop import simulate
    from .sim.packed import simulate_many
    from .sim.script import Controller, Script, View
    from .sweeps import SweepSpec, sweep
