"""Which agents are close to which obstacles and to each other, cheaply, every step.

Surface distances are needed every physics step (minimum clearance) and every control tick
(who is inside the detection radius). Computing all N x M agent-obstacle and N^2 / 2
agent-agent distances each step costs more than the physics itself for large teams, so both
are kept as Verlet neighbour lists: the pairs whose surfaces are within ``horizon + skin`` are
found with a k-d tree, and the list is rebuilt only when some agent has moved more than
``skin / 2`` since the last build. Between rebuilds, every pair whose surface distance is
below ``horizon`` is in the list, so the distances reported below ``horizon`` are exact.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .planar import column_mean, norm, norm2, rows


class _VerletList:
    """Rebuild bookkeeping shared by the two neighbour lists."""

    def __init__(self, horizon: float, skin: float):
        self.horizon, self.skin = float(horizon), float(skin)
        self._built_at: np.ndarray | None = None

    def _stale(self, x: np.ndarray, relative: bool) -> bool:
        """True when some agent may have moved ``skin / 2`` closer to a partner since the
        build. For agent pairs only motion relative to the team counts: a pair's distance
        changes by at most |dx_i - c| + |dx_j - c| for any common shift c (here the mean)."""
        if self._built_at is None or self._built_at.shape != x.shape:
            return True
        moved = x - self._built_at
        if relative:
            moved -= column_mean(moved)
        return float(norm2(moved).max()) > (0.5 * self.skin) ** 2

    def _mark_built(self, x: np.ndarray) -> None:
        self._built_at = x.copy()


class ObstacleNeighbours(_VerletList):
    """Agent-obstacle pairs within ``horizon`` (surface to surface).

    Parameters
    ----------
    centers, radii : (M, 2) and (M,) arrays
        Static circular obstacles.
    agent_radius : (N,) array
    horizon : float
        Distances below it are exact; pairs farther apart may be missing.
    skin : float
        Extra reach of the list; larger means fewer rebuilds and longer lists.
    """

    def __init__(self, centers, radii, agent_radius, horizon: float, skin: float = 2.0):
        super().__init__(horizon, skin)
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=float)
        self.agent_radius = np.asarray(agent_radius, dtype=float)
        self._tree = cKDTree(self.centers) if len(self.radii) else None
        self._reach = (self.horizon + self.skin + self.agent_radius.max(initial=0.0)
                       + self.radii.max(initial=0.0))
        self.agent = self.obstacle = np.zeros(0, dtype=np.intp)

    def _rebuild(self, x: np.ndarray) -> None:
        lists = self._tree.query_ball_point(x, self._reach)
        counts = np.fromiter((len(item) for item in lists), dtype=np.intp, count=len(x))
        self.agent = np.repeat(np.arange(len(x)), counts)
        self.obstacle = (np.concatenate([np.asarray(item, dtype=np.intp) for item in lists])
                         if counts.sum() else np.zeros(0, dtype=np.intp))
        self._mark_built(x)

    def gaps(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(agent, obstacle, gap)`` for the listed pairs; every pair with gap < horizon is
        among them."""
        if self._tree is None:
            return self.agent, self.obstacle, np.zeros(0)
        if self._stale(x, relative=False):
            self._rebuild(x)
        gap = (norm(rows(x, self.agent) - rows(self.centers, self.obstacle))
               - self.agent_radius[self.agent] - self.radii[self.obstacle])
        return self.agent, self.obstacle, gap

    def obstacles_of(self, x: np.ndarray, agents: np.ndarray) -> np.ndarray:
        """Sorted indices of the obstacles listed for ``agents`` (a superset of those whose
        surface is within ``horizon`` of any of them)."""
        if self._tree is None:
            return self.obstacle
        if self._stale(x, relative=False):
            self._rebuild(x)
        chosen = np.zeros(len(x), dtype=bool)
        chosen[agents] = True
        return np.unique(self.obstacle[chosen[self.agent]])

    def near(self, x: np.ndarray, distance: float) -> np.ndarray:
        """(N,) bool: agents whose surface is closer than ``distance`` (<= horizon) to an
        obstacle's surface."""
        agent, _, gap = self.gaps(x)
        near = np.zeros(len(x), dtype=bool)
        near[agent[gap < distance]] = True
        return near

    def min_gap(self, x: np.ndarray) -> float:
        """Smallest agent-obstacle surface distance, or ``horizon`` if none is closer."""
        _, _, gap = self.gaps(x)
        return float(min(gap.min(initial=np.inf), self.horizon))


class AgentNeighbours(_VerletList):
    """Agent-agent pairs within ``horizon`` (surface to surface); see ObstacleNeighbours."""

    def __init__(self, agent_radius, horizon: float, skin: float = 1.0):
        super().__init__(horizon, skin)
        self.agent_radius = np.asarray(agent_radius, dtype=float)
        self._reach = self.horizon + self.skin + 2.0 * self.agent_radius.max(initial=0.0)
        self.first = self.second = np.zeros(0, dtype=np.intp)

    def _rebuild(self, x: np.ndarray) -> None:
        pairs = cKDTree(x).query_pairs(self._reach, output_type="ndarray")
        self.first, self.second = pairs[:, 0].copy(), pairs[:, 1].copy()
        self._mark_built(x)

    def min_gap(self, x: np.ndarray) -> float:
        """Smallest agent-agent surface distance, or ``horizon`` if none is closer."""
        if len(x) < 2:
            return self.horizon
        if self._stale(x, relative=True):
            self._rebuild(x)
        gap = (norm(rows(x, self.first) - rows(x, self.second))
               - self.agent_radius[self.first] - self.agent_radius[self.second])
        return float(min(gap.min(initial=np.inf), self.horizon))
