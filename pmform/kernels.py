"""Compiled loops for the work the simulation does at every physics step (Numba).

At N = 1000 agents a pymunk step takes about half a millisecond, while each NumPy call on an
(N, 2) array costs 2–20 µs. The per-step path (the consensus product, obstacle detection
and clearance, the closest pair of agents, the planner for the avoiding agents, the
formation error) written as NumPy expressions makes dozens of such calls and costs more than
the physics. Each of those computations is one loop here, compiled on first use and cached
on disk (``cache=True``), so a run pays the compilation once per installation.

Every kernel computes what the NumPy expression in its docstring computes (up to rounding:
the order of additions can differ), and the tests check each against that expression or
against a brute-force oracle. The readable statement of the method stays in ``control.py``,
``potentials.py`` and ``formation.py``; this module only makes it fast.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GAUSSIAN, CLASSICAL = 0, 1
"""Codes of the obstacle potentials for :func:`plan_listed_headings` (eq. 21, eq. 9)."""


@njit(cache=True)
def gather_state(rows, index):
    """Positions and velocities of the agents from ``pymunk.batch`` rows
    ``(x, y, vx, vy)``: ``rows[index, 0:2], rows[index, 2:4]``, as two contiguous arrays."""
    n = index.shape[0]
    x = np.empty((n, 2))
    v = np.empty((n, 2))
    for k in range(n):
        r = index[k]
        x[k, 0] = rows[r, 0]
        x[k, 1] = rows[r, 1]
        v[k, 0] = rows[r, 2]
        v[k, 1] = rows[r, 3]
    return x, v


@njit(cache=True)
def laplacian_feedback(indptr, indices, data, x, v, h, alpha, beta):
    """Consensus with formation offsets, eq. 6 and 14, from a Laplacian in CSR form.

    ``-(L @ (alpha * (x - h) + beta * v))`` for ``L = csr(data, indices, indptr)``.

    Returns
    -------
    (N, 2) array
    """
    n = x.shape[0]
    u = np.empty((n, 2))
    for i in range(n):
        sx = 0.0
        sy = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            w = data[k]
            sx += w * (alpha * (x[j, 0] - h[j, 0]) + beta * v[j, 0])
            sy += w * (alpha * (x[j, 1] - h[j, 1]) + beta * v[j, 1])
        u[i, 0] = -sx
        u[i, 1] = -sy
    return u


@njit(cache=True)
def moved_beyond(x, x0, limit):
    """Whether some row of ``x - x0`` is longer than ``limit`` (a neighbour list is stale):
    ``(np.hypot(*(x - x0).T) > limit).any()``, and True for a row that is not finite."""
    limit2 = limit * limit
    for i in range(x.shape[0]):
        dx = x[i, 0] - x0[i, 0]
        dy = x[i, 1] - x0[i, 1]
        if not dx * dx + dy * dy <= limit2:
            return True
    return False


@njit(cache=True)
def listed_gaps(x, agent, centers, obstacle, radius_sum):
    """Surface gaps of listed agent-obstacle pairs and their minimum.

    ``gap = |x[agent] - centers[obstacle]| - radius_sum``, and ``gap.min(initial=inf)``.
    """
    m = agent.shape[0]
    gap = np.empty(m)
    smallest = np.inf
    for k in range(m):
        a = agent[k]
        o = obstacle[k]
        dx = x[a, 0] - centers[o, 0]
        dy = x[a, 1] - centers[o, 1]
        g = math.sqrt(dx * dx + dy * dy) - radius_sum[k]
        gap[k] = g
        if g < smallest:
            smallest = g
    return gap, smallest


@njit(cache=True)
def flag_agents(n, agent, gap, distance, out):
    """Set ``out[agent[k]] = True`` where ``gap[k] < distance``; the flags are ORed into
    ``out`` (N,) and it is returned."""
    for k in range(agent.shape[0]):
        if gap[k] < distance:
            out[agent[k]] = True
    return out


@njit(cache=True)
def closest_pair(x, radius, cap, hint_i, hint_j):
    """The smallest surface gap between two agents, ``min_{i<j} |x_i - x_j| - r_i - r_j``,
    capped at ``cap``, with the pair that has it.

    A pair known to be close (the closest pair of the last step, ``hint_i, hint_j``; -1 for
    none) gives an upper bound ``b`` on the answer first. Every pair closer than ``b`` then
    has its centres within ``b + 2 r_max``, so the agents are sorted into a grid of cells of
    that size and only pairs in the same or adjacent cells are measured. As agents whose
    surfaces are ``b`` apart cannot crowd a cell, this is O(N) work.

    Returns
    -------
    gap : float
        ``min(cap, smallest gap)``; nan when a position is not finite.
    i, j : int
        The pair, ``i < j``, or ``-1, -1`` when no pair is closer than ``cap``.
    """
    n = x.shape[0]
    best, bi, bj = cap, -1, -1
    if n < 2:
        return best, bi, bj
    rmax = 0.0
    xmin = ymin = np.inf
    xmax = ymax = -np.inf
    for i in range(n):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1])):
            return np.nan, -1, -1
        rmax = max(rmax, radius[i])
        xmin = min(xmin, x[i, 0])
        xmax = max(xmax, x[i, 0])
        ymin = min(ymin, x[i, 1])
        ymax = max(ymax, x[i, 1])
    if not (math.isfinite(xmax - xmin) and math.isfinite(ymax - ymin)):
        return np.nan, -1, -1                         # spread beyond float range
    if 0 <= hint_i < n and 0 <= hint_j < n and hint_i != hint_j:
        dx = x[hint_i, 0] - x[hint_j, 0]
        dy = x[hint_i, 1] - x[hint_j, 1]
        g = math.sqrt(dx * dx + dy * dy) - radius[hint_i] - radius[hint_j]
        if g < best:
            best, bi, bj = g, min(hint_i, hint_j), max(hint_i, hint_j)
    cell = max(best, 0.0) + 2.0 * rmax
    if cell <= 0.0:                                   # point agents on top of each other
        cell = 1.0
    while ((xmax - xmin) / cell + 1.0) * ((ymax - ymin) / cell + 1.0) > 2.0 * n:
        cell *= 1.5                                   # at most ~2N cells
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    inv = 1.0 / cell

    # counting sort of the agents by cell; the sorted copies keep the inner loop local
    gx = np.empty(n, np.int64)
    gy = np.empty(n, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        a = min(int((x[i, 0] - xmin) * inv), nx - 1)
        b = min(int((x[i, 1] - ymin) * inv), ny - 1)
        gx[i] = a
        gy[i] = b
        start[b * nx + a + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    px = np.empty(n)
    py = np.empty(n)
    pr = np.empty(n)
    for i in range(n):
        c = gy[i] * nx + gx[i]
        s = fill[c]
        fill[c] += 1
        order[s] = i
        px[s] = x[i, 0]
        py[s] = x[i, 1]
        pr[s] = radius[i]

    for s in range(n):
        i = order[s]
        xi, yi, ri = px[s], py[s], pr[s]
        # the own cell's later entries, then the forward neighbours: right, and the row above
        for dyc in range(2):
            b = gy[i] + dyc
            if b >= ny:
                continue
            for dxc in range(-1, 2):
                if dyc == 0 and dxc < 0:
                    continue
                a = gx[i] + dxc
                if a < 0 or a >= nx:
                    continue
                c = b * nx + a
                first = s + 1 if dyc == 0 and dxc == 0 else start[c]
                for t in range(first, start[c + 1]):
                    dx = xi - px[t]
                    dy = yi - py[t]
                    reach = best + ri + pr[t]
                    d2 = dx * dx + dy * dy
                    if d2 < reach * reach:
                        g = math.sqrt(d2) - ri - pr[t]
                        if g < best:
                            best, bi, bj = g, min(i, order[t]), max(i, order[t])
    return best, bi, bj


@njit(cache=True)
def plan_listed_headings(p, goal, slot, agent, obstacle, shared, centers, radii, agent_radius,
                         headings, step, w_a, kind, w2, sigma, eta, rho0, rho_floor):
    """The planner of eq. 19 for a few agents, each seeing only its listed obstacles.

    For the agents ``p`` (A, 2) steering to ``goal`` (A, 2): of the K candidates
    ``P + step·headings[k]``, the one of least ``U_a + U_ob`` (eq. 20 + eq. 21, or eq. 9
    for ``kind = CLASSICAL``) wins, ties to the lowest k, as in
    :func:`pmform.potentials.plan_headings`. Agent ``a`` sees obstacle row
    ``obstacle[k]`` for every listed pair with ``slot[agent[k]] == a`` (``slot`` maps agent
    numbers to rows of ``p``, -1 for the others), and every row of ``shared``.

    Returns
    -------
    (A, 2) array
        One unit heading per agent.
    """
    n_agents = p.shape[0]
    n_headings = headings.shape[0]
    total = np.empty((n_agents, n_headings))
    for a in range(n_agents):
        for k in range(n_headings):
            cx = p[a, 0] + step * headings[k, 0] - goal[a, 0]
            cy = p[a, 1] + step * headings[k, 1] - goal[a, 1]
            total[a, k] = w_a * (cx * cx + cy * cy)
    inv_s2 = 1.0 / (sigma * sigma)
    m = agent.shape[0] + shared.shape[0]
    for q in range(m):
        if q < agent.shape[0]:
            a = slot[agent[q]]
            if a < 0:
                continue
            o = obstacle[q]
            _add_obstacle(total, a, p, centers[o, 0], centers[o, 1], radii[o], agent_radius[a],
                          headings, step, kind, w2, inv_s2, eta, rho0, rho_floor)
        else:
            o = shared[q - agent.shape[0]]
            for a in range(n_agents):
                _add_obstacle(total, a, p, centers[o, 0], centers[o, 1], radii[o],
                              agent_radius[a], headings, step, kind, w2, inv_s2, eta, rho0,
                              rho_floor)
    out = np.empty((n_agents, 2))
    for a in range(n_agents):
        best = 0
        for k in range(1, n_headings):
            if total[a, k] < total[a, best]:
                best = k
        out[a, 0] = headings[best, 0]
        out[a, 1] = headings[best, 1]
    return out


@njit(cache=True)
def _add_obstacle(total, a, p, ox, oy, r, R, headings, step, kind, w2, inv_s2, eta, rho0,
                  rho_floor):
    """Add one obstacle's potential at agent ``a``'s K candidates to ``total[a]``."""
    for k in range(headings.shape[0]):
        dx = p[a, 0] + step * headings[k, 0] - ox
        dy = p[a, 1] + step * headings[k, 1] - oy
        d2 = dx * dx + dy * dy
        if kind == GAUSSIAN:
            e = min(max((R * R + r * r - d2) * inv_s2, -700.0), 600.0)
            total[a, k] += w2 * math.exp(e)
        else:
            f = 1.0 / max(math.sqrt(d2) - R - r, rho_floor) - 1.0 / rho0
            if f > 0.0:
                total[a, k] += 0.5 * eta * f * f


@njit(cache=True)
def formation_summary(x, h, leader, goal):
    """What the loop checks after every step, in one pass over the agents.

    With ``e = x - h`` and the reference ``c = e[leader]`` (``leader >= 0``) or
    ``e.mean(axis=0)``:

    * ``error = sqrt(((e - c)**2).sum() / N)``, the formation error of
      :func:`pmform.formation.formation_error`;
    * ``c``, the formation's reference point (:func:`pmform.formation.reference`);
    * ``spread = abs(x - goal).max()``, nan when the state is not finite.

    Returns
    -------
    error, cx, cy, spread : float
    """
    n = x.shape[0]
    spread = 0.0
    cx = 0.0
    cy = 0.0
    for i in range(n):
        d = max(abs(x[i, 0] - goal[0]), abs(x[i, 1] - goal[1]))
        if not d <= spread:
            spread = d if d > spread else np.nan
        if leader < 0:
            cx += x[i, 0] - h[i, 0]
            cy += x[i, 1] - h[i, 1]
    if not math.isfinite(spread):
        return np.nan, np.nan, np.nan, np.nan
    if leader < 0:
        cx /= n
        cy /= n
    else:
        cx = x[leader, 0] - h[leader, 0]
        cy = x[leader, 1] - h[leader, 1]
    total = 0.0
    for i in range(n):
        dx = x[i, 0] - h[i, 0] - cx
        dy = x[i, 1] - h[i, 1] - cy
        total += dx * dx + dy * dy
    return math.sqrt(total / n), cx, cy, spread
