"""Which agents are close to which obstacles, walls and each other, cheaply, every step.

Surface distances are needed every physics step (minimum clearance) and every control tick
(who is inside the detection radius). Computing all N x M agent-obstacle and N^2 / 2
agent-agent distances each step costs more than the physics itself for large teams.

Agent-obstacle pairs are kept as a Verlet neighbour list: the pairs whose surfaces are within
``horizon + skin`` are found with a k-d tree, and the list is rebuilt only when some agent has
moved more than ``skin / 2`` since the last build. Between rebuilds, every pair whose surface
distance is below ``horizon`` is in the list, so the distances reported below ``horizon`` are
exact. The closest agent pairs are kept the same way, in a list rebuilt on a grid of cells
(:class:`AgentClearance`); the measurements themselves are compiled loops in
:mod:`pmform.sim.kernels`.

Verlet lists assume the obstacles stand still. :class:`Obstacles` holds the obstacles as they
are now: the standing ones and the walls go into the lists (rebuilt when an event adds, moves
or removes an obstacle), while the moving ones (usually few) are measured densely, against
every agent, each time they are asked about. With no moving obstacles and no walls, nothing
but the lists of before runs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from ..core.potentials import wall_distance
from . import kernels


class Obstacles:
    """The circular obstacles and walls present now, as the controller and the clearance
    measurement see them.

    Parameters
    ----------
    centers, radii : (M, 2) and (M,) arrays
        Obstacles present now.
    moving : (M,) bool array, optional
        Which of them move (their rows of ``centers`` are updated with :meth:`move`).
    ids : (M,) int array, optional
        Their numbers in the scenario (default ``0..M-1``): rows are positions in these
        arrays, ids are what contacts and recordings call the obstacles.
    walls : tuple of (starts, ends, radii), optional
        Wall segments, as :func:`pmform.core.potentials.wall_potential` takes them.

    Attributes
    ----------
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
        self.centers = np.array(centers, dtype=float).reshape(-1, 2)
        self.radii = np.array(radii, dtype=float).reshape(-1)
        m = len(self.radii)
        self.moving = np.zeros(m, dtype=bool) if moving is None else np.asarray(moving, bool)
        self.ids = np.arange(m) if ids is None else np.asarray(ids, dtype=np.intp)
        self.moving_rows = np.flatnonzero(self.moving)
        self.standing_rows = np.flatnonzero(~self.moving)
        self.velocities = np.zeros_like(self.centers)
        self.version += 1

    def move(self, positions: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Current centres of the moving obstacles, in row order, and their velocities
        (what the safety filter's barriers of moving obstacles read)."""
        self.centers[self.moving_rows] = positions
        if velocities is not None:
            self.velocities[self.moving_rows] = velocities
        self.moves += 1

    @property
    def largest_radius(self) -> float:
        """Largest radius of an obstacle or wall (0 when there is none)."""
        walls = 0.0 if self.walls is None else float(self.walls[2].max())
        return max(float(self.radii.max(initial=0.0)), walls)


class ObstacleNeighbours:
    """Agent-obstacle and agent-wall surface distances within ``horizon``.

    Standing obstacles and walls: Verlet lists of agent-obstacle and agent-wall pairs (the
    wall pairs are found by measuring every agent against every wall at a rebuild). Moving
    obstacles: every agent against every one of them.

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
        self._built_at: np.ndarray | None = None
        self.obstacles = obstacles
        self.agent_radius = np.asarray(agent_radius, dtype=float)
        self._version = None
        self._measured_x = self._measured = self._checked_x = None
        self._wall_measured_x = self._wall_measured = self._moving_measured = None
        self.agent = self.obstacle = np.zeros(0, dtype=np.intp)
        self.first = self.wall_first = np.zeros(len(self.agent_radius) + 1, dtype=np.intp)
        self.wall_agent = self.wall = np.zeros(0, dtype=np.intp)
        self._wall_radius_sum = np.zeros(0)

    def _refresh(self) -> None:
        """Index the standing obstacles again after the set was replaced."""
        obs = self.obstacles
        standing = obs.centers[obs.standing_rows]
        self._tree = cKDTree(standing) if len(standing) else None
        self._reach = (self.horizon + self.skin + self.agent_radius.max(initial=0.0)
                       + obs.radii.max(initial=0.0))
        self._version = obs.version
        self._built_at = None
        self.agent = self.obstacle = np.zeros(0, dtype=np.intp)
        self.first = self.wall_first = np.zeros(len(self.agent_radius) + 1, dtype=np.intp)

    def _rebuild(self, x: np.ndarray) -> None:
        if self._tree is not None:
            pairs = self._tree.sparse_distance_matrix(cKDTree(x), self._reach,
                                                      output_type="ndarray")
            by_agent = np.argsort(pairs["j"], kind="stable")
            self.agent = pairs["j"][by_agent].astype(np.intp)
            self.obstacle = self.obstacles.standing_rows[pairs["i"][by_agent]]
            self._radius_sum = (self.agent_radius[self.agent]
                                + self.obstacles.radii[self.obstacle])
        if self.obstacles.walls is not None:
            gap = wall_distance(x, *self.obstacles.walls, self.agent_radius)
            self.wall_agent, self.wall = np.nonzero(gap < self.horizon + self.skin)
            self._wall_radius_sum = (self.agent_radius[self.wall_agent]
                                     + self.obstacles.walls[2][self.wall])
        everyone = np.arange(len(x) + 1)
        self.first = np.searchsorted(self.agent, everyone)
        self.wall_first = np.searchsorted(self.wall_agent, everyone)
        self._built_at = x.copy()

    def _stale(self, x: np.ndarray) -> bool:
        """True when some agent may have moved ``skin / 2`` closer to an obstacle since the
        build."""
        if self._built_at is None or self._built_at.shape != x.shape:
            return True
        return kernels.moved_beyond(x, self._built_at, 0.5 * self.skin)

    def _current(self, x: np.ndarray) -> bool:
        """Bring the lists up to date for ``x`` (checked once per state array); False when
        there is no standing obstacle."""
        if self._version != self.obstacles.version:
            self._refresh()
        elif x is self._checked_x:
            return self._tree is not None
        if (self._tree is not None or self.obstacles.walls is not None) and self._stale(x):
            self._rebuild(x)
        self._checked_x = x
        return self._tree is not None

    def _measure(self, x: np.ndarray) -> tuple:
        """``(agent, row, gap, smallest gap)`` of the listed standing-obstacle pairs.

        The answer for the last ``x`` is kept: the loop measures the clearance and the
        controller detects obstacles on the same state array, so the distances are
        computed once. (State arrays are fresh each step and never written to.)"""
        if x is self._measured_x and self._version == self.obstacles.version:
            return self._measured
        stale = True
        if self._version == self.obstacles.version and self._built_at is not None and (
                self._tree is not None and self._built_at.shape == x.shape):
            # the staleness check and the gaps in one pass
            stale, gap, smallest = kernels.current_listed_gaps(
                x, self._built_at, 0.5 * self.skin, self.agent, self.obstacles.centers,
                self.obstacle, self._radius_sum)
            if not stale:
                self._checked_x = x
        if stale:
            if not self._current(x):
                return self.agent, self.obstacle, np.zeros(0), np.inf
            gap, smallest = kernels.listed_gaps(x, self.agent, self.obstacles.centers,
                                                self.obstacle, self._radius_sum)
        self._measured_x, self._measured = x, (self.agent, self.obstacle, gap, smallest)
        return self._measured

    def gaps(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(agent, row, gap)`` for the listed pairs with standing obstacles; every such
        pair with gap < horizon is among them."""
        return self._measure(x)[:3]

    def moving_gaps(self, x: np.ndarray) -> np.ndarray:
        """(N, K) surface distances to the K moving obstacles where they are now (kept for
        the last ``x`` until they move)."""
        obs = self.obstacles
        kept = self._moving_measured
        if kept is not None and kept[0] is x and kept[1:3] == (obs.version, obs.moves):
            return kept[3]
        c = obs.centers[obs.moving_rows]
        dx, dy = x[:, 0, None] - c[:, 0], x[:, 1, None] - c[:, 1]
        gap = np.sqrt(dx * dx + dy * dy) - self.agent_radius[:, None] - obs.radii[obs.moving_rows]
        self._moving_measured = x, obs.version, obs.moves, gap
        return gap

    def wall_gaps(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(agent, gap)`` for the listed agent-wall pairs; every pair with gap < horizon
        is among them. Kept for the last ``x``, like :meth:`gaps`."""
        if x is self._wall_measured_x:
            return self._wall_measured
        self._current(x)
        starts, ends, _ = self.obstacles.walls
        gap = kernels.listed_wall_gaps(x, self.wall_agent, starts, ends, self.wall,
                                       self._wall_radius_sum)
        self._wall_measured_x, self._wall_measured = x, (self.wall_agent, gap)
        return self._wall_measured

    def pairs_within(self, x: np.ndarray,
                     distance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(agent, row, wall_agent, wall)``: every agent–obstacle pair (moving ones
        included) and agent–wall pair whose surfaces are closer than ``distance`` (<=
        horizon), as obstacle rows and wall numbers."""
        agent, row, gap = self.gaps(x)
        keep = gap < distance
        agent, row = agent[keep], row[keep]
        moving = self.obstacles.moving_rows
        if len(moving):
            who, which = np.nonzero(self.moving_gaps(x) < distance)
            agent, row = np.concatenate([agent, who]), np.concatenate([row, moving[which]])
        if self.obstacles.walls is None:
            return agent, row, agent[:0], row[:0]
        wall_agent, gap = self.wall_gaps(x)
        keep = gap < distance
        return agent, row, wall_agent[keep], self.wall[keep]

    def by_agent(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The lists grouped by agent: ``(first, row, wall_first, wall)``, where agent i's
        standing obstacles are ``row[first[i]:first[i + 1]]`` and its walls
        ``wall[wall_first[i]:wall_first[i + 1]]``; every obstacle and wall whose gap to agent
        i is below ``horizon`` is among them (moving obstacles are not: see
        ``Obstacles.moving_rows``)."""
        self._current(x)
        return self.first, self.obstacle, self.wall_first, self.wall

    def near(self, x: np.ndarray, distance: float) -> tuple[np.ndarray, bool]:
        """(N,) bool: agents whose surface is closer than ``distance`` (<= horizon) to an
        obstacle's or a wall's surface; and whether there is any."""
        agent, _, gap = self.gaps(x)
        near, anyone = kernels.flag_agents(len(x), agent, gap, distance)
        if len(self.obstacles.moving_rows):
            near |= (self.moving_gaps(x) < distance).any(axis=1)
        if self.obstacles.walls is not None:
            agent, gap = self.wall_gaps(x)
            near[agent[gap < distance]] = True
        if len(self.obstacles.moving_rows) or self.obstacles.walls is not None:
            anyone = bool(near.any())
        return near, anyone

    def min_gap(self, x: np.ndarray) -> float:
        """Smallest agent-obstacle surface distance, or ``horizon`` if none is closer."""
        smallest = self._measure(x)[3]
        if len(self.obstacles.moving_rows):
            smallest = min(smallest, self.moving_gaps(x).min())
        return float(min(smallest, self.horizon))

    def min_wall_gap(self, x: np.ndarray) -> float:
        """Smallest agent-wall surface distance, or ``horizon`` if none is closer."""
        return float(min(self.wall_gaps(x)[1].min(initial=np.inf), self.horizon))


class AgentClearance:
    """The smallest agent-agent surface distance of each state, capped at ``horizon``, kept
    exactly by a Verlet list of the closest pairs.

    The list holds every pair whose gap was below ``limit = min(smallest gap, horizon) +
    skin`` when it was built (:func:`pmform.sim.kernels.close_pairs`). A pair outside it had a
    gap of at least ``limit`` then; once the agents have moved by at most ``D`` relative to
    one another (the team's common motion taken out), its gap is at least ``limit - 2D``.
    So while the list's smallest gap is below that bound it is the answer, and otherwise
    the list is built again.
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
        self._limit = smallest + self.skin
        keep = gap < self._limit
        self._first, self._second = first[keep], second[keep]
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
                                                       self._second, self._radius_sum)
            answer = min(smallest, self.horizon)
            if answer <= self._limit - 2.0 * moved:
                self._last = answer
                return answer
        self._last = self._rebuild(x)
        return self._last
