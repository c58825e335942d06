"""Which agents are close to which obstacles, walls and each other, cheaply, every step.

Surface distances are needed every physics step (minimum clearance) and every control tick
(who is inside the detection radius). Computing all N x M agent-obstacle and N^2 / 2
agent-agent distances each step costs more than the physics itself for large teams.

Obstacles and walls are one primitive here, the **capsule**: a segment grown by a radius. A
wall is a segment of its half-thickness (pymunk's ``Segment``), a circular obstacle, standing
or moving, the zero-length case (both ends at its centre). :class:`Obstacles` holds them as
one set of rows, :class:`ObstacleNeighbours` keeps one Verlet list of agent-capsule pairs,
measured by one gap kernel (:func:`pmform.sim.kernels.listed_gaps`), which the controller's
detection and laws read once per control tick.

The pairs whose surfaces are within ``horizon + skin`` are found on a grid of cells
(:func:`pmform.sim.kernels.capsule_pairs`, which finds what
:func:`pmform.core.capsules.close_pairs` states), and the list is rebuilt only when some
agent, or some moving obstacle, has moved more than ``skin / 2`` since the last build.
Between rebuilds every pair whose surface distance is below ``horizon`` is in the list, so
the distances reported below ``horizon`` are exact.

The clearances of every physics step need only the smallest gaps, so they keep shorter
lists, of the pairs within a skin of the closest: agent-obstacle and agent-wall pairs
(:class:`ObstacleClearance`) and agent pairs (:class:`AgentClearance`), each rebuilt on a
grid of cells when the agents have moved too far for its minimum to be exact.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from ..core import capsules
from . import kernels


class Obstacles:
    """The circular obstacles and walls present now, as capsules, as the controller and the
    clearance measurement see them.

    Capsule rows ``0..M-1`` are the circular obstacles (segments of zero length at their
    centres), rows ``M..M+W-1`` the walls, in the scenario's order.

    Parameters
    ----------
    centers, radii : (M, 2) and (M,) arrays
        Obstacles present now.
    moving : (M,) bool array, optional
        Which of them move (their rows are updated with :meth:`move`).
    ids : (M,) int array, optional
        Their numbers in the scenario (default ``0..M-1``): rows are positions in these
        arrays, ids are what contacts and recordings call the obstacles.
    walls : tuple of (starts, ends, radii), optional
        Wall segments, as :func:`pmform.core.potentials.wall_potential` takes them.

    Attributes
    ----------
    starts, ends : (M + W, 2) arrays
        The capsules' segments.
    capsule_radii : (M + W,) array
        Their radii: the obstacles' radii, then the walls' half-thicknesses.
    capsule_velocities : (M + W, 2) array
        Their velocities (zero but for the moving obstacles).
    is_wall : (M + W,) bool array
    version : int
        Goes up whenever the set of obstacles is replaced; neighbour lists rebuild on it.
    moves : int
        Goes up whenever the moving obstacles move.
    """

    def __init__(self, centers: ArrayLike, radii: ArrayLike, moving: ArrayLike | None = None,
                 ids: ArrayLike | None = None,
                 walls: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        self.version = -1
        self.moves = 0
        self.walls = walls
        self.replace(centers, radii, moving, ids)

    def replace(self, centers: ArrayLike, radii: ArrayLike, moving: ArrayLike | None = None,
                ids: ArrayLike | None = None) -> None:
        """A new set of obstacles (after an event added, moved or removed one)."""
        centers = np.array(centers, dtype=float).reshape(-1, 2)
        radii = np.array(radii, dtype=float).reshape(-1)
        m = self.count = len(radii)
        self.moving = np.zeros(m, dtype=bool) if moving is None else np.asarray(moving, bool)
        self.ids = np.arange(m) if ids is None else np.asarray(ids, dtype=np.intp)
        self.moving_rows = np.flatnonzero(self.moving)
        self.starts, self.ends, self.capsule_radii = capsules.as_capsules(centers, radii,
                                                                          self.walls)
        self.capsule_velocities = np.zeros_like(self.starts)
        self.is_wall = np.arange(len(self.capsule_radii)) >= m
        self.version += 1

    @property
    def centers(self) -> np.ndarray:
        """(M, 2) centres of the circular obstacles (a view of their capsule rows)."""
        return self.starts[:self.count]

    @property
    def radii(self) -> np.ndarray:
        """(M,) radii of the circular obstacles."""
        return self.capsule_radii[:self.count]

    @property
    def velocities(self) -> np.ndarray:
        """(M, 2) velocities of the circular obstacles."""
        return self.capsule_velocities[:self.count]

    def move(self, positions: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Current centres of the moving obstacles, in row order, and their velocities
        (what the safety filter's barriers of moving obstacles read)."""
        self.starts[self.moving_rows] = positions
        self.ends[self.moving_rows] = positions
        if velocities is not None:
            self.capsule_velocities[self.moving_rows] = velocities
        self.moves += 1

    @property
    def largest_radius(self) -> float:
        """Largest radius of an obstacle or wall (0 when there is none)."""
        return float(self.capsule_radii.max(initial=0.0))


