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

The stages after the physics step
---------------------------------
With ``control.mode = "paper"`` and no safety filter (:func:`passes_fit`), each
stage of :class:`pmform.sim.loop._Run` is one compiled pass over all runs
(:class:`_Passes`): measure and checks (:func:`pmform.sim.kernels.packed_measure`),
record (:func:`~pmform.sim.kernels.packed_record`) and the control tick's switching scheme
(:func:`~pmform.sim.kernels.packed_switching`, then the boundary escape's bookkeeping,
:func:`~pmform.sim.kernels.escape_watch`), each calling the single run's kernels
(:func:`~pmform.sim.kernels.formation_summary`, :func:`~pmform.sim.kernels.switching_inputs`,
:func:`~pmform.sim.kernels.team_gradient`) and stop rules (:mod:`pmform.core.stops`) on
every run's rows with its own gains, target and limits, in the shared space's
coordinates; the runs' samples go to their own coordinates ``x = X - o_k``, exact since
``o_k`` is an integer and ``X`` a multiple of its own ulp (at most 1). Per pass, Python
works once for the pack rather than once per run; only the runs with an agent trapped or
following a boundary (:class:`pmform.sim.escape.BoundaryEscape`) take a turn of their own
in Python at a control tick.

Otherwise every run's own stages run for it after the shared physics step, exactly as
:func:`pmform.simulate` runs them: a :class:`pmform.sim.loop._Run` whose world is a
:class:`Slot` of the pack, which reads its state as ``X - o_k``, and whose stages after the
physics step are :meth:`_Run.advance`. A run that leaves its fence goes on this way too.

The one difference is where pymunk rounds. A body's position is integrated as
``X + v·dt``, rounded to the ulp of ``X`` rather than of ``x``: at most ``ulp(|X|)/2`` per
step more than the run alone. For K runs in cells of side S, ``|X| <= (⌈√K⌉ + 1)·S/2``; for
1000 paper runs (S = 256 m) ``|X| < 2^13`` m, an ulp of at most ``2^-40`` m (9.1e-13 m).
Where the pack's stages run as passes over all runs (:class:`_Passes`), they compute in the
shared coordinates too, with the same rounding. Positions of a contact-free run therefore
drift from the run alone by sums of such roundings, which the feedback of the law keeps
small (``docs/sweeps.md`` gives the measured differences: below 1e-9 m), and velocities
differ as the law's inputs do through them; times and steps are the run's own. A run whose
heading choice or mode switch meets a tie within that distance takes another branch
there, and from then on is another run: the library's mirror-symmetric ``u_trap.toml``
does (see ``docs/sweeps.md``).

With contacts the guarantee is weaker: the impulses of a contact depend on the order in
which Chipmunk solves the arbiters of a run, which follows the shapes' places in its
spatial index (shared by all runs), and contact points are computed in translated
coordinates. Contact episodes keep their count and kind on the runs measured so far, but
their impulses, depths and the positions after them may differ in the last digits.

