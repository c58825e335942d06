"""Events: changes to a running scenario, at a time or when a condition first holds.

An :class:`Event` fires once, at the first control tick at or after ``at`` seconds, or at
the first control tick at which ``when(view)`` is true (``view`` is the read-only
:class:`pmform.sim.script.View` of the run). It then performs its actions, in order, before the
controller computes that tick's accelerations:

=====================================  ================================================
action                                 effect
=====================================  ================================================
``AddObstacle(x, y, radius)``          a new standing obstacle (numbered after the
                                       scenario's, in the order the AddObstacle actions
                                       are listed in the script)
``MoveObstacle(index, x, y)``          a standing obstacle jumps to (x, y)
``RemoveObstacle(index)``              an obstacle (standing or moving) is taken away
``SetFormation(shape=..., ...)``       a new formation: the keys of ``[formation]``,
                                       unnamed ones at their defaults (§III.A)
``SetGoal(x=..., y=...)``              a new target (keys of ``[goal]``; others kept)
``SetGains(alpha=..., w2=...)``        new keys of ``[control]`` or ``[potential]``
                                       (others kept; eq. 6, 20, 21)
=====================================  ================================================

Every action is validated like a scenario file, before the run starts: the script is played
through in list order against the scenario (:func:`rehearse`), and errors are
:class:`~pmform.ScenarioError` naming ``script.events.<k>.do.<field>``.

Examples
--------
>>> from pmform.sim.events import Event, AddObstacle, SetFormation
>>> Event(at=5.0, do=AddObstacle(60.0, 60.0, 3.0)).actions
(AddObstacle(x=60.0, y=60.0, radius=3.0),)
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..scenario import (
    OBSTACLE_KEYS,
    SCHEMA,
    ScenarioError,
    check_control,
    check_table,
    formation_offsets,
    potential_params,
)
from .control import ControlParams

if TYPE_CHECKING:
    from ..scenario import Scenario


@dataclass
class Obstacle:
    """One obstacle present in a run: centre (at t = 0 if it moves), radius, moving or not."""

    center: tuple[float, float]
    radius: float
    moving: bool = False


class Plan:
    """The parts of a scenario that events change, as they are at this point of the run.

    Attributes
    ----------
    tables : dict
        The resolved ``formation``, ``goal``, ``control`` and ``potential`` tables.
    offsets, goal, control, potential
        What they derive to: offsets h (N, 2), the target (2,), :class:`ControlParams`,
        :class:`~pmform.core.potentials.PotentialParams`.
    obstacles : dict of int to Obstacle
        The obstacles present, by number.
    changed : set of str
        Which of ``"formation"``, ``"goal"``, ``"control"``, ``"potential"``,
        ``"obstacles"`` changed since the set was last cleared.
    obstacle_changes : list of (str, int)
        ``("add" | "move" | "remove", number)`` in the order they happened, to be applied
        to the world (and cleared) by the simulation loop.
    """

    SECTIONS = ("formation", "goal", "control", "potential")

    def __init__(self, scenario: Scenario) -> None:
        self.source = scenario.source
        self.n, self.leader = scenario.n_agents, scenario.leader
        self.tables = {name: copy.deepcopy(scenario.data[name]) for name in self.SECTIONS}
        self.offsets, self.goal = scenario.offsets, scenario.goal
        self.control = ControlParams.from_table(scenario.data["control"])
        self.potential = scenario.potential
        self.obstacles = {j: Obstacle((float(x), float(y)), float(r), bool(moves))
                          for j, ((x, y), r, moves) in enumerate(zip(scenario.obstacle_centers,
                                                                     scenario.obstacle_radii,
                                                                     scenario.obstacle_moving,
                                                                     strict=True))}
        self.changed: set[str] = set()
        self.obstacle_changes: list[tuple[str, int]] = []

    def present(self, index: Any, where: str, *, standing: bool = False) -> int:
        """``index`` checked to be the number of an obstacle present now (and standing)."""
        if not isinstance(index, int) or isinstance(index, bool) or index not in self.obstacles:
            raise ScenarioError(self.source, f"{where}.index", index,
                                "the number of an obstacle present at that point: one of "
                                f"{sorted(self.obstacles)}")
        if standing and self.obstacles[index].moving:
            raise ScenarioError(self.source, f"{where}.index", index,
                                "a standing obstacle (this one moves on its own path)")
        return index

    def set_tables(self, values: dict[str, dict], where: str) -> None:
        """Replace tables and derive what depends on them; errors name ``where.<key>``."""
        for name, table in values.items():
            resolved = check_table(table, SCHEMA[name], where, self.source)
            if name == "formation":
                self.offsets = formation_offsets(resolved, self.n, self.leader, self.source,
                                                 prefix=where)
            elif name == "goal":
                self.goal = np.array([resolved["x"], resolved["y"]])
            elif name == "control":
                check_control(resolved, self.source, prefix=where)
                self.control = ControlParams.from_table(resolved)
            else:
                self.potential = potential_params(resolved, self.source, prefix=where)
            self.tables[name] = resolved
            self.changed.add(name)

    def obstacles_changed(self, change: str, index: int) -> None:
        self.obstacle_changes.append((change, index))
        self.changed.add("obstacles")


# ----------------------------------------------------------------------------- actions

@dataclass(frozen=True)
class AddObstacle:
    """Add a standing circular obstacle at (x, y) of the given radius (eq. 21)."""

    x: float
    y: float
    radius: float
    index: int | None = field(default=None, repr=False, compare=False)
    """Its number, given when the script is checked."""

    def apply(self, plan: Plan, where: str) -> None:
        keys = {k: OBSTACLE_KEYS[k] for k in ("x", "y", "radius")}
        table = check_table({"x": self.x, "y": self.y, "radius": self.radius}, keys, where,
                            plan.source)
        plan.obstacles[self.index] = Obstacle((table["x"], table["y"]), table["radius"])
        plan.obstacles_changed("add", self.index)


@dataclass(frozen=True)
class MoveObstacle:
    """Put standing obstacle ``index`` at (x, y) at once."""

    index: int
    x: float
    y: float

    def apply(self, plan: Plan, where: str) -> None:
        index = plan.present(self.index, where, standing=True)
        keys = {k: OBSTACLE_KEYS[k] for k in ("x", "y")}
        table = check_table({"x": self.x, "y": self.y}, keys, where, plan.source)
        plan.obstacles[index].center = table["x"], table["y"]
        plan.obstacles_changed("move", index)


@dataclass(frozen=True)
class RemoveObstacle:
    """Take obstacle ``index`` (standing or moving) away."""

    index: int

    def apply(self, plan: Plan, where: str) -> None:
        del plan.obstacles[plan.present(self.index, where)]
        plan.obstacles_changed("remove", self.index)


class _SetKeys:
    """An action that sets keys of scenario sections; ``values`` holds them by name."""

    sections: tuple[str, ...] = ()
    replaces = False
    """True: the section becomes exactly the keys given (the others at their defaults)."""

    def __init__(self, **values: Any) -> None:
        self.values = values

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"{type(self).__name__}({shown})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.values == self.values

    __hash__ = None

    def apply(self, plan: Plan, where: str) -> None:
        tables: dict[str, dict] = {}
        for key, value in self.values.items():
            section = next((s for s in self.sections if key in SCHEMA[s]), None)
            if section is None:
                known = ", ".join(k for s in self.sections for k in SCHEMA[s])
                raise ScenarioError(plan.source, f"{where}.{key}", value,
                                    f"one of the keys {known}")
            base = {} if self.replaces else plan.tables[section]
            tables.setdefault(section, dict(base))[key] = value
        plan.set_tables(tables, where)


class SetFormation(_SetKeys):
    """A new formation (§III.A): keys of ``[formation]`` (``shape``, ``size``, ``spacing``,
    ``rotation``, ``offsets``, ``assign``); keys not given take their defaults, not their old
    values, so ``SetFormation(shape="line")`` is a plain line whatever came before. With
    ``assign="nearest"`` the followers take the new slots nearest where they are when it
    fires (:func:`pmform.core.formation.assign`); otherwise (``"auto"`` and ``"index"``,
    ``"auto"`` assigning at the start only) agent i takes slot i."""

    sections = ("formation",)
    replaces = True


class SetGoal(_SetKeys):
    """A new target: keys of ``[goal]`` (``x``, ``y``, ``tolerance``,
    ``formation_tolerance``); keys not given keep their values."""

    sections = ("goal",)


class SetGains(_SetKeys):
    """New gains: keys of ``[control]`` (``alpha``, ``beta``, ``detection_radius``, ...) or
    ``[potential]`` (``w2``, ``sigma``, ``kind``, ...); keys not given keep their values."""

    sections = ("control", "potential")


OBSTACLE_ACTIONS = (AddObstacle, MoveObstacle, RemoveObstacle)
ACTIONS = (*OBSTACLE_ACTIONS, SetFormation, SetGoal, SetGains)


# ----------------------------------------------------------------------------- events

@dataclass(frozen=True, kw_only=True)
class Event:
    """Actions performed once, at time ``at`` or when ``when(view)`` first holds.

    Parameters
    ----------
    do : action or sequence of actions
        Instances of :data:`ACTIONS`.
    at : float, optional
        Simulated time (s); the event fires at the first control tick ``t >= at``.
    when : callable, optional
        ``when(view) -> bool``, asked at every control tick until it is true.
    """

    do: Any
    at: float | None = None
    when: Callable[[Any], bool] | None = None

    @property
    def actions(self) -> tuple:
        return tuple(self.do) if isinstance(self.do, (list, tuple)) else (self.do,)


def action_path(k: int, i: int, count: int) -> str:
    """Dotted path of action ``i`` of ``count`` in event ``k`` (as errors name it)."""
    return f"script.events.{k}.do" + (f".{i}" if count > 1 else "")


def rehearse(events: Sequence[Event],
             scenario: Scenario) -> tuple[tuple[Event, ...], dict[int, float]]:
    """Check ``events`` against ``scenario`` by playing every action in list order.

    Returns the events with every :class:`AddObstacle` numbered (after the scenario's
    obstacles, in list order), and the radius of each added obstacle by number.

    Raises
    ------
    ScenarioError
        Naming ``script.events.<k>`` (a bad trigger) or ``script.events.<k>.do.<field>``.
    """
    source = scenario.source
    plan = Plan(scenario)
    numbered, added = [], {}
    for k, event in enumerate(events):
        where = f"script.events.{k}"
        if not isinstance(event, Event):
            raise ScenarioError(source, where, event, "a pmform.sim.events.Event")
        if (event.at is None) == (event.when is None):
            raise ScenarioError(source, where, event, "exactly one of at= or when=")
        if event.at is not None and not (isinstance(event.at, (int, float))
                                         and not isinstance(event.at, bool)
                                         and math.isfinite(event.at) and event.at >= 0):
            raise ScenarioError(source, f"{where}.at", event.at, "a time >= 0 (s)")
        if event.when is not None and not callable(event.when):
            raise ScenarioError(source, f"{where}.when", event.when, "a function of the view")
        actions = []
        for i, action in enumerate(event.actions):
            if not isinstance(action, ACTIONS):
                raise ScenarioError(source, f"{where}.do", action,
                                    "actions: " + ", ".join(a.__name__ for a in ACTIONS))
            if isinstance(action, AddObstacle):
                action = AddObstacle(action.x, action.y, action.radius,
                                     index=len(scenario.obstacle_radii) + len(added))
            action.apply(plan, action_path(k, i, len(event.actions)))
            if isinstance(action, AddObstacle):
                added[action.index] = plan.obstacles[action.index].radius
            actions.append(action)
        numbered.append(Event(do=tuple(actions), at=event.at, when=event.when))
    return tuple(numbered), added
