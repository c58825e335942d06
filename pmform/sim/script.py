"""Scripts: the code a Python scenario attaches to its data (events, hooks, controllers).

A :class:`~pmform.Scenario` is data: validated, written as ``scenario.toml`` into every run
folder, repeatable from there. What cannot be data (a condition, a hook that watches the run,
a control law of your own) is a :class:`Script`, attached with ``Scenario.with_script`` or
``Scenario.from_dict(raw, script=...)``:

- ``events``: :class:`pmform.sim.events.Event` objects (move, add or remove obstacles, change the
  formation, the target or the gains at a time or when a condition first holds);
- ``hooks``: functions ``on_step(view)`` (or objects with such a method) called after every
  physics step with a read-only :class:`View`; ``view.stop(reason)`` ends the run with status
  ``"stopped"``;
- ``controllers``: :class:`Controller` objects, or plain functions ``law(state, t) ->
  accelerations``, that replace or wrap the built-in control law (eq. 6, 14, §IV) for all
  agents or a subset. The physics and the contact counting are unchanged.

A script costs nothing when absent: the loop runs none of this code.

Examples
--------
A controller that holds every agent still:

>>> import numpy as np, pmform
>>> still = Controller(lambda state, t: np.zeros((state.n_agents, 2)))
>>> sc = pmform.Scenario.from_dict({"agents": {"count": 2, "leader": "none",
...                                 "positions": [[0, 0], [5, 0]]}, "graph": {"kind": "complete"},
...                                 "simulation": {"duration": 1.0}},
...                                script=Script(controllers=[still]))
>>> res = pmform.simulate(sc)
>>> bool((res.positions == res.positions[0]).all())
True
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.contacts import CONTACT_KINDS, ContactEpisode
from ..core.formation import formation_error, reference
from ..core.modes import CUSTOM
from ..scenario import ScenarioError
from .control import limit_acceleration
from .events import Event, rehearse

if TYPE_CHECKING:
    from ..scenario import Scenario
    from .control import FormationController
    from .proximity import Obstacles


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


class View:
    """A read-only look at a running simulation, given to hooks, to event conditions and (as
    ``state``) to custom controllers.

    Attributes
    ----------
    t : float
        Simulated time (s).
    step : int
        Physics steps taken.
    positions, velocities : (N, 2) arrays
    modes : (N,) int8 array
        Modes held since the last control tick (see :mod:`pmform.sim.control`).
    accelerations : (N, 2) array
        In a custom controller: the built-in law's output (after earlier controllers); in a
        hook: the accelerations held since the last control tick.
    goal : (2,) array
        The current target.
    offsets : (N, 2) array
        The current formation offsets h.
    leader : int or None
    n_agents : int
    scenario : Scenario
    obstacle_centers, obstacle_radii, obstacle_ids : arrays
        The obstacles present now (moving ones where they are), and their numbers.
    """

    def __init__(self, scenario: Scenario, obstacles: Obstacles,
                 contacts: list[ContactEpisode]) -> None:
        self.scenario = scenario
        self.leader = scenario.leader
        self.n_agents = scenario.n_agents
        self._obstacles = obstacles
        self._contacts = contacts
        self.t, self.step = 0.0, 0
        self.stop_reason: str | None = None
        self._x = self._v = self._u = None
        self._modes = self._goal = self._offsets = None

    def _update(self, t: float, step: int, x: np.ndarray, v: np.ndarray, modes: np.ndarray,
                u: np.ndarray, goal: np.ndarray, offsets: np.ndarray) -> None:
        """The loop's hand: the state at this point of the run."""
        self.t, self.step = t, step
        self._x, self._v, self._modes, self._u = x, v, modes, u
        self._goal, self._offsets = goal, offsets

    positions = property(lambda self: _read_only(self._x), doc="(N, 2) positions (m).")
    velocities = property(lambda self: _read_only(self._v), doc="(N, 2) velocities (m/s).")
    modes = property(lambda self: _read_only(self._modes), doc="(N,) modes.")
    accelerations = property(lambda self: _read_only(self._u), doc="(N, 2) accelerations.")
    goal = property(lambda self: _read_only(self._goal), doc="(2,) current target.")
    offsets = property(lambda self: _read_only(self._offsets), doc="(N, 2) current offsets.")
    obstacle_centers = property(lambda self: _read_only(self._obstacles.centers))
    obstacle_radii = property(lambda self: _read_only(self._obstacles.radii))
    obstacle_ids = property(lambda self: _read_only(self._obstacles.ids))

    @property
    def contacts(self) -> tuple[ContactEpisode, ...]:
        """Copies of the contact episodes so far (an open one has ``end`` nan)."""
        return tuple(copy.copy(c) for c in self._contacts)

    def contact_count(self, kind: str | None = None) -> int:
        """Contact episodes so far of ``kind`` (``"agent-obstacle"``, ``"agent-agent"``,
        ``"agent-wall"``) or of all kinds."""
        if kind is not None and kind not in CONTACT_KINDS:
            raise ValueError(f"contact kind {kind!r}: expected one of {CONTACT_KINDS} or None")
        return sum(1 for c in self._contacts if kind is None or c.kind == kind)

    @property
    def formation_error(self) -> float:
        """RMS distance of the agents from their slots in the current formation (m)."""
        return formation_error(self._x, self._offsets, self.leader)

    @property
    def reference(self) -> np.ndarray:
        """The formation's reference point (the leader's slot with a leader), (2,)."""
        return reference(self._x, self._offsets, self.leader)

    def stop(self, reason: str) -> None:
        """End the run after this step with status ``"stopped"`` and this reason."""
        self.stop_reason = str(reason)


