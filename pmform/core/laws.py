"""Control laws: the registry (``control.mode``).

A control law turns the state of the team into the inputs of every agent once per control
period; the built-in ones are the report's switching scheme (``"paper"``, §IV) and the
blended second-order law (``"blended"``). Each is a :class:`ControlLaw`: a name, a one-line
summary, the scenario keys it brings to ``[control]``, and its ``inputs`` function, given
as the function itself or as ``"module:function"``, imported when a run first needs it (so
the scenario layer can check a mode without loading the simulation). The function's
interface is :class:`pmform.sim.laws.LawInputs`; ``docs/extending.md`` shows a new law
in one file. This room imports nothing of pmform above ``pmform.core``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .registry import NumberKey, Registry

__all__ = ["FILTERS", "LAWS", "ControlLaw", "NumberKey", "SafetyFilter"]


@dataclass(frozen=True)
class ControlLaw:
    """One control law, selected by ``control.mode = name``.

    Parameters
    ----------
    name : str
    summary : str
        One line for ``pmform keys`` (cite the section or paper).
    inputs : callable or str
        ``inputs(controller, x, v, near, anyone) -> (u, modes)`` (see
        :class:`pmform.sim.laws.LawInputs`), or ``"module:function"`` naming it.
    keys : dict of str to NumberKey
        The law's own scenario keys, added to ``[control]``; read them in ``inputs`` from
        ``controller.params.options``.
    """

    name: str
    summary: str
    inputs: Callable[..., Any] | str
    keys: dict[str, NumberKey] = field(default_factory=dict)

    def function(self) -> Callable[..., Any]:
        """The ``inputs`` function, imported on first use when given by name."""
        if callable(self.inputs):
            return self.inputs
        module, _, name = self.inputs.partition(":")
        return getattr(importlib.import_module(module), name)


LAWS: Registry[ControlLaw] = Registry("control.mode")
"""Every registered control law by name (the built-in ones first)."""

LAWS.register(ControlLaw("paper", "switching planner (§IV)",
                         "pmform.sim.laws.switching:inputs"))
LAWS.register(ControlLaw("blended", "consensus + potential force",
                         "pmform.sim.laws.blended:inputs"))


@dataclass(frozen=True)
class SafetyFilter(ControlLaw):
    """A filter of every law's inputs, selected by ``control.safety = name``: ``inputs`` is
    ``filter(controller, x, v, u) -> u``, applied after the mode's law (see
    :mod:`pmform.sim.laws.safety`)."""


FILTERS: Registry[SafetyFilter] = Registry("control.safety")
"""Every registered safety filter by name."""

FILTERS.register(SafetyFilter("none", "the law's inputs as they are",
                              "pmform.sim.laws.safety:unfiltered"))
FILTERS.register(SafetyFilter(
    "cbf", "control barrier functions, one QP per period (Ames et al. 2019; Wang et al. 2017)",
    "pmform.sim.laws.safety:barrier_filter"))
