"""Moving obstacles: where each one is at time t, for all of them at once.

An obstacle of a scenario moves when its table has ``velocity = [vx, vy]`` (straight on at
that velocity from its start ``(x, y)``) or ``path = [[t1, x1, y1], [t2, x2, y2], ...]``
(from ``(x, y)`` at t = 0 in straight lines to each waypoint, reached at its time, then at
rest). Both are one piecewise-linear motion: waypoints ``(t_k, p_k)`` starting with
``(0, start)`` and a velocity kept after the last waypoint (zero for a path).

The world moves the obstacle's kinematic pymunk body by setting its velocity to
``(p(t + dt) - p(t)) / dt`` before each physics step, so the body sits on the path at every
step; the controller, the clearance and the recorder read ``p(t)`` from :class:`Paths`.

Examples
--------
>>> paths = Paths([[0.0, 0.0], [5.0, 5.0]], [[], [[2.0, 5.0, 9.0]]], [[1.0, 0.0], [0.0, 0.0]])
>>> paths.position(1.0).tolist()
[[1.0, 0.0], [5.0, 7.0]]
>>> paths.position(4.0).tolist()
[[4.0, 0.0], [5.0, 9.0]]
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike


class Paths:
    """Piecewise-linear motion of K obstacles, vectorized over the obstacles.

    Parameters
    ----------
    starts : (K, 2) array
        Positions at t = 0.
    waypoints : list of K lists of [t, x, y]
        Later waypoints of each obstacle, times strictly increasing and > 0 (may be empty).
    velocities : (K, 2) array
        Velocity after the last waypoint (after the start when there is none).
    """

    def __init__(self, starts: ArrayLike, waypoints: Sequence[Sequence[Sequence[float]]],
                 velocities: ArrayLike) -> None:
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        k = len(starts)
        longest = max((len(w) for w in waypoints), default=0)
        # column 0 is the start; columns past an obstacle's last waypoint repeat it with
        # time inf, so "the last waypoint not after t" is found by one comparison
        self.times = np.full((k, longest + 2), np.inf)
        self.points = np.empty((k, longest + 2, 2))
        self.times[:, 0] = 0.0
        self.points[:] = starts[:, None]
        for i, rows in enumerate(waypoints):
            rows = np.asarray(rows, dtype=float).reshape(-1, 3)
            self.times[i, 1:len(rows) + 1] = rows[:, 0]
            self.points[i, 1:len(rows) + 1] = rows[:, 1:]
            self.points[i, len(rows) + 1:] = self.points[i, len(rows)]
        self.velocities = np.asarray(velocities, dtype=float).reshape(k, 2)
        self._rows = np.arange(k)

    def __len__(self) -> int:
        return len(self._rows)

    def position(self, t: float) -> np.ndarray:
        """Positions ``(K, 2)`` at time ``t >= 0``."""
        k = np.count_nonzero(self.times <= t, axis=1) - 1
        t0, t1 = self.times[self._rows, k], self.times[self._rows, k + 1]
        p0, p1 = self.points[self._rows, k], self.points[self._rows, k + 1]
        along = (t - t0) / (t1 - t0)                    # 0 past the last waypoint (t1 = inf)
        after = np.where(np.isinf(t1), t - t0, 0.0)
        return p0 + along[:, None] * (p1 - p0) + after[:, None] * self.velocities

    def step(self, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Velocities ``(K, 2)`` that carry each obstacle from ``p(t)`` to ``p(t + dt)``, and
        the positions ``p(t + dt)``. Within one straight piece the velocity is that piece's,
        exactly (not a difference of positions), so it changes only at waypoints."""
        k0 = np.count_nonzero(self.times <= t, axis=1) - 1
        end = self.position(t + dt)
        k1 = np.count_nonzero(self.times <= t + dt, axis=1) - 1
        t0, t1 = self.times[self._rows, k0], self.times[self._rows, k0 + 1]
        piece = np.where(np.isinf(t1)[:, None], self.velocities,
                         (self.points[self._rows, k0 + 1] - self.points[self._rows, k0])
                         / np.where(np.isinf(t1), 1.0, t1 - t0)[:, None])
        crossing = (end - self.position(t)) / dt
        return np.where((k0 == k1)[:, None], piece, crossing), end