A run that ends (goal, divergence, stall, duration) has its Result made at once, as alone
(``wall_time`` is the pack's time so far), and its agents leave the space, so the runs left
step faster. ``steps``, ``sim_time``, status, reason, metrics and the recorded arrays are
the run's own.

The measured speed and differences from the runs alone are in ``docs/sweeps.md``
(``scripts/bench_packed.py``). What cannot be packed is refused with a
:class:`~pmform.errors.ScenarioError` naming the scenario's file and field: differing
``agents.count``, ``graph.kind``, ``simulation.dt``, ``simulation.control_period``,
``simulation.elasticity``, ``simulation.friction`` or ``simulation.batch``; a script
(events, hooks or controllers); moving obstacles.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import scipy.sparse
from tqdm import tqdm

from ..core import graph, potentials
from ..core.contacts import AGENT_AGENT, AGENT_OBSTACLE, ContactEpisode
from ..core.modes import AVOIDING, FORMATION, LEADER
from ..errors import ScenarioError
from ..output.result import Result
from ..scenario import Scenario
from . import kernels
from .control import (
    ControlParams,
    close_teammates,
    limit_acceleration,
    neighbour_horizon,
    scenario_obstacles,
)
from .escape import BoundaryEscape, EscapeParams, EscapeScene
from .loop import (
    MEASURABLE,
    _Run,
    _RunState,
    anonymous_memory,
    build_world,
    divergence,
    finished_result,
    goal_reason,
    stall_reason,
)
from .proximity import ObstacleNeighbours, Obstacles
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
    """Why ``scenario`` cannot be packed at all (a script, unicycle robots, a moving
    obstacle), as the error
    :func:`check_packable` raises; None when it can."""
    if scenario.script is not None:
        return ScenarioError(scenario.source, "script", scenario.script.summary(),
                             "no script in a packed run (events, hooks and controllers run "
                             "alone: pmform.simulate)")
    if scenario.data["agents"]["model"] != "double-integrator":
        return ScenarioError(scenario.source, "agents.model", scenario.data["agents"]["model"],
                             "'double-integrator' agents in a packed run (unicycle robots run "
                             "alone: pmform.simulate)")
    if scenario.obstacle_moving.any():
        j = int(np.flatnonzero(scenario.obstacle_moving)[0])
        where, value = f"obstacle {j}", "(moves)"    # a circle of a shape of one's own
        if j < len(scenario.data["obstacles"]):     # the [[obstacles]] come first
            where, value = next((f"obstacles.{j}.{k}", v)
                                for k, v in scenario.data["obstacles"][j].items()
                                if k in ("velocity", "path") and v is not None)
        return ScenarioError(scenario.source, where, value,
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


MOST_AGENTS = 64
"""Largest team whose pack runs as passes over all runs (:class:`_Passes`): agent-agent
clearance is measured there by brute force, every pair of a run's agents each step."""


def passes_key(scenario: Scenario) -> tuple | None:
    """What runs whose stages can run as passes (:class:`_Passes`) must share: the
    ``potential.kind`` and number of ``potential.headings``; None for a run the passes do
    not serve (a ``control.mode`` other than ``"paper"``, a ``safety`` filter, more than
    :data:`MOST_AGENTS` agents)."""
    control, potential = scenario.data["control"], scenario.data["potential"]
    if (control["mode"] != "paper" or control["safety"] != "none"
            or scenario.n_agents > MOST_AGENTS):
        return None
    return potential["kind"], potential["headings"]


def passes_fit(scenarios: Sequence[Scenario]) -> bool:
    """Whether a pack's stages can run as passes over all its runs (:class:`_Passes`): every
    run's :func:`passes_key` is the same, and not None. Otherwise every run's stages run for
    it, as :func:`pmform.simulate` runs them."""
    keys = {passes_key(sc) for sc in scenarios}
    return len(keys) == 1 and None not in keys


def _recording(shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
    """An uninitialised array for a pack's recording (K runs' samples, written a few rows
    at a time over the whole run), in memory of ordinary pages
    (:func:`pmform.sim.loop.anonymous_memory`)."""
    return anonymous_memory(shape, dtype)[1]


class _Passes:
    """The stages of :class:`pmform.sim.loop._Run` for all runs of a pack at once, each a
    few compiled passes over all runs' agents (:func:`pmform.sim.kernels.packed_measure`,
    :func:`~pmform.sim.kernels.packed_record`, :func:`~pmform.sim.kernels.packed_switching`)
    that call the single run's kernels and stop rules run by run, in the shared space's
    coordinates; per-run values (gains, targets, tolerances, limits) are arrays indexed by
    run. Holds the runs in the shared space, rows in the order of :attr:`ids`."""

    def __init__(self, pack: _Pack) -> None:
        self.pack = pack
        scenarios = pack.scenarios
        self.n = n = pack.n_agents
        offsets = pack.layout.offsets.astype(float)
        controls = [ControlParams.from_table(sc.data["control"]) for sc in scenarios]
        pots = [sc.potential for sc in scenarios]
        sims = [sc.data["simulation"] for sc in scenarios]
        goals = [sc.data["goal"] for sc in scenarios]
        self.leader = np.array([-1 if sc.leader is None else sc.leader for sc in scenarios])
        self.goal = np.array([sc.goal for sc in scenarios]) + offsets
        self.offset = offsets
        self.h = np.array([sc.offsets for sc in scenarios])
        self.radius = np.array([sc.radius for sc in scenarios])
        self.tolerance = np.array([g["tolerance"] for g in goals])
        self.formation_tolerance = np.array([g["formation_tolerance"] for g in goals])
        self.runaway = np.array([min(m["runaway_distance"], MEASURABLE) for m in sims])
        self.patience = np.array([m["stall_time"] for m in sims])
        self.horizon = np.array([m["clearance_horizon"] for m in sims])
        self.every = np.array([m["record_every"] for m in sims])
        self.last = np.array([math.ceil(m["duration"] / m["dt"] - 1e-9) for m in sims])
        self.alpha = np.array([c.alpha for c in controls])
        self.beta = np.array([c.beta for c in controls])
        self.detection = np.array([
            c.detection_radius if c.detection_radius > 0 and (
                len(sc.obstacle_radii) or sc.walls is not None) else -np.inf
            for c, sc in zip(controls, scenarios, strict=True)])
        self.gains = np.array([[c.track_gain, c.max_speed, c.cruise_speed, c.slow_radius]
                               for c in controls])
        self.potential = np.array([[p.step, p.w_a, *p.arguments()] for p in pots])
        self.team = np.array([[p.team_weight, p.team_sigma, 0.0] for p in pots])
        self.team_on = np.array([c.team_avoidance and n > 1 for c in controls])
        self.closing = np.array([  # with_closing_teammates's detection radius, or -inf
            c.detection_radius if c.team_avoidance and c.team_horizon > 0
            and c.detection_radius > 0 and n > 1 else -np.inf for c in controls])
        self.team_horizon = np.array([c.team_horizon for c in controls])
        self.team_range = np.array([p.team_range for p in pots])
        self.accel_limit = np.array([c.accel_limit for c in controls])
        self.laplacians = [scipy.sparse.csr_array(graph.laplacian(sc.adjacency))
                           for sc in scenarios]
        escape = EscapeParams.of(controls)
        self.escape = BoundaryEscape(escape, n) if escape.on.any() else None
        """Every run's boundary following (``control.escape``), None when no run escapes."""
        self.escaping = (self.escape.escaping if self.escape is not None
                         else np.zeros(len(scenarios), dtype=bool))
        """Whether run k's leader (any agent of it, without a leader) follows a boundary:
        its stall watch waits meanwhile."""
        self._scenes: dict[int, EscapeScene] = {}
        self.term, self.slope = kernels.kind_callbacks(pots[0].kind)
        self.team_term, self.team_slope = kernels.kind_callbacks("gaussian")
        self.headings = potentials.heading_directions(pots[0].headings)
        self.reach = max(max(m["clearance_horizon"], neighbour_horizon(
            c.detection_radius, sc.potential, sc.radius, scenario_obstacles(sc)))
            for m, c, sc in zip(sims, controls, scenarios, strict=True))
        world_walls = pack.world_walls
        self.obstacles = Obstacles(np.concatenate([sc.obstacle_centers.reshape(-1, 2) + o
                                                   for sc, o in zip(scenarios, offsets,
                                                                    strict=True)]),
                                   np.concatenate([sc.obstacle_radii for sc in scenarios]),
                                   walls=world_walls)
        k = len(scenarios)
        capacity = int(max(self.last // self.every)) + 2
        self.size = np.zeros(k, dtype=np.int64)
        self.rec_t = _recording((k, capacity))
        self.rec_x = _recording((k, capacity, n, 2))
        self.rec_v = _recording((k, capacity, n, 2))
        self.rec_modes = _recording((k, capacity, n), np.int8)
        self.rec_error = _recording((k, capacity))
        self.rec_gaps = _recording((k, 3, capacity))
        # what changes, by run
        self.best = np.full(k, np.inf)
        self.since = np.zeros(k)
        self.gaps = np.full((k, 3), np.inf)
        self.modes = np.zeros((k, n), dtype=np.int8)
        self.summary = np.full((k, 5), np.nan)
        self.ids = np.zeros(0, dtype=np.intp)
        self.place(np.arange(k))

    def place(self, ids: np.ndarray) -> None:
        """The runs ``ids`` are the ones in the shared space now, rows in this order."""
        self.ids = ids = np.asarray(ids, dtype=np.intp)
        self.rows = {name: getattr(self, name)[ids] for name in (
            "leader", "goal", "offset", "tolerance", "formation_tolerance", "runaway",
            "patience", "horizon", "every", "last", "gains", "potential", "team")}
        self.rows.update({name: getattr(self, name)[ids].reshape(-1, *getattr(
            self, name).shape[2:]) for name in ("h", "radius")})
        def agents(values: np.ndarray) -> np.ndarray:
            """Each run's value, once for each of its agents."""
            return np.repeat(values[ids], self.n)

        self.agent_alpha, self.agent_beta = agents(self.alpha), agents(self.beta)
        self.agent_detection, self.agent_range = agents(self.detection), agents(self.team_range)
        self.agent_team = agents(self.team_on)
        self.agent_closing, self.agent_horizon = agents(self.closing), agents(self.team_horizon)
        self.limited = [r for r, k in enumerate(ids) if math.isfinite(self.accel_limit[k])]
        self.laplacian = scipy.sparse.block_diag([self.laplacians[k] for k in ids],
                                                 format="csr") if len(ids) else None
        self.lists = ObstacleNeighbours(self.obstacles, self.rows["radius"], self.reach)

    def _measure(self, step: int, t: float, checking: bool) -> np.ndarray:
        """Measure (and when ``checking``, check) and record the state at ``step``;
        returns every run's status (:data:`pmform.sim.kernels.RUNNING`, ...)."""
        pack, rows, ids = self.pack, self.rows, self.ids
        x, v = pack.x, pack.v
        agent, capsule, gap = self.lists.gaps(x)
        status = np.zeros(len(ids), dtype=np.int8)
        gaps, best, since, summary = (self.gaps[ids], self.best[ids], self.since[ids],
                                      self.summary[ids])
        kernels.packed_measure(x, rows["h"], self.n, rows["leader"], rows["goal"], agent,
                               capsule, gap, self.obstacles.is_wall, rows["radius"],
                               rows["runaway"],
                               rows["tolerance"], rows["formation_tolerance"],
                               rows["patience"], self.escaping[ids], best, since, checking,
                               step % pack.substeps == 0, t, gaps, summary, status)
        kernels.packed_record(step, t, x, v, rows["offset"], self.n,
                              self.modes[ids].reshape(-1), summary, gaps, rows["horizon"],
                              rows["every"], rows["last"], status, ids, self.size,
                              self.rec_t, self.rec_x, self.rec_v, self.rec_modes,
                              self.rec_error, self.rec_gaps)
        self.gaps[ids], self.best[ids], self.since[ids] = gaps, best, since
        self.summary[ids] = summary
        return status

    def start(self) -> None:
        """t = 0: a control tick, then the first sample, as :meth:`_Run.start`."""
        self.tick(0.0)
        self._measure(0, 0.0, checking=False)

    def after_physics(self, step: int, t: float) -> list[tuple[int, str, str]]:
        """The stages after the physics step at ``step`` (``t = step · dt``) but the control
        tick; returns ``(run, status, reason)`` of the runs that ended."""
        status = self._measure(step, t, checking=True)
        ended = []
        last = self.rows["last"]
        for r in np.flatnonzero((status != kernels.RUNNING) | (last == step)).tolist():
            k = int(self.ids[r])
            code = status[r]
            sc = self.pack.scenarios[k]
            if code == kernels.GOAL:
                ended.append((k, "goal_reached", goal_reason(t)))
            elif code == kernels.DIVERGED:
                ended.append((k, "diverged", divergence(
                    self.summary[k, 3], sc.data["simulation"]["runaway_distance"], t)))
            elif code == kernels.STALLED:
                ended.append((k, "stalled", stall_reason(sc.data["simulation"]["stall_time"],
                                                         t)))
            else:
                ended.append((k, "finished", "reached simulation.duration"))
        return ended

    def tick(self, t: float) -> None:
        """The control tick of every run at time ``t``: its inputs (the switching scheme,
        §IV, with the teammates' repulsion, the boundary escape and the acceleration limit)
        held from now on."""
        pack, rows, n = self.pack, self.rows, self.n
        x, v = pack.x, pack.v
        m = len(x)
        agent, _, gap = self.lists.gaps(x)           # obstacles and walls alike
        near = np.zeros(m, dtype=bool)
        near[agent[gap < self.agent_detection[agent]]] = True
        obstacle_near = near
        # one search of close pairs serves both the closing teammates and the repulsion:
        # a flagged pair's gap is below horizon · closing speed, which the speeds bound
        closing = min(float(self.agent_closing.max(initial=-np.inf)),
                      float(self.agent_horizon.max(initial=0.0))
                      * kernels.relative_speed_bound(v))
        repelling = (float(self.agent_range[self.agent_team].max())
                     if self.agent_team.any() else -np.inf)
        limit = max(closing, repelling)
        found = kernels.close_pairs(x, rows["radius"], limit)[:3] if limit > 0 else None
        if closing > 0:               # teammates closing fast count as detected, by run
            pair_first, pair_second, _ = found
            keep = (pair_first // n == pair_second // n) & (self.agent_closing[pair_first] > 0)
            near, _ = kernels.flag_closing(near, x, v, rows["radius"], pair_first[keep],
                                           pair_second[keep], self.agent_closing,
                                           self.agent_horizon)
        obstacles = self.obstacles
        lap = self.laplacian
        h = rows["h"]
        u = kernels.laplacian_feedback(lap.indptr, lap.indices, lap.data, x, v, h,
                                       self.agent_alpha, self.agent_beta)
        first, capsule = self.lists.by_agent(x)
        pair_first = pair_second = np.zeros(0, dtype=np.int64)
        if repelling > 0:
            pair_first, pair_second, pair_gap = close_teammates(found, rows["radius"], h,
                                                                repelling)
            keep = self.agent_team[pair_first] & (pair_gap < self.agent_range[pair_first])
            pair_first, pair_second = pair_first[keep], pair_second[keep]
        team_start, team_other = kernels.pairs_by_agent(m, pair_first, pair_second)
        modes = np.empty(m, dtype=np.int8)
        kernels.packed_switching(u, modes, x, v, near, n, rows["leader"], rows["goal"], h,
                                 first, capsule, obstacles.starts, obstacles.ends,
                                 obstacles.capsule_radii, rows["radius"], self.headings,
                                 self.term, rows["potential"],
                                 team_start, team_other % n, self.team_term, rows["team"],
                                 rows["gains"], (FORMATION, AVOIDING, LEADER))
        grad = None
        if len(pair_first):
            order = np.argsort(pair_first // n, kind="stable")
            pair_first, pair_second = pair_first[order], pair_second[order]
            pair_start = np.searchsorted(pair_first // n, np.arange(len(self.ids) + 1))
            grad = kernels.packed_team_gradient(x, pair_first, pair_second, pair_start, n,
                                                rows["radius"], self.team_slope, rows["team"])
            clear = modes != AVOIDING
            u[clear] -= grad[clear]
        if self.escape is not None:
            self._escape(x, v, t, u, obstacle_near, team_start, team_other, grad)
        for r in self.limited:
            u[r * n:(r + 1) * n] = limit_acceleration(u[r * n:(r + 1) * n],
                                                      self.accel_limit[self.ids[r]])
        pack.u[:] = u
        pack.held = False
        self.modes[self.ids] = modes.reshape(-1, n)

    def _scene(self, k: int) -> EscapeScene:
        """What run k's boundary following reads of its scene (its capsules, in the shared
        coordinates)."""
        if k not in self._scenes:
            obs, pack = self.obstacles, self.pack
            mine = np.r_[pack.obstacle_base[k]:pack.obstacle_base[k + 1],
                         obs.count + pack.wall_base[k]:obs.count + pack.wall_base[k + 1]]
            leader = int(self.leader[k])
            gain, fastest, cruise = self.gains[k, :3].tolist()   # track_gain, max, cruise
            self._scenes[k] = EscapeScene(obs.starts[mine], obs.ends[mine],
                                          obs.capsule_radii[mine], self.term, self.slope,
                                          np.ascontiguousarray(self.potential[k, 2:]),
                                          self.radius[k], None if leader < 0 else leader,
                                          cruise, fastest, gain)
        return self._scenes[k]

    def _escape(self, x: np.ndarray, v: np.ndarray, t: float, u: np.ndarray,
                near: np.ndarray, team_start: np.ndarray, team_other: np.ndarray,
                grad: np.ndarray | None) -> None:
        """The boundary escape of every run (:class:`pmform.sim.escape.BoundaryEscape`):
        its bookkeeping in one pass, then a turn in Python for each run with an agent
        marked or following, which replaces its rows of ``u``; ``near`` marks the agents
        within the detection radius of an obstacle or a wall, ``team_start``,
        ``team_other`` the teammates by agent and ``grad`` the gradient of their
        repulsion (None without a pair)."""
        escape, rows, ids, n = self.escape, self.rows, self.ids, self.n
        target, marks, acting = escape.watch(x, rows["h"], ids, rows["leader"], rows["goal"],
                                             near, t, rows["gains"][:, 3])
        for r in np.flatnonzero(acting).tolist():
            k, a = int(ids[r]), r * n
            mine = slice(a, a + n)

            def beside(i: int, a: int = a) -> np.ndarray:
                return team_other[team_start[a + i]:team_start[a + i + 1]] - a

            def team(mine: slice = mine) -> np.ndarray:
                return -grad[mine] if grad is not None else np.zeros((n, 2))

            scene = self._scene(k)
            u[mine] = escape.respond(k, scene, x[mine], v[mine], t, u[mine], target[mine],
                                     marks[mine], beside, team)

    def result(self, k: int, status: str, reason: str, steps: int, t: float,
               wall_time: float) -> Result:
        """The Result of run ``k``, ended at ``steps`` (time ``t``), as alone; its arrays
        are views of the pack's recording (which lives as long as one of them does)."""
        sc, size = self.pack.scenarios[k], self.size[k]
        arrays = dict(t=self.rec_t[k, :size], positions=self.rec_x[k, :size],
                      velocities=self.rec_v[k, :size], modes=self.rec_modes[k, :size],
                      formation_error=self.rec_error[k, :size],
                      clearance_obstacle=self.rec_gaps[k, 0, :size],
                      clearance_agents=self.rec_gaps[k, 1, :size])
        if sc.walls is not None:
            arrays["clearance_walls"] = self.rec_gaps[k, 2, :size]
        result = finished_result(sc, arrays, self.pack.slots[k].contacts.episodes, status,
                                 reason, t if status == "goal_reached" else None, steps,
                                 wall_time, sc.goal)
        if self.escape is not None and self.escape.params.on[k]:
            result.metrics["escape_episodes"] = int(self.escape.counts[k])
        return result

    def detach(self, k: int) -> tuple[_Run, _RunState]:
        """Run ``k`` as a :class:`pmform.sim.loop._Run` of its own from now on, with its
        state, held input, modes, recording and stall watch as they are."""
        pack = self.pack
        sc, slot = pack.scenarios[k], pack.slots[k]
        run = _Run(sc, world=slot)
        x, v = slot.state()
        goal = sc.data["goal"]
        s = _RunState(h=sc.offsets, goal=sc.goal, goal_xy=(float(sc.goal[0]),
                                                           float(sc.goal[1])),
                      tolerance=goal["tolerance"],
                      formation_tolerance=goal["formation_tolerance"], x=x, v=v,
                      u=pack.u[slot.rows].copy(), modes=self.modes[k].copy(),
                      error=float(self.summary[k, 0]), gap_obstacle=self.gaps[k, 0],
                      gap_agents=self.gaps[k, 1], gap_walls=self.gaps[k, 2])
        rec, size = run.rec, self.size[k]
        rec.t[:size], rec.positions[:size] = self.rec_t[k, :size], self.rec_x[k, :size]
        rec.velocities[:size], rec.modes[:size] = self.rec_v[k, :size], self.rec_modes[k, :size]
        rec.formation_error[:size] = self.rec_error[k, :size]
        rec.clearance_obstacle[:size] = self.rec_gaps[k, 0, :size]
        rec.clearance_agents[:size] = self.rec_gaps[k, 1, :size]
        if rec.clearance_walls is not None:
            rec.clearance_walls[:size] = self.rec_gaps[k, 2, :size]
        rec.size = size
        run.stall.best, run.stall.since = float(self.best[k]), float(self.since[k])
        if run.builtin.escape is not None:
            run.builtin.escape.adopt(self.escape, k, slot.offset)
        return run, s


class _Pack:
    """The shared world of a pack, its runs and its loop (see the module docstring)."""

    def __init__(self, scenarios: Sequence[Scenario], passes: bool | None = None) -> None:
        check_packable(scenarios)
        self.scenarios = scenarios
        self.n_agents = n = scenarios[0].n_agents
        self.substeps = scenarios[0].substeps
        self.dt = scenarios[0].data["simulation"]["dt"]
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
        self.passes = _Passes(self) if (passes_fit(scenarios) if passes is None
                                        else passes) else None
        self.own: dict[int, tuple[_Run, _RunState | None, Callable, Callable]] = {}
        """The runs whose own stages run for them: all without passes, else those that left
        their fence; each with its state, physics step and the stages after it."""
        if self.passes is None:
            for k, sc in enumerate(scenarios):
                run = _Run(sc, world=self.slots[k])
                self.own[k] = run, None, run.stages()[0], run.advance()

    def _shared_world(self, scenarios: Sequence[Scenario], offsets: np.ndarray) -> World:
        """One World holding every run's agents, obstacles and walls, each run's translated
        by its offset (agents numbered run by run, then obstacles and walls)."""
        sim = scenarios[0].data["simulation"]
        moved = [o[None] for o in offsets]

        def joined(name: str, translated: bool) -> np.ndarray:
            parts = [getattr(sc, name) for sc in scenarios]
            if translated:
                parts = [p.reshape(-1, 2) + o for p, o in zip(parts, moved, strict=True)]
            return np.concatenate(parts)

        self.world_walls = None
        if any(sc.walls is not None for sc in scenarios):
            self.world_walls = (joined("wall_starts", True), joined("wall_ends", True),
                                joined("wall_radii", False))
        return World(joined("positions", True), joined("velocities", False),
                     radius=joined("radius", False), mass=joined("mass", False),
                     obstacle_centers=joined("obstacle_centers", True),
                     obstacle_radii=joined("obstacle_radii", False), walls=self.world_walls,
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
        self._centers = self.layout.centers[np.array(packed, dtype=np.intp)]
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
        bad = kernels.outside_fences(self.x, self.v, self._centers, self.n_agents,
                                     layout.fence, layout.reach / self.dt)
        return np.array(self._packed)[bad].tolist() if bad.any() else []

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
        passes, own, world, dt = self.passes, self.own, self.world, self.dt
        own.update({k: (run, run.start(), physics, advance)
                    for k, (run, _, physics, advance) in own.items()})
        if passes is not None:
            passes.start()
        results: list[Result | None] = [None] * len(self.scenarios)
        bar = tqdm(total=len(self.scenarios), unit="run", disable=not progress, leave=False)
        started = time.perf_counter()
        step = 0
        while self.live:
            step += 1
            t = step * dt
            if self._packed:
                if not self.held:
                    world.apply_accelerations(self.u)
                    self.held = True
                world.step(dt)
                self.x, self.v = world.state()
            ended = []
            if passes is not None and len(passes.ids):
                for k, status, reason in passes.after_physics(step, t):
                    results[k] = passes.result(k, status, reason, step, t,
                                               time.perf_counter() - started)
                    ended.append(k)
            for k, (run, s, physics, advance) in own.items():
                physics(s, step)
                if advance(s, step):
                    results[k] = run.result(s, step, time.perf_counter() - started)
                    ended.append(k)
            for k in ended:
                own.pop(k, None)
            if passes is not None and len(passes.ids) and step % self.substeps == 0:
                passes.tick(t)
            leaving = [k for k in self._outside() if k not in ended]
            for k in leaving:
                if k not in own:
                    run, s = passes.detach(k)
                    own[k] = run, s, run.stages()[0], run.advance()
                self._leave(k, own[k][1])
            if ended or leaving:
                rows = [self.slots[k].rows for k in set(ended) | set(leaving)
                        if k in self._packed]
                if rows:
                    world.remove_agents(world.present[np.concatenate(
                        [np.arange(r.start, r.stop) for r in rows])])
                self.live = [k for k in self.live if k not in ended]
                self._place()
                if passes is not None:
                    passes.place([k for k in self._packed if k not in own])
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
        bound, and for what ties and contacts can change); ``wall_time`` is the pack's time
        until the run ended. The arrays of the Results are views of the pack's recording.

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