@dataclass(frozen=True)
class Controller:
    """A custom control law for all agents or a subset.

    Parameters
    ----------
    law : callable
        ``law(state, t) -> accelerations``: ``state`` is the run's :class:`View`, ``t`` the
        time of the control tick; it returns an (N, 2) array (rows of agents it does not
        drive are ignored) or a (k, 2) array for the k agents of ``agents``, in their order.
        Any object with ``__call__`` works (a small class keeping state).
    agents : sequence of int, optional
        The agents it drives (default: all).
    wrap : bool
        False: the law replaces the built-in one for its agents (their mode is ``CUSTOM``;
        when one such controller drives every agent, the built-in law is not computed at
        all). True: ``state.accelerations`` holds the built-in law's output for the law to
        change (a wrapper); modes stay as the built-in law set them.

    Controllers run in order at every control tick, each seeing the accelerations the ones
    before it left; the result is held for the control period (zero-order hold, §III.B) and
    limited by ``control.accel_limit`` like the built-in law's.
    """

    law: Callable[[View, float], Any]
    agents: Sequence[int] | None = None
    wrap: bool = False
    rows: np.ndarray | None = field(default=None, repr=False, compare=False)
    """The agents as an index array, set when the script is checked."""


@dataclass(frozen=True)
class Script:
    """Events, hooks and custom controllers attached to a scenario (see the module
    docstring). Checked against the scenario when attached."""

    events: Sequence[Event] = ()
    hooks: Sequence[Any] = ()
    controllers: Sequence[Controller | Callable] = ()
    added_radii: dict[int, float] = field(default_factory=dict, repr=False)
    """Radius of every obstacle the events add, by number (set when checked)."""

    def checked(self, scenario: Scenario) -> Script:
        """This script validated against ``scenario``, with obstacle numbers and controller
        rows filled in.

        Raises
        ------
        ScenarioError
            Naming ``script.events.<k>...``, ``script.hooks.<k>`` or
            ``script.controllers.<k>...``.
        """
        events, added = rehearse(self.events, scenario)
        hooks = tuple(_hook(h, k, scenario.source) for k, h in enumerate(self.hooks))
        controllers = tuple(_controller(c, k, scenario)
                            for k, c in enumerate(self.controllers))
        return Script(events=events, hooks=hooks, controllers=controllers, added_radii=added)

    def summary(self) -> str:
        """E.g. ``"2 events, 1 hook, 0 controllers"``."""
        counts = (len(self.events), len(self.hooks), len(self.controllers))
        return ", ".join(f"{n} {word}{'' if n == 1 else 's'}"
                         for n, word in zip(counts, ("event", "hook", "controller"),
                                            strict=True))


def _hook(hook: Any, k: int, source: str) -> Callable[[View], Any]:
    on_step = getattr(hook, "on_step", hook)
    if not callable(on_step):
        raise ScenarioError(source, f"script.hooks.{k}", hook,
                            "a function on_step(view) or an object with an on_step method")
    return on_step


def _controller(item: Controller | Callable, k: int, scenario: Scenario) -> Controller:
    where = f"script.controllers.{k}"
    ctl = item if isinstance(item, Controller) else Controller(item)
    if not callable(ctl.law):
        raise ScenarioError(scenario.source, f"{where}.law", ctl.law,
                            "a function law(state, t) -> accelerations")
    if ctl.agents is None:
        return Controller(ctl.law, None, bool(ctl.wrap))
    n = scenario.n_agents
    agents = list(ctl.agents) if isinstance(ctl.agents, (list, tuple, range, np.ndarray)) else None
    if (not agents or not all(isinstance(i, (int, np.integer)) and 0 <= i < n for i in agents)
            or len(set(agents)) != len(agents)):
        raise ScenarioError(scenario.source, f"{where}.agents", ctl.agents,
                            f"distinct agent indices 0..{n - 1}, or None for all")
    return Controller(ctl.law, tuple(int(i) for i in agents), bool(ctl.wrap),
                      rows=np.array(agents, dtype=np.intp))


class ScriptedControl:
    """The built-in controller with a script's custom controllers applied after it:
    ``control(x, v, t) -> (u, modes)`` like :class:`pmform.sim.control.FormationController`.
    """

    def __init__(self, builtin: FormationController, controllers: Sequence[Controller],
                 view: View) -> None:
        self.builtin = builtin
        self.controllers = controllers
        self.view = view
        self._n = view.n_agents
        self._builtin_needed = not any(c.rows is None and not c.wrap for c in controllers)

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._builtin_needed:
            u, modes = self.builtin(x, v, t)
        else:
            u, modes = np.zeros((self._n, 2)), np.full(self._n, CUSTOM, dtype=np.int8)
        for k, ctl in enumerate(self.controllers):
            self.view._update(t, self.view.step, x, v, modes, u, self.builtin.goal,
                              self.builtin.offsets)
            out = np.asarray(ctl.law(self.view, t), dtype=float)
            u = u.copy()
            if ctl.rows is None and out.shape == (self._n, 2):
                u[:] = out
            elif ctl.rows is not None and out.shape == (len(ctl.rows), 2):
                u[ctl.rows] = out
            elif ctl.rows is not None and out.shape == (self._n, 2):
                u[ctl.rows] = out[ctl.rows]
            else:
                raise ValueError(f"script.controllers.{k} returned accelerations of shape "
                                 f"{out.shape}: expected ({self._n}, 2)" +
                                 ("" if ctl.rows is None else f" or ({len(ctl.rows)}, 2)"))
            if not ctl.wrap:
                modes[slice(None) if ctl.rows is None else ctl.rows] = CUSTOM
        return limit_acceleration(u, self.builtin.params.accel_limit), modes