class ObstacleNeighbours:
    """Agent-capsule surface distances within ``horizon``, from one Verlet list.

    Parameters
    ----------
    obstacles : Obstacles
        Shared, live: moved and replaced by the simulation loop.
    agent_radius : (N,) array
    horizon : float
        Distances below it are exact; pairs farther apart may be missing.
    skin : float
        Extra reach of the list; larger means fewer rebuilds and longer lists.
    """

    def __init__(self, obstacles: Obstacles, agent_radius: ArrayLike, horizon: float,
                 skin: float = 8.0) -> None:
        self.horizon, self.skin = float(horizon), float(skin)
        self.obstacles = obstacles
        self.agent_radius = np.asarray(agent_radius, dtype=float)
        self._version = None
        self._built_at = self._capsules_at = self._checked = None
        self._measured_for = self._measured = None
        self.agent = self.capsule = np.zeros(0, dtype=np.intp)
        self.first = np.zeros(len(self.agent_radius) + 1, dtype=np.intp)
        self._radius_sum = np.zeros(0)

    def _rebuild(self, x: np.ndarray) -> None:
        """List every agent-capsule pair whose surfaces are closer than ``horizon + skin``."""
        obs = self.obstacles
        self._version = obs.version
        agent, capsule, _ = kernels.capsule_pairs(x, self.agent_radius, obs.starts, obs.ends,
                                                  obs.capsule_radii, self.horizon + self.skin)
        self.agent, self.capsule = agent, capsule
        self._radius_sum = self.agent_radius[agent] + obs.capsule_radii[capsule]
        self.first = np.searchsorted(agent, np.arange(len(x) + 1))
        self._built_at, self._capsules_at = x.copy(), obs.starts.copy()

    def _measure(self, x: np.ndarray) -> np.ndarray:
        """The gaps of the listed pairs, the list brought up to date first.

        The answer for the last ``x`` is kept (until the obstacles move or change): the
        controller's laws read the list several times a control tick on the same state
        array, so the distances are computed once. (State arrays are fresh each step and
        never written to.)"""
        obs = self.obstacles
        now = (obs.version, obs.moves)
        if x is self._checked and now == self._measured_for:
            return self._measured
        if not len(obs.capsule_radii):
            self.agent = self.capsule = np.zeros(0, dtype=np.intp)
            self.first = np.zeros(len(x) + 1, dtype=np.intp)
            self._checked, self._measured_for, self._measured = x, now, np.zeros(0)
            return self._measured
        stale = True
        if (self._version == obs.version and self._built_at is not None
                and self._built_at.shape == x.shape):
            stale, gap = kernels.current_listed_gaps(
                x, self._built_at, 0.5 * self.skin, obs.starts, self._capsules_at,
                self.agent, self.capsule, obs.ends, self._radius_sum)
        if stale:
            self._rebuild(x)
            gap = kernels.listed_gaps(x, self.agent, self.capsule, obs.starts, obs.ends,
                                      self._radius_sum)
        self._checked, self._measured_for, self._measured = x, now, gap
        return gap

    def gaps(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(agent, capsule, gap)`` for the listed pairs; every pair with gap < horizon is
        among them."""
        gap = self._measure(x)
        return self.agent, self.capsule, gap

    def pairs_within(self, x: np.ndarray, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """``(agent, capsule)``: every agent-obstacle and agent-wall pair whose surfaces are
        closer than ``distance`` (<= horizon)."""
        agent, capsule, gap = self.gaps(x)
        keep = gap < distance
        return agent[keep], capsule[keep]

    def by_agent(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The list grouped by agent: ``(first, capsule)``, where agent i's capsules are
        ``capsule[first[i]:first[i + 1]]``; every obstacle and wall whose gap to agent i is
        below ``horizon`` is among them."""
        self._measure(x)
        return self.first, self.capsule

    def near(self, x: np.ndarray, distance: float) -> tuple[np.ndarray, bool]:
        """(N,) bool: agents whose surface is closer than ``distance`` (<= horizon) to an
        obstacle's or a wall's surface; and whether there is any."""
        agent, _, gap = self.gaps(x)
        return kernels.flag_agents(len(x), agent, gap, distance)


class ObstacleClearance:
    """The smallest agent-obstacle and agent-wall surface distances of each state, each
    capped at ``horizon``, kept exactly by a Verlet list of the closest pairs.

    As :class:`AgentClearance` does for agent pairs: the list holds every agent-obstacle
    pair whose gap was below ``limit = min(smallest obstacle gap, horizon) + skin`` when it
    was built, and every agent-wall pair below the same limit of the walls
    (:func:`pmform.sim.kernels.capsule_pairs`). A pair outside it had a gap of at least its
    limit then; once the agents have moved by at most ``D`` and the capsules by at most
    ``E`` (:func:`pmform.sim.kernels.listed_capsule_minima`), its gap is at least
    ``limit - D - E``. So while each smallest listed gap (capped at ``horizon``) is below
    that bound it is the answer, and otherwise the list is built again; a new set of
    obstacles builds it again too. The list is short (the pairs within ``skin`` of the
    closest), where the controller's list of everything within its reach
    (:class:`ObstacleNeighbours`) is long, so measuring each physics step costs a pass over
    the agents and a few pairs.

    Parameters
    ----------
    obstacles : Obstacles
        The same live rows the controller's lists read.
    agent_radius : (N,) array
    horizon : float
        Gaps at or beyond it are reported as ``horizon``.
    skin : float
        Extra reach of the list; larger means fewer rebuilds and longer lists.
    """

    def __init__(self, obstacles: Obstacles, agent_radius: ArrayLike, horizon: float,
                 skin: float = 2.0) -> None:
        self.obstacles = obstacles
        self.agent_radius = np.asarray(agent_radius, dtype=float)
        self.horizon, self.skin = float(horizon), float(skin)
        self._version = None
        self._last = (self.horizon, self.horizon)     # the last answers: obstacles, walls

    def _rebuild(self, x: np.ndarray) -> tuple[float, float]:
        """List the pairs within ``min(gap, horizon) + skin`` of each kind; the two gaps."""
        obs = self.obstacles
        cap = self.horizon + self.skin
        limits = [min(last, self.horizon) + self.skin for last in self._last]
        while True:
            agent, capsule, gap = kernels.capsule_pairs(x, self.agent_radius, obs.starts,
                                                        obs.ends, obs.capsule_radii,
                                                        max(limits))
            wall = obs.is_wall[capsule]
            found = [gap[~wall].min(initial=np.inf), gap[wall].min(initial=np.inf)]
            # a kind with no pair below a limit short of the horizon has moved away from
            # the agents: its gap is unknown, so search wider
            short = [k for k in (0, 1) if found[k] >= limits[k] and limits[k] < self.horizon]
            if not short:
                break
            for k in short:
                limits[k] = min(max(2.0 * limits[k], limits[k] + self.skin), cap)
        smallest = [min(float(found[k]), self.horizon) for k in (0, 1)]
        # every pair below its kind's limit is listed; a limit never exceeds the search's
        self._limits = [min(smallest[k] + self.skin, limits[k]) for k in (0, 1)]
        keep = gap < np.where(wall, self._limits[1], self._limits[0])
        self.agent, self.capsule = agent[keep], capsule[keep]
        self._radius_sum = self.agent_radius[self.agent] + obs.capsule_radii[self.capsule]
        self._built_at, self._capsules_at = x.copy(), obs.starts.copy()
        self._version = obs.version
        return smallest[0], smallest[1]

    def min_gaps(self, x: np.ndarray) -> tuple[float, float]:
        """``(obstacle, wall)``: the smallest agent-obstacle and agent-wall surface
        distances, each ``horizon`` if none is closer (``x`` finite: the loop checks that
        first)."""
        obs = self.obstacles
        if self._version == obs.version and self._built_at.shape == x.shape:
            obstacle, wall, moved = kernels.listed_capsule_minima(
                x, self._built_at, obs.starts, self._capsules_at, self.agent, self.capsule,
                obs.ends, self._radius_sum, obs.is_wall)
            answer = min(obstacle, self.horizon), min(wall, self.horizon)
            if answer[0] <= self._limits[0] - moved and answer[1] <= self._limits[1] - moved:
                self._last = answer
                return answer
        self._last = self._rebuild(x)
        return self._last

    def listed(self, x: np.ndarray) -> tuple | None:
        """What a compiled pass measures the list with, as :meth:`min_gaps` does
        (:mod:`pmform.sim.substeps`): ``(built_at, starts, starts0, agent, capsule, ends,
        radius_sum, is_wall, obstacle_limit, wall_limit)``, the arguments of
        :func:`pmform.sim.kernels.listed_capsule_minima` after ``x`` and the two bounds'
        limits; None when the list must be built first (none yet, or the obstacles
        changed)."""
        obs = self.obstacles
        if self._version != obs.version or self._built_at.shape != x.shape:
            return None
        return (self._built_at, obs.starts, self._capsules_at, self.agent, self.capsule,
                obs.ends, self._radius_sum, obs.is_wall, self._limits[0], self._limits[1])

    @property
    def last(self) -> tuple[float, float]:
        """The last answers ``(obstacle, wall)``, where the next rebuild starts its search."""
        return self._last

    @last.setter
    def last(self, answers: tuple[float, float]) -> None:
        """Answers found from the list elsewhere (:meth:`listed`), as :meth:`min_gaps` keeps
        its own."""
        self._last = answers


class AgentClearance:
    """The smallest agent-agent surface distance of each state, capped at ``horizon``, kept
    exactly by a Verlet list of the closest pairs.

    The list holds every pair whose gap was below ``limit = min(smallest gap, horizon) +
    skin`` when it was built (:func:`pmform.sim.kernels.close_pairs`). A pair outside it had a
    gap of at least ``limit`` then; once the agents have moved by at most ``D`` relative to
    one another (the team's common motion taken out), its gap is at least ``limit - 2D``.
    So while the list's smallest gap is below that bound it is the answer, and otherwise
    the list is built again. The list is kept closest first, so that each step measures
    only the pairs that could be the closest now (:func:`pmform.sim.kernels.listed_pair_gaps`):
    in a formation, whose neighbours are all about as far apart, that is a few of them.
    """

    def __init__(self, agent_radius: ArrayLike, horizon: float, skin: float = 2.0) -> None:
        self.agent_radius = np.ascontiguousarray(agent_radius, dtype=float)
        self.horizon, self.skin = float(horizon), float(skin)
        self._built_at: np.ndarray | None = None
        self._last = self.horizon

    def _rebuild(self, x: np.ndarray) -> float:
        """List the pairs within ``min(gap, horizon) + skin`` of each other; the gap."""
        cap = self.horizon + self.skin
        limit = min(self._last, self.horizon) + self.skin
        while True:
            first, second, gap, finite = kernels.close_pairs(x, self.agent_radius, limit)
            if not finite:
                self._built_at = None
                return np.nan
            if len(gap) or limit >= cap:
                break
            limit = min(max(2.0 * limit, limit + self.skin), cap)   # the gap has grown
        smallest = min(float(gap.min(initial=np.inf)), self.horizon)
        self._limit = min(smallest + self.skin, limit)     # every pair below it is listed
        keep = np.flatnonzero(gap < self._limit)
        keep = keep[np.argsort(gap[keep], kind="stable")]    # closest first: see the kernel
        self._first, self._second, self._built_gap = first[keep], second[keep], gap[keep]
        self._radius_sum = self.agent_radius[self._first] + self.agent_radius[self._second]
        self._built_at = x.copy()
        return smallest

    def min_gap(self, x: np.ndarray) -> float:
        """Smallest agent-agent surface distance, or ``horizon`` if none is closer (nan for a
        state that is not finite)."""
        if len(x) < 2:
            return self.horizon
        if self._built_at is not None:
            smallest, moved = kernels.listed_pair_gaps(x, self._built_at, self._first,
                                                       self._second, self._radius_sum,
                                                       self._built_gap)
            answer = min(smallest, self.horizon)
            if answer <= self._limit - 2.0 * moved:
                self._last = answer
                return answer
        self._last = self._rebuild(x)
        return self._last

    def listed(self, x: np.ndarray) -> tuple | None:
        """What a compiled pass measures the list with, as :meth:`min_gap` does
        (:mod:`pmform.sim.substeps`): ``(built_at, first, second, radius_sum, built_gap,
        limit)``, the arguments of :func:`pmform.sim.kernels.listed_pair_gaps` after ``x``
        and the bound's limit; None when the list must be built first (none yet, or another
        number of agents). Fewer than two agents have no list and no pair: empty arrays."""
        if len(x) < 2:
            none = np.zeros(0, dtype=np.int64)
            return np.zeros((0, 2)), none, none, np.zeros(0), np.zeros(0), 0.0
        if self._built_at is None or self._built_at.shape != x.shape:
            return None
        return (self._built_at, self._first, self._second, self._radius_sum,
                self._built_gap, self._limit)

    @property
    def last(self) -> float:
        """The last answer, where the next rebuild starts its search."""
        return self._last

    @last.setter
    def last(self, answer: float) -> None:
        """An answer found from the list elsewhere (:meth:`listed`), as :meth:`min_gap`
        keeps its own."""
        self._last = answer


GROWTH = 1.1
"""How much wider than asked a list is made again when a query reaches beyond it."""


class AgentPairs:
    """The agent pairs closer than their limits, exactly, from a Verlet list.

    The list holds every pair whose surfaces were closer than ``reach + skin`` when it was
    built (:func:`pmform.sim.kernels.close_pairs`, on a grid); once the agents have moved by
    at most ``D`` relative to one another (:func:`pmform.sim.kernels.relative_motion`: a
    team moving together moves by nothing), an unlisted pair's gap is still at least
    ``reach + skin - 2D``, so while ``2D <= skin`` every pair closer than ``reach`` is
    listed, and the list is built again otherwise. A formation that holds rebuilds it
    rarely; each query is then O(N + pairs) instead of a new grid search.

    Parameters
    ----------
    agent_radius : (N,) array
    reach : float
        No pair's limit exceeds it.
    limits : callable, optional
        ``limits(first, second) -> (P,) array``: each listed pair's limit (at most
        ``reach``), computed when the list is built; ``reach`` for every pair by default.
    skin : float
    """

    def __init__(self, agent_radius: ArrayLike, reach: float,
                 limits: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                 skin: float = 2.0) -> None:
        self.agent_radius = np.ascontiguousarray(agent_radius, dtype=float)
        self.reach, self.skin = float(reach), float(skin)
        self._least = self.reach
        self._limits = limits
        self._built_at: np.ndarray | None = None

    def _rebuild(self, x: np.ndarray) -> bool:
        """List the pairs within ``reach + skin``; False when ``x`` is not finite."""
        first, second, _, finite = kernels.close_pairs(x, self.agent_radius,
                                                       self.reach + self.skin)
        if not finite:
            self._built_at = None
            return False
        first, second = kernels.sorted_pairs(len(x), first, second)     # a fixed order
        self._first, self._second = first, second
        self._radius_sum = self.agent_radius[first] + self.agent_radius[second]
        self._limit = (np.full(len(first), self.reach) if self._limits is None
                       else np.minimum(self._limits(first, second), self.reach))
        self._built_at = x.copy()
        return True

    def within(self, x: np.ndarray,
               reach: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """``(first, second, gap, finite)``: every pair ``first[k] < second[k]`` whose gap is
        below its limit and below ``reach`` (default: the list's), ordered by ``first`` then
        ``second`` (however the list was found), with those gaps; all empty and ``finite``
        False when a position is not finite. A ``reach`` beyond the list's lists the pairs
        again, to ``GROWTH`` times it; when the list is made again anyway (the agents moved),
        it is made to ``GROWTH`` times the ``reach`` asked now (never below the reach it was
        made with), so a list widened for fast agents narrows again once they slow down."""
        cap = self.reach if reach is None else float(reach)
        if cap > self.reach:
            self._built_at = None
        moved = np.nan
        if self._built_at is not None and len(x) == len(self._built_at):
            moved = kernels.relative_motion(x, self._built_at)
        if not 2.0 * moved <= self.skin:                                # nan: rebuild
            if reach is not None:
                self.reach = max(self._least, GROWTH * cap)
            if not self._rebuild(x):
                empty = np.zeros(0, dtype=np.int64)
                return empty, empty, np.zeros(0), False
        first, second, gap = kernels.listed_pairs_within(x, self._first, self._second,
                                                         self._radius_sum, self._limit, cap)
        return first, second, gap, True
