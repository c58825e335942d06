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
import sys
import types
from typing import TYPE_CHECKING

__version__ = "0.1.0"

_HOME = {
    "PAPER_SCENARIO": "scenario", "Scenario": "scenario", "load_scenario": "scenario",
    "ScenarioError": "errors", "PmformError": "errors", "ScriptError": "errors",
    "OutputError": "errors", "RunFolderError": "errors",
    "AddObstacle": "events", "Event": "events", "MoveObstacle": "events",
    "RemoveObstacle": "events", "SetFormation": "events", "SetGains": "events",
    "SetGoal": "events",
    "Result": "result", "Controller": "script", "Script": "script", "View": "script",
    "simulate": "simulate", "CheckReport": "stability", "check": "stability",
    "SweepSpec": "sweep", "sweep": "sweep",
}
"""Every public name and the module it lives in."""

__all__ = ["PAPER_SCENARIO", "AddObstacle", "CheckReport", "Controller", "Event", "MoveObstacle",
           "OutputError", "PmformError", "RemoveObstacle", "Result", "RunFolderError",
           "Scenario", "ScenarioError", "ScriptError", "Script", "SetFormation", "SetGains",
           "SetGoal", "SweepSpec", "View", "check", "load_scenario", "simulate", "sweep",
           "testing"]


class _Package(types.ModuleType):
    """``pmform.simulate`` and ``pmform.sweep`` name functions that live in modules of the
    same names; importing those modules must not replace the functions by the modules."""

    def __setattr__(self, name: str, value) -> None:
        if name in ("simulate", "sweep") and isinstance(value, types.ModuleType):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    if name in _HOME:
        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    if name == "testing":
        return importlib.import_module(".testing", __name__)
    raise AttributeError(f"module 'pmform' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if TYPE_CHECKING:  # what static checkers and IDEs see
    from . import testing
    from .errors import OutputError, PmformError, RunFolderError, ScenarioError, ScriptError
    from .events import (
        AddObstacle,
        Event,
        MoveObstacle,
        RemoveObstacle,
        SetFormation,
        SetGains,
        SetGoal,
    )
    from .result import Result
    from .scenario import PAPER_SCENARIO, Scenario, load_scenario
    from .script import Controller, Script, View
    from .simulate import simulate
    from .stability import CheckReport, check
    from .sweep import SweepSpec, sweep
