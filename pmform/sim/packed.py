"""Packed runs: many independent runs of one structure stepped in one pymunk space.

:func:`simulate_many` runs K scenarios with the same number of agents, graph kind, physics
step and control period (gains, seeds, starts, formations, obstacles, walls, targets and
durations may differ) in one :class:`~pmform.sim.world.World`, so pymunk steps all K·N
bodies in one ``Space.step`` and their state is read and their forces written in one
``pymunk.batch`` call each, instead of K of each.

Keeping runs apart
------------------
Run k's whole scene (agents, obstacles, walls) is placed in a square cell of side ``S``, a
power of two, translated by an integer offset ``o_k``. The cells form a compact grid centred
on the origin, filled nearest first (run 0 stays where it is). ``S`` is at least twice the
largest scene, 16 agent radii and 256 m, so within a *fence* of half-width ``3S/8`` about
its cell's centre an agent is at least ``S/4`` from every other run's fence and every shape
other runs can own: pymunk's broadphase never pairs shapes of two runs, and no arbiter, force
or impulse passes between them. After every step each run is checked against its fence
(every agent inside it, and moving less than ``S/32`` per step); a run that leaves it (a
diverging one, say) is taken out of the shared space and finished in a world of its own,
at its own coordinates.

Everything but the physics runs per run in the run's own coordinates, exactly as
:func:`pmform.simulate` runs it: each run is a :class:`pmform.sim.loop._Run` whose world is
a :class:`Slot` of the pack, and the pack calls the same stages (:meth:`_Run.advance`) after
the shared physics step. Its controller, neighbour lists, clearances, goal and stall checks
and recording see ``x = X - o_k``, where ``X`` is pymunk's position; the subtraction is
exact, since ``o_k`` is an integer and ``X`` a multiple of its own ulp (at most 1).

The one difference is where pymunk rounds. A body's position is integrated as
``X + v·dt``, rounded to the ulp of ``X`` rather than of ``x``: at most ``ulp(|X|)/2`` per
step more than the run alone, and for K = 1000 runs in 512 m cells ``|X| < 2^14`` m, an
ulp of at most ``2^-38`` m (3.6e-12 m). Positions of a contact-free run therefore drift from
the run alone by a sum of such roundings, which the feedback of the law mostly damps
(``docs/sweeps.md`` gives the measured differences); velocities, impulses and times are
computed as alone. A run whose heading choice or mode switch sits within that distance of
a tie could take another branch; none of the library's runs does.

With contacts the guarantee is weaker: the impulses of a contact depend on the order in
which Chipmunk solves the arbiters of a run, which follows the shapes' places in its
spatial index (shared by all runs), and contact points are computed in translated
coordinates. Contact episodes keep their count and kind on the runs measured so far, but
their impulses, depths and the positions after them may differ in the last digits.

A run that ends (goal, divergence, stall, duration) has its Result made at once, as alone
(``wall_time`` is the pack's time so far), and its agents leave the space, so the runs left
step faster. ``steps``, ``sim_time``, status, reason, metrics and the recorded arrays are
the run's own.

What cannot be packed is refused with a :class:`~pmform.errors.ScenarioError` naming the
scenario's file and field: differing ``agents.count``, ``graph.kind``, ``simulation.dt``,
``simulation.control_period``, ``simulation.elasticity``, ``simulation.friction`` or
``simulation.batch``; a script (events, hooks or controllers); moving obstacles.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from ..core.contacts import AGENT_AGENT, AGENT_OBSTACLE, ContactEpisode
from ..errors import ScenarioError
from ..output.result import Result
from ..scenario import Scenario
from .loop import _Run, _RunState, build_world
from .world import World

SHARED = ("agents.count", "graph.kind", "simulation.dt", "simulation.control_period",
          "simulation.elasticity", "simulation.friction", "simulation.batch")
"""The fields every run of a pack must share: the structure (N, the graph's kind), the
physics step and control period of the one space step, and what the shared World is built
with."""

SMALLEST_CELL = 256.0
"""Smallest side of a run's cell (m)."""


def _field(scenario: Scenario, path: str) -> object:
    section, key = path.split(".")
    return scenario.data[section][key]


def pack_key(scenario: Scenario) -> tuple:
    """The values of :data:`SHARED` of ``scenario``: runs with equal keys can share a pack."""
    return tuple(_field(scenario, path) for path in SHARED)


def unpackable(scenario: Scenario) -> ScenarioError | None:
    """Why ``scenario`` cannot be packed at all (a script, a moving obstacle), as the error
    :func:`check_packable` raises; None when it can."""
    if scenario.script is not None:
        return ScenarioError(scenario.source, "script", scenario.script.summary(),
                             "no script in a packed run (events, hooks and controllers run "
                             "alone: pmform.simulate)")
    if scenario.obstacle_moving.any():
        j = int(np.flatnonzero(scenario.obstacle_moving)[0])
        key, value = next((k, v) for k, v in scenario.data["obstacles"][j].items()
                          if k in ("velocity", "path") and v is not None)
        return ScenarioError(scenario.source, f"obstacles.{j}.{key}", value,
                             "standing obstacles only in a packed run (moving ones run "
                             "alone: pmform.simulate)")
    return None


def check_packable(scenarios: Sequence[Scenario]) -> None:
    """Refuse what :func:`simulate_many` cannot run in one space.

    Raises
    ------
    ScenarioError
        Naming the first scenario's file and field that differ from the first scenario's
        (:data:`SHARED`), that carries a script, or that has a moving obstacle.
    """
    if not scenarios:
        raise ScenarioError("simulate_many", "scenarios", [], "at least one scenario")
    first = scenarios[0]
    for sc in scenarios:
        if not isinstance(sc, Scenario):
            raise ScenarioError("simulate_many", "scenarios", sc, "pmform.Scenario objects")
        for path in SHARED:
            if _field(sc, path) != _field(first, path):
                raise ScenarioError(sc.source, path, _field(sc, path),
                                    f"{_field(first, path)!r} as in {first.source}: runs "
                                    f"packed in one space share {', '.join(SHARED)}")
        error = unpackable(sc)
        if error is not None:
            raise error


def _scene_box(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of what a run's scene holds at the start: the agents, the
    target and the formation's slots about it, the obstacles and the walls, with their
    radii."""
    r = float(sc.radius.max())
    slots = sc.goal + sc.offsets - sc.offsets.mean(axis=0)
    points = [sc.positions - r, sc.positions + r, slots - r, slots + r]
    if len(sc.obstacle_radii):
        points += [sc.obstacle_centers - sc.obstacle_radii[:, None],
                   sc.obstacle_centers + sc.obstacle_radii[:, None]]
    if sc.walls is not None:
        starts, ends, radii = sc.walls
        points += [np.minimum(starts, ends) - radii[:, None],
                   np.maximum(starts, ends) + radii[:, None]]
    every = np.concatenate(points)
    return every.min(axis=0), every.max(axis=0)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where the runs of a pack are placed: run k's scene is translated by ``offsets[k]``.

    Attributes
    ----------
    cell : float
        The side S of every run's cell, a power of two (m).
    offsets : (K, 2) array
        Integer translations (m), the cells' centres minus each scene's centre rounded.
    centers : (K, 2) array
        The cells' centres in the shared space (m).
    fence : float
        Half-width of the square about its cell's centre inside which a run's agents must
        stay, ``3S/8`` (m).
    reach : float
        Farthest an agent may move in one step and stay packed, ``S/32`` (m).
    """

    cell: float
    offsets: np.ndarray
    centers: np.ndarray
    fence: float
    reach: float

    @classmethod
    def of(cls, scenarios: Sequence[Scenario]) -> Layout:
        """Cells for ``scenarios``: S the smallest power of two of at least twice the
        largest scene (:func:`_scene_box`), 16 agent radii and :data:`SMALLEST_CELL`; the
        cells on a square grid about the origin, nearest the origin first."""
        boxes = [_scene_box(sc) for sc in scenarios]
        extent = max(float((high - low).max()) for low, high in boxes)
        radius = max(float(sc.radius.max()) for sc in scenarios)
        cell = 2.0 ** math.ceil(math.log2(max(2 * extent, 16 * radius, SMALLEST_CELL)))
        side = math.ceil(math.sqrt(len(scenarios)))
        side += side % 2 == 0                               # odd: a cell on the origin
        grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)
        grid -= side // 2
        order = np.lexsort((grid[:, 1], grid[:, 0], np.abs(grid).max(axis=1)))
        centers = grid[order[:len(scenarios)]] * cell
        middle = np.array([np.round(0.5 * (low + high)) for low, high in boxes])
        return cls(cell, centers - middle, centers.astype(float), 0.375 * cell, cell / 32)


class _Episodes:
    """The contact episodes of one run, in its own numbering and coordinates (what
    :attr:`World.contacts` gives a run alone)."""

    def __init__(self, slot: Slot) -> None:
        self._slot = slot

    @property
    def episodes(self) -> list[ContactEpisode]:
        slot = self._slot
        slot.pack.route()
        ox, oy = slot.offset.tolist()
        n, k = slot.n_agents, slot.index
        agent0 = k * n
        obstacle0, wall0 = slot.pack.obstacle_base[k], slot.pack.wall_base[k]
        local = []
        for e in slot.routed:
            base = (agent0 if e.kind == AGENT_AGENT else
                    obstacle0 if e.kind == AGENT_OBSTACLE else wall0)
            local.append(dataclasses.replace(e, a=e.a - agent0, b=e.b - base, x=e.x - ox,
                                             y=e.y - oy))
        if slot.alone is not None:
            local += slot.alone.contacts.episodes
        return local


class Slot:
    """Run ``index``'s place in a pack, with what :class:`pmform.sim.loop._Run` uses of a
    :class:`~pmform.sim.world.World`: :meth:`state` (in the run's own coordinates),
    :meth:`apply_accelerations`, :meth:`step` and ``contacts.episodes``.

    While the run is packed, :meth:`step` does nothing (the pack steps the shared space) and
    :meth:`state` reads the run's rows of the pack's last state read; once the run has left
    its fence it has a world of its own (``alone``), which these calls go to.
    """

    def __init__(self, pack: _Pack, index: int) -> None:
        self.pack, self.index = pack, index
        self.n_agents = pack.n_agents
        self.offset = pack.layout.offsets[index].astype(float)
        self.rows = slice(0, 0)
        """This run's rows in the pack's state arrays (set by the pack)."""
        self.routed: list[ContactEpisode] = []
        self.alone: World | None = None
        self.contacts = _Episodes(self)

    def state(self, x: np.ndarray | None = None,
              v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Positions (less the run's offset) and velocities of the run's agents, new arrays
        or written into ``x`` and ``v``."""
        if self.alone is not None:
            return self.alone.state(x, v)
        pack = self.pack
        x = np.subtract(pack.x[self.rows], self.offset, out=x)
        if v is None:
            return x, pack.v[self.rows].copy()
        v[:] = pack.v[self.rows]
        return x, v

    def apply_accelerations(self, accelerations: np.ndarray) -> None:
        """Hold the run's accelerations (the pack writes the forces before its next step)."""
        if self.alone is not None:
            self.alone.apply_accelerations(accelerations)
            return
        self.pack.u[self.rows] = accelerations
        self.pack.held = False

    def step(self, dt: float) -> None:
        """Step the run's own world once it has one; packed, the pack steps the space."""
        if self.alone is not None:
            self.alone.step(dt)


class _Pack:
    """The shared world of a pack, its runs and its loop (see the module docstring)."""

    def __init__(self, scenarios: Sequence[Scenario]) -> None:
        check_packable(scenarios)
        self.scenarios = scenarios
        self.n_agents = n = scenarios[0].n_agents
        self.layout = layout = Layout.of(scenarios)
        offsets = layout.offsets.astype(float)
        self.obstacle_base = np.cumsum([0] + [len(sc.obstacle_radii) for sc in scenarios])
        self.wall_base = np.cumsum([0] + [len(sc.wall_radii) for sc in scenarios])
        self.world = self._shared_world(scenarios, offsets)
        self.owner = np.repeat(np.arange(len(scenarios)), n)
        """The run of every agent of the shared world."""
        self.live = list(range(len(scenarios)))
        self.slots = [Slot(self, k) for k in self.live]
        self._seen = 0
        self._place()
        self.x, self.v = self.world.state()
        self.runs = [_Run(sc, world=slot) for sc, slot in zip(scenarios, self.slots,
                                                              strict=True)]

    @staticmethod
    def _shared_world(scenarios: Sequence[Scenario], offsets: np.ndarray) -> World:
        """One World holding every run's agents, obstacles and walls, each run's translated
        by its offset (agents numbered run by run, then obstacles and walls)."""
        sim = scenarios[0].data["simulation"]
        moved = [o[None] for o in offsets]

        def joined(name: str, translated: bool) -> np.ndarray:
            parts = [getattr(sc, name) for sc in scenarios]
            if translated:
                parts = [p.reshape(-1, 2) + o for p, o in zip(parts, moved, strict=True)]
            return np.concatenate(parts)

        walls = None
        if any(sc.walls is not None for sc in scenarios):
            walls = (joined("wall_starts", True), joined("wall_ends", True),
                     joined("wall_radii", False))
        return World(joined("positions", True), joined("velocities", False),
                     radius=joined("radius", False), mass=joined("mass", False),
                     obstacle_centers=joined("obstacle_centers", True),
                     obstacle_radii=joined("obstacle_radii", False), walls=walls,
                     elasticity=sim["elasticity"], friction=sim["friction"],
                     batch=sim["batch"])

    def _place(self) -> None:
        """The rows of the packed runs in the state arrays, and the arrays the fence check
        and the held forces need, after runs left the space."""
        packed = [k for k in self.live if self.slots[k].alone is None]
        n = self.n_agents
        for row, k in enumerate(packed):
            self.slots[k].rows = slice(row * n, (row + 1) * n)
        old = getattr(self, "u", None)
        self.u = np.zeros((len(packed) * n, 2))
        if old is not None and len(packed):
            self.u[:] = old[np.isin(self._packed_owner, packed)]
        self._packed = packed
        self._packed_owner = np.repeat(np.array(packed, dtype=np.intp), n)
        self._centers = self.layout.centers[self._packed_owner]
        self.held = False

    def route(self) -> None:
        """Give the episodes the shared world opened since the last call to their runs."""
        episodes = self.world.contacts.episodes
        owner, slots = self.owner, self.slots
        for e in episodes[self._seen:]:
            slots[owner[e.a]].routed.append(e)
        self._seen = len(episodes)

    def _outside(self) -> list[int]:
        """The packed runs with an agent outside its fence or moving farther than the
        layout's reach in a step (or whose state is not finite)."""
        if not self._packed:
            return []
        layout = self.layout
        away = np.abs(self.x - self._centers).max(axis=1)
        fast = np.abs(self.v).max(axis=1) * self.dt
        bad = ~((away <= layout.fence) & (fast <= layout.reach))
        return np.unique(self._packed_owner[bad]).tolist() if bad.any() else []

    def _leave(self, k: int, s: _RunState) -> None:
        """Run k goes on in a world of its own, at its own coordinates, from its state now
        (its held input, its time); contacts open now begin again there."""
        slot = self.slots[k]
        x, v = slot.state()
        sc = self.scenarios[k]
        alone = build_world(dataclasses.replace(sc, positions=x, velocities=v))
        alone.time = alone.contacts.time = self.world.time
        alone.apply_accelerations(s.u)
        self.route()
        slot.alone = alone

    def run(self, progress: bool = False) -> list[Result]:
        """Every run to its end; their Results in the order of the scenarios."""
        states = [run.start() for run in self.runs]
        advance = [run.advance() for run in self.runs]
        physics = [run.stages()[0] for run in self.runs]
        results: list[Result | None] = [None] * len(self.runs)
        self.dt = dt = self.runs[0].dt
        world = self.world
        bar = tqdm(total=len(self.runs), unit="run", disable=not progress, leave=False)
        started = time.perf_counter()
        step = 0
        while self.live:
            step += 1
            if self._packed:
                if not self.held:
                    world.apply_accelerations(self.u)
                    self.held = True
                world.step(dt)
                self.x, self.v = world.state()
            ended = []
            for k in self.live:
                s = states[k]
                physics[k](s, step)
                if advance[k](s, step):
                    ended.append(k)
            for k in ended:
                results[k] = self.runs[k].result(states[k], step,
                                                 time.perf_counter() - started)
            leaving = [k for k in self._outside() if k not in ended]
            for k in leaving:
                self._leave(k, states[k])
            if ended or leaving:
                gone = set(ended) | set(leaving)
                rows = [self.slots[k].rows for k in gone if self.slots[k].alone is None
                        or k in leaving]
                packed_rows = np.concatenate([np.arange(r.start, r.stop) for r in rows]) \
                    if rows else np.zeros(0, dtype=np.intp)
                if len(packed_rows):
                    world.remove_agents(world.present[packed_rows])
                self.live = [k for k in self.live if k not in ended]
                self._place()
                self.x, self.v = (world.state() if self._packed else (np.zeros((0, 2)),) * 2)
                bar.update(len(ended))
        bar.close()
        return results


def simulate_many(scenarios: Sequence[Scenario], *, progress: bool = False) -> list[Result]:
    """Run K scenarios of one structure in one pymunk space; each Result as alone.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Same ``agents.count``, ``graph.kind``, ``simulation.dt``, ``control_period``,
        ``elasticity``, ``friction`` and ``batch`` (:data:`SHARED`); no script, no moving
        obstacle. Everything else may differ, durations too.
    progress : bool
        Show a progress bar (runs ended) on stderr.

    Returns
    -------
    list of Result
        In the order of ``scenarios``: what :func:`pmform.simulate` returns for each, with
        the same status, reason, steps, contact episodes and metrics; positions equal to
        rounding in pymunk's translated coordinates (see the module docstring for the
        bound and what contacts add); ``wall_time`` is the pack's time until the run ended.

    Raises
    ------
    ScenarioError
        For scenarios that cannot share one space (see :func:`check_packable`).

    Examples
    --------
    >>> import pmform
    >>> base = pmform.load_scenario(pmform.PAPER_SCENARIO)
    >>> runs = [base.with_overrides({"control.beta": b}) for b in (1.5, 2.0, 2.5)]
    >>> [r.metrics["status"] for r in simulate_many(runs)]          # doctest: +SKIP
    ['goal_reached', 'goal_reached', 'goal_reached']
    """
    return _Pack(list(scenarios)).run(progress)
