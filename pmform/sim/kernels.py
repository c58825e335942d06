"""Compiled loops for the work the simulation does at every physics step (Numba).

At N = 1000 agents a pymunk step takes about half a millisecond, while each NumPy call on an
(N, 2) array costs 2–20 µs. The per-step path (the consensus product, obstacle detection
and clearance, the closest pair of agents, the planner for the avoiding agents, the
formation error) written as NumPy expressions makes dozens of such calls and costs more than
the physics. Each of those computations is one loop here, compiled on first use and cached
on disk (``cache=True``), so a run pays the compilation once per installation.

Every kernel computes what the NumPy expression in its docstring computes (up to rounding:
the order of additions can differ), and the tests check each against that expression or
against a brute-force oracle. The last sections are of another kind: the calls into pymunk's
extension (the batch reads and writes, the step) and the physics steps between two control
ticks (:func:`glide`), checked against the paths they stand for, bit for bit. They live here
because they call the kernels above: Numba's cache on disk is made again when a kernel's
own file changes, not when a function it calls in another file does. The readable
statement of the method stays in ``control.py``, ``potentials.py`` and ``formation.py``; this
module only makes it fast.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from llvmlite import ir
from numba import cfunc, njit, types
from numba.extending import intrinsic, overload

from ..core import kinds, stops, switching

_cruise_speed = njit(cache=True)(switching.cruise_speed)
_approach_speed = njit(cache=True)(switching.approach_speed)
"""The scalar rules of :mod:`pmform.core.switching`, compiled as they are written there."""
_in_goal = njit(cache=True)(stops.in_goal)
_stall_check = njit(cache=True)(stops.stall_check)
"""The stop rules of :mod:`pmform.core.stops`, compiled as they are written there."""

PAIR_SIGNATURE = types.float64(*[types.float64] * 6)
"""``f(d2, R, r, a, b, c) -> float``: the functions of a potential kind
(:class:`pmform.core.kinds.PotentialKind`), compiled as C callbacks."""


@functools.cache
def _callback(function: Callable[..., Any]) -> Any:
    """``function`` compiled with :data:`PAIR_SIGNATURE` (cached on disk like the kernels),
    as the ctypes function pointer the kernels take: one kernel serves every kind, called
    through the pointer (about 1 µs per kernel call and 2–3 ns per pair more than inlined)."""
    return cfunc(PAIR_SIGNATURE, cache=True)(function).ctypes


def kind_callbacks(name: str) -> tuple[Any, Any]:
    """The compiled ``value`` and ``slope`` of the registered potential kind ``name``
    (:func:`pmform.core.kinds.get`: an unknown name is a ValueError, never a fallback)."""
    kind = kinds.get(name)
    return _callback(kind.value), _callback(kind.slope)


@njit(cache=True)
def gather_state(rows: np.ndarray, index: np.ndarray, x: np.ndarray,
                 v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the agents from ``pymunk.batch`` rows
    ``(x, y, vx, vy)``: ``x[:] = rows[index, 0:2]; v[:] = rows[index, 2:4]``, into two
    contiguous (N, 2) arrays."""
    for k in range(index.shape[0]):
        r = index[k]
        x[k, 0] = rows[r, 0]
        x[k, 1] = rows[r, 1]
        v[k, 0] = rows[r, 2]
        v[k, 1] = rows[r, 3]
    return x, v


def _at(gain: Any, j: int) -> float:
    """``gain`` (a float), or its entry ``j`` (an array): one gain for all agents or one
    for each (compiled only: see the overload below)."""
    raise NotImplementedError("compiled only")


@overload(_at)
def _at_overload(gain: Any, j: Any) -> Callable[..., float]:
    if isinstance(gain, types.Array):
        def entry(gain: Any, j: Any) -> float:
            return gain[j]
        return entry

    def same(gain: Any, j: Any) -> float:
        return gain
    return same


@njit(cache=True)
def laplacian_feedback(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray,
                       v: np.ndarray, h: np.ndarray, alpha: Any, beta: Any) -> np.ndarray:
    """Consensus with formation offsets, eq. 6 and 14, from a Laplacian in CSR form.

    ``-(L @ (alpha * (x - h) + beta * v))`` for ``L = csr(data, indices, indptr)``; the
    gains are floats, or (N,) arrays of each agent's (``alpha[:, None] * (x - h)``), as a
    pack of runs with gains of their own has them (block-diagonal L: a row's agents share
    its run's gains).

    Returns
    -------
    (N, 2) array
    """
    n = x.shape[0]
    y = np.empty((n, 2))
    for j in range(n):
        a = _at(alpha, j)
        b = _at(beta, j)
        y[j, 0] = a * (x[j, 0] - h[j, 0]) + b * v[j, 0]
        y[j, 1] = a * (x[j, 1] - h[j, 1]) + b * v[j, 1]
    u = np.empty((n, 2))
    for i in range(n):
        sx = 0.0
        sy = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            sx += data[k] * y[j, 0]
            sy += data[k] * y[j, 1]
        u[i, 0] = -sx
        u[i, 1] = -sy
    return u


@njit(cache=True)
def moved_beyond(x: np.ndarray, x0: np.ndarray, limit: float) -> bool:
    """Whether some row of ``x - x0`` is longer than ``limit`` (a neighbour list is stale):
    ``(np.hypot(*(x - x0).T) > limit).any()``, and True for a row that is not finite."""
    limit2 = limit * limit
    for i in range(x.shape[0]):
        dx = x[i, 0] - x0[i, 0]
        dy = x[i, 1] - x0[i, 1]
        if not dx * dx + dy * dy <= limit2:
            return True
    return False


@njit(cache=True, inline="always")
def _capsule_gap(x: np.ndarray, a: int, c: int, starts: np.ndarray, ends: np.ndarray,
                 radius_sum: float) -> float:
    """The surface gap of agent ``a`` and capsule ``c``: the distance from ``x[a]`` to the
    nearest point of segment ``starts[c]``-``ends[c]`` (:func:`_segment_offset`) minus
    ``radius_sum``, the two radii."""
    dx, dy = _segment_offset(x[a, 0] - starts[c, 0], x[a, 1] - starts[c, 1],
                             ends[c, 0] - starts[c, 0], ends[c, 1] - starts[c, 1])
    return math.sqrt(dx * dx + dy * dy) - radius_sum


@njit(cache=True)
def listed_gaps(x: np.ndarray, agent: np.ndarray, capsule: np.ndarray, starts: np.ndarray,
                ends: np.ndarray, radius_sum: np.ndarray) -> np.ndarray:
    """Surface gaps of listed agent-capsule pairs.

    A capsule is the segment ``starts[c]``-``ends[c]`` grown by a radius (a circle is the
    zero-length case); ``gap[k]`` is the distance from ``x[agent[k]]`` to the nearest point
    of segment ``capsule[k]`` (:func:`_segment_offset`, as
    :func:`pmform.core.potentials.segment_offsets` finds it) minus ``radius_sum[k]``, the
    two radii. For a circle that is ``|x[agent] - centre| - radius_sum``, computed the same
    way.

    Returns
    -------
    gap : (P,) array
    """
    m = agent.shape[0]
    gap = np.empty(m)
    for k in range(m):
        gap[k] = _capsule_gap(x, agent[k], capsule[k], starts, ends, radius_sum[k])
    return gap


@njit(cache=True)
def listed_capsule_minima(x: np.ndarray, x0: np.ndarray, starts: np.ndarray,
                          starts0: np.ndarray, agent: np.ndarray, capsule: np.ndarray,
                          ends: np.ndarray, radius_sum: np.ndarray,
                          is_wall: np.ndarray) -> tuple[float, float, float]:
    """The smallest gaps of a list of agent-capsule pairs now, over obstacles and over
    walls, and how far agents and capsules have moved since ``x0`` and ``starts0``.

    Returns
    -------
    smallest_obstacle, smallest_wall : float
        ``gap[~is_wall[capsule]].min(initial=inf)`` and ``gap[is_wall[capsule]].min(...)``
        of :func:`listed_gaps`' gaps, computed the same way (nan when a gap is not finite).
    moved : float
        ``max_i |x_i - x0_i| + max_c |starts_c - starts0_c|`` (nan when not finite): no
        pair's gap has changed by more than this since then.
    """
    smallest_obstacle = np.inf
    smallest_wall = np.inf
    for k in range(agent.shape[0]):
        c = capsule[k]
        g = _capsule_gap(x, agent[k], c, starts, ends, radius_sum[k])
        if is_wall[c]:
            if not g >= smallest_wall:
                smallest_wall = g if g < smallest_wall else np.nan
        elif not g >= smallest_obstacle:
            smallest_obstacle = g if g < smallest_obstacle else np.nan
    return smallest_obstacle, smallest_wall, _largest_move(x, x0) + _largest_move(starts,
                                                                                 starts0)


@njit(cache=True)
def _largest_move(x: np.ndarray, x0: np.ndarray) -> float:
    """``np.hypot(*(x - x0).T).max(initial=0)``, nan when a row is not finite."""
    moved2 = 0.0
    for i in range(x.shape[0]):
        dx = x[i, 0] - x0[i, 0]
        dy = x[i, 1] - x0[i, 1]
        d2 = dx * dx + dy * dy
        if not d2 <= moved2:
            moved2 = d2 if d2 > moved2 else np.nan
    return math.sqrt(moved2)


@njit(cache=True)
def _segment_offset(ax: float, ay: float, ex: float, ey: float) -> tuple[float, float]:
    """Offset of a point from the nearest point of a segment, as
    :func:`pmform.core.potentials.segment_offsets` gives it: ``(ax, ay) = P - A``, ``(ex, ey) =
    B - A``; for a segment of zero length (a circle's centre) exactly ``(ax, ay)``."""
    length2 = ex * ex + ey * ey
    if length2 == 0.0:
        return ax, ay
    t = min(max((ax * ex + ay * ey) / length2, 0.0), 1.0)
    return ax - t * ex, ay - t * ey


@njit(cache=True)
def current_listed_gaps(x: np.ndarray, x0: np.ndarray, limit: float, starts: np.ndarray,
                        starts0: np.ndarray, agent: np.ndarray, capsule: np.ndarray,
                        ends: np.ndarray, radius_sum: np.ndarray) -> tuple[bool, np.ndarray]:
    """:func:`listed_gaps` of a Verlet list built with the agents at ``x0`` and the capsules
    at ``starts0``, with its staleness check in the same call: ``(True, empty)`` when
    :func:`moved_beyond` ``(x, x0, limit)`` or ``(starts, starts0, limit)`` (a moving
    obstacle went that far), else ``(False, gap)``."""
    if moved_beyond(x, x0, limit) or moved_beyond(starts, starts0, limit):
        return True, np.empty(0)
    return False, listed_gaps(x, agent, capsule, starts, ends, radius_sum)


@njit(cache=True)
def capsule_pairs(x: np.ndarray, agent_radius: np.ndarray, starts: np.ndarray,
                  ends: np.ndarray, radii: np.ndarray,
                  within: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (agent, capsule) pair whose surfaces are closer than ``within``, found on a
    grid: what :func:`pmform.core.capsules.close_pairs` finds with its k-d tree, in the same
    order (by agent, then by capsule).

    The agents are sorted into square cells (fewer than about 8N); each capsule is measured
    against the agents of the cells its segment's bounding box, grown by ``within`` and the
    largest radii, overlaps, with the gap of :func:`listed_gaps`. O(N + C + pairs) while the
    capsules are short beside the agents' spread. No pair when a position is not finite.

    Returns
    -------
    agent, capsule : (K,) int arrays
    gap : (K,) array
    """
    n, c = x.shape[0], radii.shape[0]
    rmax = 0.0
    xmin = ymin = np.inf
    xmax = ymax = -np.inf
    for i in range(n):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1])):
            n = 0
            break
        rmax = max(rmax, agent_radius[i])
        xmin = min(xmin, x[i, 0])
        xmax = max(xmax, x[i, 0])
        ymin = min(ymin, x[i, 1])
        ymax = max(ymax, x[i, 1])
    if n == 0 or c == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0)
    cell = max(within + rmax, 1.0)
    while ((xmax - xmin) / cell + 1.0) * ((ymax - ymin) / cell + 1.0) > 8.0 * n:
        cell *= 1.25
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    inv = 1.0 / cell
    start = np.zeros(nx * ny + 1, np.int64)
    where = np.empty(n, np.int64)
    for i in range(n):
        a = min(int((x[i, 0] - xmin) * inv), nx - 1)
        b = min(int((x[i, 1] - ymin) * inv), ny - 1)
        where[i] = b * nx + a
        start[where[i] + 1] += 1
    for k in range(nx * ny):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[where[i]]] = i
        fill[where[i]] += 1

    capacity = 4 * n + 16
    found_agent = np.empty(capacity, np.int64)
    found_capsule = np.empty(capacity, np.int64)
    found_gap = np.empty(capacity)
    found = 0
    for k in range(c):
        if capacity - found < n:                # room for capsule k's pairs, at most n
            capacity = 2 * capacity + n
            found_agent = _grown(found_agent, capacity)
            found_capsule = _grown(found_capsule, capacity)
            found_gap = _grown(found_gap, capacity)
        reach = within + rmax + radii[k]
        a0 = max(int(math.floor((min(starts[k, 0], ends[k, 0]) - reach - xmin) * inv)), 0)
        a1 = min(int(math.floor((max(starts[k, 0], ends[k, 0]) + reach - xmin) * inv)), nx - 1)
        b0 = max(int(math.floor((min(starts[k, 1], ends[k, 1]) - reach - ymin) * inv)), 0)
        b1 = min(int(math.floor((max(starts[k, 1], ends[k, 1]) + reach - ymin) * inv)), ny - 1)
        for b in range(b0, b1 + 1):
            for a in range(a0, a1 + 1):
                cell_index = b * nx + a
                for t in range(start[cell_index], start[cell_index + 1]):
                    i = order[t]
                    g = _capsule_gap(x, i, k, starts, ends, agent_radius[i] + radii[k])
                    if g < within:
                        found_agent[found] = i
                        found_capsule[found] = k
                        found_gap[found] = g
                        found += 1
    # by agent (a stable counting sort keeps each agent's capsules in order)
    first = np.zeros(x.shape[0] + 1, np.int64)
    for q in range(found):
        first[found_agent[q] + 1] += 1
    for i in range(x.shape[0]):
        first[i + 1] += first[i]
    agent = np.empty(found, np.int64)
    capsule = np.empty(found, np.int64)
    gap = np.empty(found)
    for q in range(found):
        slot = first[found_agent[q]]
        first[found_agent[q]] += 1
        agent[slot] = found_agent[q]
        capsule[slot] = found_capsule[q]
        gap[slot] = found_gap[q]
    return agent, capsule, gap


@njit(cache=True)
def flag_agents(n: int, agent: np.ndarray, gap: np.ndarray,
                distance: float) -> tuple[np.ndarray, bool]:
    """(N,) bool array, True for the agents of the pairs closer than ``distance``:
    ``out[agent[gap < distance]] = True`` on ``n`` False flags; and whether any is True."""
    out = np.zeros(n, np.bool_)
    anyone = False
    for k in range(agent.shape[0]):
        if gap[k] < distance:
            out[agent[k]] = True
            anyone = True
    return out, anyone


@njit(cache=True)
def close_pairs(x: np.ndarray, radius: np.ndarray,
                limit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Every pair of agents whose surfaces are closer than ``limit``, found on a grid.

    The pairs ``i < j`` with ``|x_i - x_j| - r_i - r_j < limit``, as a brute-force loop over
    all pairs would list them (in another order). Their centres are within
    ``limit + 2 r_max``, so the agents are sorted into cells of that size (fewer than about
    8N cells) and only the same and adjacent cells are searched: O(N) work while the agents
    cannot crowd a cell, as when ``limit`` is about the smallest gap.

    Returns
    -------
    first, second : (P,) int arrays
    gap : (P,) array
        All three empty, with ``finite = False``, when a position is not finite.
    finite : bool
    """
    n = x.shape[0]
    capacity = 4 * n + 16
    first = np.empty(capacity, np.int64)
    second = np.empty(capacity, np.int64)
    gaps = np.empty(capacity)
    found = 0
    rmax = 0.0
    xmin = ymin = np.inf
    xmax = ymax = -np.inf
    for i in range(n):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1])):
            return first[:0], second[:0], gaps[:0], False
        rmax = max(rmax, radius[i])
        xmin = min(xmin, x[i, 0])
        xmax = max(xmax, x[i, 0])
        ymin = min(ymin, x[i, 1])
        ymax = max(ymax, x[i, 1])
    if n < 2:
        return first[:0], second[:0], gaps[:0], True
    if not (math.isfinite(xmax - xmin) and math.isfinite(ymax - ymin)):
        return first[:0], second[:0], gaps[:0], False     # spread beyond float range
    cell = max(limit, 0.0) + 2.0 * rmax
    if cell <= 0.0:                                   # point agents on top of each other
        cell = 1.0
    while ((xmax - xmin) / cell + 1.0) * ((ymax - ymin) / cell + 1.0) > 8.0 * n:
        cell *= 1.25                                  # at most ~8N cells, mostly empty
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
        if capacity - found < n:                # room for agent s's pairs, at most n - 1
            capacity = 2 * capacity + n
            first = _grown(first, capacity)
            second = _grown(second, capacity)
            gaps = _grown(gaps, capacity)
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
                for t in range(s + 1 if dyc == 0 and dxc == 0 else start[c], start[c + 1]):
                    dx = xi - px[t]
                    dy = yi - py[t]
                    reach = limit + ri + pr[t]
                    d2 = dx * dx + dy * dy
                    if d2 < reach * reach and reach > 0.0:
                        g = math.sqrt(d2) - ri - pr[t]
                        if g < limit:
                            first[found] = min(i, order[t])
                            second[found] = max(i, order[t])
                            gaps[found] = g
                            found += 1
    return first[:found], second[:found], gaps[:found], True


@njit(cache=True)
def _grown(a: np.ndarray, capacity: int) -> np.ndarray:
    """``a`` copied into a new array of ``capacity`` entries.

    The grid searches grow their output before the loops over one agent's or one capsule's
    candidates, never inside them: an array that may be replaced inside the innermost loop
    keeps Numba from optimising it (close_pairs took three times as long)."""
    out = np.empty(capacity, a.dtype)
    out[:a.shape[0]] = a
    return out


@njit(cache=True)
def relative_motion(x: np.ndarray, x0: np.ndarray) -> float:
    """How far the agents have moved relative to one another since ``x0``:
    ``max_i |d_i - mean(d)|`` for the displacements ``d = x - x0`` (nan when not finite). No
    pair's gap has changed by more than twice this since ``x0``."""
    n = x.shape[0]
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += x[i, 0] - x0[i, 0]
        my += x[i, 1] - x0[i, 1]
    mx /= n
    my /= n
    moved2 = 0.0
    for i in range(n):
        dx = x[i, 0] - x0[i, 0] - mx
        dy = x[i, 1] - x0[i, 1] - my
        d2 = dx * dx + dy * dy
        if not d2 <= moved2:
            moved2 = d2 if d2 > moved2 else np.nan
    return math.sqrt(moved2)


@njit(cache=True)
def listed_pair_gaps(x: np.ndarray, x0: np.ndarray, first: np.ndarray, second: np.ndarray,
                     radius_sum: np.ndarray, built_gap: np.ndarray) -> tuple[float, float]:
    """The smallest gap of a list of agent pairs now, and how far the agents have moved
    relative to one another since ``x0``.

    The list is in ascending order of ``built_gap``, each pair's gap at ``x0``. A gap has
    changed by at most twice the relative motion ``D`` since then, so once
    ``built_gap[k] - 2D`` exceeds the smallest gap found, no later pair can be smaller and
    the rest of the list is not measured (a margin of 1e-9 m keeps rounding out of it).

    Returns
    -------
    smallest : float
        ``min(|x[first] - x[second]| - radius_sum)``, inf for an empty list, nan when a
        gap is not finite.
    moved : float
        :func:`relative_motion` ``(x, x0)``.
    """
    moved = relative_motion(x, x0)
    reach = 2.0 * moved + 1e-9
    smallest = np.inf
    for k in range(first.shape[0]):
        if built_gap[k] - reach > smallest:
            break
        dx = x[first[k], 0] - x[second[k], 0]
        dy = x[first[k], 1] - x[second[k], 1]
        g = math.sqrt(dx * dx + dy * dy) - radius_sum[k]
        if not g >= smallest:
            smallest = g if g < smallest else np.nan
    return smallest, moved


@njit(cache=True)
def listed_pairs_within(x: np.ndarray, first: np.ndarray, second: np.ndarray,
                        radius_sum: np.ndarray, limit: np.ndarray,
                        cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of a list closer than their own limits and than ``cap``: those
    ``(first[k], second[k])`` with ``|x[first[k]] - x[second[k]]| - radius_sum[k] <
    min(limit[k], cap)``, in list order, and their gaps."""
    m = first.shape[0]
    kept_first = np.empty(m, np.int64)
    kept_second = np.empty(m, np.int64)
    gaps = np.empty(m)
    found = 0
    for k in range(m):
        i, j = first[k], second[k]
        dx = x[i, 0] - x[j, 0]
        dy = x[i, 1] - x[j, 1]
        g = math.sqrt(dx * dx + dy * dy) - radius_sum[k]
        if g < limit[k] and g < cap:
            kept_first[found] = i
            kept_second[found] = j
            gaps[found] = g
            found += 1
    return kept_first[:found], kept_second[:found], gaps[:found]


@njit(cache=True)
def switching_inputs(u: np.ndarray, modes: np.ndarray, x: np.ndarray, v: np.ndarray,
                     near: np.ndarray, leader: int, goal: np.ndarray, offsets: np.ndarray,
                     first: np.ndarray, capsule: np.ndarray, starts: np.ndarray,
                     ends: np.ndarray, radii: np.ndarray, agent_radius: np.ndarray,
                     headings: np.ndarray,
                     term: Any, potential: np.ndarray, team_start: np.ndarray,
                     team_other: np.ndarray, team_term: Any, team: np.ndarray,
                     gains: np.ndarray,
                     codes: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The inputs of the report's switching scheme (§IV) for the agents that do not run
    consensus, written into ``u`` (N, 2), and every agent's mode into ``modes`` (N,): what
    :func:`pmform.core.switching.switching_scheme` states, in one pass over neighbour lists.

    * An agent with ``near[i]`` (inside the detection radius) plans: its target is its
      formation slot ``x[leader] - offsets[leader] + offsets[i]``, or ``goal`` for the leader
      and for everyone when ``leader < 0``; of the K candidates ``x_i + step·headings[k]``
      the one of least ``U_a + U_ob`` wins (eq. 19, with eq. 20 and the pair potential
      ``term``, eq. 21 or any registered kind; ties to the lowest k), exactly as
      :func:`pmform.core.potentials.plan_headings` decides it. It tracks that heading at the speed
      ``min(max_speed, track_gain·|target - x_i|)`` (the leader at its cruise speed; both
      rules compiled from :mod:`pmform.core.switching`):
      ``u_i = track_gain·(speed·heading - v_i)``. Mode ``codes[1]``.
    * The leader when clear heads straight for the goal at the cruise speed,
      ``cruise_speed·min(1, |goal - x|/slow_radius)``, tracked the same way. Mode
      ``codes[2]``.
    * The other followers keep their row of ``u`` (consensus). Mode ``codes[0]``.

    Agent i sees the capsules ``capsule[first[i]:first[i+1]]``: segments ``starts``-``ends``
    of radius ``radii``, measured from their nearest point (:func:`_segment_offset`), so a
    circular obstacle (a segment of zero length) from its centre, as
    :func:`pmform.core.potentials.obstacle_potential` does, and a wall as
    :func:`pmform.core.potentials.wall_potential` does; and its teammates
    ``team_other[team_start[i]:team_start[i+1]]`` as obstacles of their own radius where they
    are now, through ``team_term`` (eq. 21 with the teammate weight and width ``team``).

    Parameters
    ----------
    term : compiled pair potential
        The kind's ``value(d2, R, r, a, b, c)`` from :func:`kind_callbacks`.
    potential : (5,) array
        ``step, w_a, a, b, c``: the planner's step, the attraction weight of eq. 20 and the
        kind's parameters (:meth:`pmform.core.potentials.PotentialParams.arguments`).
    team_start, team_other : int arrays
        Each agent's teammates within range (:func:`pairs_by_agent`); empty lists for none.
    team_term : compiled pair potential
        The Gaussian kind's ``value``; ``team`` (3,) its parameters ``(weight, sigma, 0)``.
    gains : (4,) array
        ``track_gain, max_speed, cruise_speed, slow_radius``.
    codes : tuple of 3 ints
        Mode numbers for formation, avoiding and leader.
    """
    step, w_a = potential[0], potential[1]
    pa, pb, pc = potential[2], potential[3], potential[4]
    gain, max_speed, cruise, slow = gains[0], gains[1], gains[2], gains[3]
    n, n_headings = x.shape[0], headings.shape[0]
    leader_speed = 0.0
    if leader >= 0:
        dx = goal[0] - x[leader, 0]
        dy = goal[1] - x[leader, 1]
        leader_speed = _cruise_speed(math.sqrt(dx * dx + dy * dy), cruise, slow)
    total = np.empty(n_headings)
    for i in range(n):
        if not near[i]:
            if i == leader:
                dx = goal[0] - x[i, 0]
                dy = goal[1] - x[i, 1]
                d = math.sqrt(dx * dx + dy * dy)
                hx, hy = (dx / d, dy / d) if d > 0 else (0.0, 0.0)
                u[i, 0] = gain * (leader_speed * hx - v[i, 0])
                u[i, 1] = gain * (leader_speed * hy - v[i, 1])
                modes[i] = codes[2]
            else:
                modes[i] = codes[0]
            continue
        if leader < 0 or i == leader:
            tx, ty = goal[0], goal[1]
        else:
            tx = x[leader, 0] - offsets[leader, 0] + offsets[i, 0]
            ty = x[leader, 1] - offsets[leader, 1] + offsets[i, 1]
        for k in range(n_headings):
            cx = x[i, 0] + step * headings[k, 0] - tx
            cy = x[i, 1] + step * headings[k, 1] - ty
            total[k] = w_a * (cx * cx + cy * cy)
        for q in range(first[i], first[i + 1]):
            c = capsule[q]
            ex = ends[c, 0] - starts[c, 0]
            ey = ends[c, 1] - starts[c, 1]
            for k in range(n_headings):
                dx, dy = _segment_offset(x[i, 0] + step * headings[k, 0] - starts[c, 0],
                                         x[i, 1] + step * headings[k, 1] - starts[c, 1], ex, ey)
                total[k] += term(dx * dx + dy * dy, agent_radius[i], radii[c], pa, pb, pc)
        for q in range(team_start[i], team_start[i + 1]):
            j = team_other[q]
            for k in range(n_headings):
                dx = x[i, 0] + step * headings[k, 0] - x[j, 0]
                dy = x[i, 1] + step * headings[k, 1] - x[j, 1]
                total[k] += team_term(dx * dx + dy * dy, agent_radius[i], agent_radius[j],
                                      team[0], team[1], team[2])
        best = 0
        for k in range(1, n_headings):
            if total[k] < total[best]:
                best = k
        if i == leader:
            speed = leader_speed
        else:
            dx = tx - x[i, 0]
            dy = ty - x[i, 1]
            speed = _approach_speed(math.sqrt(dx * dx + dy * dy), gain, max_speed)
        u[i, 0] = gain * (speed * headings[best, 0] - v[i, 0])
        u[i, 1] = gain * (speed * headings[best, 1] - v[i, 1])
        modes[i] = codes[1]
    return u, modes


@njit(cache=True)
def blended_leader(xl: np.ndarray, vl: np.ndarray, goal: np.ndarray, grad: np.ndarray,
                   w_a: float, cruise: float, slow_radius: float,
                   gain: float) -> tuple[float, float]:
    """The blended law's leader input: velocity tracking (``gain·(v_des - vl)``) of the
    cruise speed (:func:`pmform.core.switching.cruise_speed` of its distance to ``goal``)
    along the descent of the total potential, ``-(attraction_gradient(xl, goal, w_a) +
    grad)`` (eq. 20 plus the obstacles' gradient ``grad`` at the leader), made a unit vector
    as :func:`pmform.core.planar.unit` makes it; the same operations in the same order as
    those NumPy statements, so the same bits."""
    c = -2.0 * w_a
    dx = -(c * (goal[0] - xl[0]) + grad[0])
    dy = -(c * (goal[1] - xl[1]) + grad[1])
    length = math.sqrt(dx * dx + dy * dy)
    if not length > 0.0:
        length = 1.0
    gx, gy = goal[0] - xl[0], goal[1] - xl[1]
    speed = _cruise_speed(math.sqrt(gx * gx + gy * gy), cruise, slow_radius)
    return gain * (speed * (dx / length) - vl[0]), gain * (speed * (dy / length) - vl[1])


@njit(cache=True)
def potential_gradient(x: np.ndarray, first: np.ndarray, capsule: np.ndarray,
                       starts: np.ndarray, ends: np.ndarray, radii: np.ndarray,
                       agent_radius: np.ndarray, slope: Any, arguments: np.ndarray) -> np.ndarray:
    """Gradient of the obstacle potential at every agent, over neighbour lists.

    ``obstacle_gradient(x, centers, radii, agent_radius, params) + wall_gradient(x, starts,
    ends, wall_radii, agent_radius, params)`` of :mod:`pmform.core.potentials`, each pair's
    term ``2·slope(d², R, r, a, b, c)·(P - q)`` (``q`` the nearest point of the capsule's
    segment: a circle's centre, or the nearest point of a wall), summed over the capsules
    agent i is listed with, ``capsule[first[i]:first[i+1]]``, as :func:`switching_inputs`
    reads them. Pairs left off the lists are those beyond the kind's reach, whose terms are
    zero or negligible.

    Parameters
    ----------
    slope : compiled pair function
        The kind's ``slope`` from :func:`kind_callbacks`.
    arguments : (3,) array
        The kind's parameters ``a, b, c``.

    Returns
    -------
    (N, 2) array
    """
    pa, pb, pc = arguments[0], arguments[1], arguments[2]
    n = x.shape[0]
    grad = np.zeros((n, 2))
    for i in range(n):
        gx = 0.0
        gy = 0.0
        for q in range(first[i], first[i + 1]):
            c = capsule[q]
            dx, dy = _segment_offset(x[i, 0] - starts[c, 0], x[i, 1] - starts[c, 1],
                                     ends[c, 0] - starts[c, 0], ends[c, 1] - starts[c, 1])
            twice = 2.0 * slope(dx * dx + dy * dy, agent_radius[i], radii[c], pa, pb, pc)
            gx += twice * dx
            gy += twice * dy
        grad[i, 0] = gx
        grad[i, 1] = gy
    return grad


@njit(cache=True, inline="always")
def _closing(x: np.ndarray, v: np.ndarray, radius: np.ndarray, i: int, j: int,
             detection: Any, horizon: Any) -> bool:
    """Whether the surfaces of agents i and j are closer than ``detection`` and the pair
    closes at a speed ``c > 0`` with ``gap < horizon · c`` (it would touch within
    ``horizon``); ``detection`` and ``horizon`` one value or one per agent, taken at i."""
    dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
    distance = math.sqrt(dx * dx + dy * dy)
    gap = distance - radius[i] - radius[j]
    if gap < _at(detection, i) and distance > 0.0:
        closing = -(dx * (v[i, 0] - v[j, 0]) + dy * (v[i, 1] - v[j, 1])) / distance
        return closing > 0.0 and gap < _at(horizon, i) * closing
    return False


@njit(cache=True)
def flag_closing(near: np.ndarray, x: np.ndarray, v: np.ndarray, radius: np.ndarray,
                 first: np.ndarray, second: np.ndarray, detection: Any,
                 horizon: Any) -> tuple[np.ndarray, bool]:
    """The switching scheme's detection (§IV) extended to teammates coming at an agent: a
    copy of ``near`` with both agents of every closing pair ``(first[k], second[k])``
    (:func:`_closing`) set, and whether there was any."""
    out = near.copy()
    added = False
    for k in range(first.shape[0]):
        i, j = first[k], second[k]
        if _closing(x, v, radius, i, j, detection, horizon):
            out[i] = True
            out[j] = True
            added = True
    return out, added


@njit(cache=True)
def flag_closing_all(near: np.ndarray, x: np.ndarray, v: np.ndarray, radius: np.ndarray,
                     detection: float, horizon: float) -> tuple[np.ndarray, bool]:
    """:func:`flag_closing` over every pair ``i < j`` (a small team)."""
    n = x.shape[0]
    first = np.empty(n * (n - 1) // 2, np.int64)
    second = np.empty(n * (n - 1) // 2, np.int64)
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            first[k], second[k] = i, j
            k += 1
    return flag_closing(near, x, v, radius, first, second, detection, horizon)


@njit(cache=True)
def relative_speed_bound(v: np.ndarray) -> float:
    """``2 max_i |v_i - v_mean|``: no two agents close faster (``|v_i - v_j|`` is at most
    ``|v_i - v_mean| + |v_j - v_mean|``)."""
    n = v.shape[0]
    mx, my = 0.0, 0.0
    for i in range(n):
        mx += v[i, 0]
        my += v[i, 1]
    mx, my = mx / max(n, 1), my / max(n, 1)
    largest = 0.0
    for i in range(n):
        largest = max(largest, (v[i, 0] - mx) ** 2 + (v[i, 1] - my) ** 2)
    return 2.0 * math.sqrt(largest)


@njit(cache=True)
def limited_rows(u: np.ndarray, limit: float) -> np.ndarray:
    """A copy of ``u`` with every row whose norm exceeds ``limit`` scaled down to it."""
    out = np.empty_like(u)
    for i in range(u.shape[0]):
        norm = math.sqrt(u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1])
        scale = min(1.0, limit / max(norm, 1e-300))
        out[i, 0] = u[i, 0] * scale
        out[i, 1] = u[i, 1] * scale
    return out


@njit(cache=True)
def fastest_speed(v: np.ndarray) -> float:
    """``max_i |v_i|`` over the rows of ``v`` (0 with none; nan or inf when a row is not
    finite, as NumPy's ``max`` gives)."""
    largest = 0.0
    for i in range(v.shape[0]):
        s2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
        if not s2 <= largest:
            largest = s2 if s2 > largest else np.nan
    return math.sqrt(largest)


@njit(cache=True)
def input_changes(u: np.ndarray, u_before: np.ndarray, tolerance: float) -> tuple[int, float]:
    """How a filter changed the inputs: the rows whose largest component changed by more than
    ``tolerance``, and the largest change of a component (nan when a change is nan, as
    NumPy's ``max`` gives)."""
    changed = 0
    largest = 0.0
    for i in range(u.shape[0]):
        dx, dy = abs(u[i, 0] - u_before[i, 0]), abs(u[i, 1] - u_before[i, 1])
        d = np.nan if dx != dx or dy != dy else max(dx, dy)
        changed += d > tolerance
        if not d <= largest:
            largest = d if d > largest else np.nan
    return changed, largest


@njit(cache=True)
def field_at(px: float, py: float, agent_radius: float, starts: np.ndarray, ends: np.ndarray,
             radii: np.ndarray, term: Any, slope: Any,
             arguments: np.ndarray) -> tuple[float, float, float]:
    """The obstacle potential at one point and its gradient, over every capsule.

    ``obstacle_potential + wall_potential`` and ``obstacle_gradient + wall_gradient`` of
    :mod:`pmform.core.potentials` at ``(px, py)`` for an agent of radius ``agent_radius``,
    with the terms of :func:`potential_gradient`. The compiled kind calls the C library's
    ``exp``, as every other kernel does; NumPy's vectorised ``exp`` rounds differently on
    processors with AVX-512, which would make a run depend on the machine.

    Returns
    -------
    value, gx, gy : float
    """
    pa, pb, pc = arguments[0], arguments[1], arguments[2]
    value = 0.0
    gx = 0.0
    gy = 0.0
    for c in range(starts.shape[0]):
        dx, dy = _segment_offset(px - starts[c, 0], py - starts[c, 1],
                                 ends[c, 0] - starts[c, 0], ends[c, 1] - starts[c, 1])
        d2 = dx * dx + dy * dy
        value += term(d2, agent_radius, radii[c], pa, pb, pc)
        twice = 2.0 * slope(d2, agent_radius, radii[c], pa, pb, pc)
        gx += twice * dx
        gy += twice * dy
    return value, gx, gy


@njit(cache=True)
def slot_limits(offsets: np.ndarray, radius: np.ndarray, first: np.ndarray,
                second: np.ndarray) -> np.ndarray:
    """:func:`pmform.sim.control.slot_limits`: half the surface distance between the
    formation slots of each pair, ``0.5 * (np.hypot(*(offsets[first] -
    offsets[second]).T) - radius[first] - radius[second])``."""
    out = np.empty(first.shape[0])
    for k in range(first.shape[0]):
        i, j = first[k], second[k]
        out[k] = 0.5 * (np.hypot(offsets[i, 0] - offsets[j, 0], offsets[i, 1] - offsets[j, 1])
                        - radius[i] - radius[j])
    return out


@njit(cache=True)
def pairs_by_agent(n: int, first: np.ndarray,
                   second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``(first[k], second[k])`` listed by agent, both ways: agent i's partners
    are ``other[start[i]:start[i+1]]`` (a counting sort, O(N + P)), in pair order."""
    start = np.zeros(n + 1, np.int64)
    for k in range(first.shape[0]):
        start[first[k] + 1] += 1
        start[second[k] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    other = np.empty(2 * first.shape[0], np.int64)
    for k in range(first.shape[0]):
        a, b = first[k], second[k]
        other[fill[a]] = b
        fill[a] += 1
        other[fill[b]] = a
        fill[b] += 1
    return start, other


@njit(cache=True)
def sorted_pairs(n: int, first: np.ndarray,
                 second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``(first[k], second[k])`` ordered by ``first``, then by ``second``:
    ``numpy.lexsort((second, first))`` applied to both, in O(N + P) for the short runs of
    pairs that share a ``first`` (a counting sort, then an insertion sort of each run)."""
    start = np.zeros(n + 1, np.int64)
    for k in range(first.shape[0]):
        start[first[k] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    out_first = np.empty_like(first)
    out_second = np.empty_like(second)
    for k in range(first.shape[0]):
        slot = fill[first[k]]
        fill[first[k]] += 1
        out_first[slot] = first[k]
        out_second[slot] = second[k]
    for i in range(n):
        for a in range(start[i] + 1, start[i + 1]):
            value = out_second[a]
            b = a - 1
            while b >= start[i] and out_second[b] > value:
                out_second[b + 1] = out_second[b]
                b -= 1
            out_second[b + 1] = value
    return out_first, out_second


@njit(cache=True)
def team_gradient(x: np.ndarray, first: np.ndarray, second: np.ndarray,
                  agent_radius: np.ndarray, slope: Any, arguments: np.ndarray) -> np.ndarray:
    """Gradient at every agent of the repulsion between teammates: for each pair
    ``(i, j) = (first[k], second[k])`` the term ``2·slope(d², R_i, R_j, a, b, c)·(x_i -
    x_j)`` is added to agent i and subtracted from agent j (each agent is the other's
    obstacle: what :func:`pmform.core.potentials.obstacle_gradient` gives with the other
    agents as obstacles).

    Returns
    -------
    (N, 2) array
    """
    pa, pb, pc = arguments[0], arguments[1], arguments[2]
    grad = np.zeros((x.shape[0], 2))
    for k in range(first.shape[0]):
        i, j = first[k], second[k]
        dx = x[i, 0] - x[j, 0]
        dy = x[i, 1] - x[j, 1]
        twice = 2.0 * slope(dx * dx + dy * dy, agent_radius[i], agent_radius[j], pa, pb, pc)
        grad[i, 0] += twice * dx
        grad[i, 1] += twice * dy
        grad[j, 0] -= twice * dx
        grad[j, 1] -= twice * dy
    return grad


@njit(cache=True)
def barrier_rows(x: np.ndarray, v: np.ndarray, radius: np.ndarray, first: np.ndarray,
                 second: np.ndarray, agent: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                 velocities: np.ndarray, radii: np.ndarray, k0: float, k1: float,
                 margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exponential-CBF rows of :func:`pmform.sim.safety.barrier_rows`, in one pass:
    the agent pairs ``(first[k], second[k])``, then the capsule pairs (agent ``agent[q]``
    and the capsule ``starts[q]``-``ends[q]`` of radius ``radii[q]`` moving at
    ``velocities[q]``), each row ``grad · (u_i - u_j) >= b`` with ``grad = 2 dp``,
    ``b = -(2 |dv_eff|² + k1 h' + k0 h)`` and the barrier ``h = |dp|² - D²``.

    Returns
    -------
    grad : (R, 2) array
    b, h : (R,) arrays
    """
    p, q = first.shape[0], agent.shape[0]
    grad = np.empty((p + q, 2))
    b = np.empty(p + q)
    h = np.empty(p + q)
    for k in range(p + q):
        if k < p:
            i, j = first[k], second[k]
            dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
            vx, vy = v[i, 0] - v[j, 0], v[i, 1] - v[j, 1]
            ex_vx, ex_vy = vx, vy
            reach = radius[i] + radius[j] + margin
        else:
            c = k - p
            i = agent[c]
            ex, ey = ends[c, 0] - starts[c, 0], ends[c, 1] - starts[c, 1]
            ax, ay = x[i, 0] - starts[c, 0], x[i, 1] - starts[c, 1]
            dx, dy = _segment_offset(ax, ay, ex, ey)
            vx, vy = v[i, 0] - velocities[c, 0], v[i, 1] - velocities[c, 1]
            along, length2 = ax * ex + ay * ey, ex * ex + ey * ey
            ex_vx, ex_vy = vx, vy
            if 0.0 < along < length2:       # the nearest point slides: tangent part removed
                slide = (vx * ex + vy * ey) / length2
                ex_vx, ex_vy = vx - slide * ex, vy - slide * ey
            reach = radius[i] + radii[c] + margin
        barrier = dx * dx + dy * dy - reach * reach
        rate = 2.0 * (dx * vx + dy * vy)
        grad[k, 0], grad[k, 1] = 2.0 * dx, 2.0 * dy
        b[k] = -(2.0 * (ex_vx * ex_vx + ex_vy * ex_vy) + k1 * rate + k0 * barrier)
        h[k] = barrier
    return grad, b, h


@njit(cache=True)
def agent_rows(n: int, first: np.ndarray, agent: np.ndarray, second: np.ndarray,
               grad: np.ndarray, b: np.ndarray,
               limit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each agent's own rows of the decentralised filter, grouped by agent for
    :func:`planar_qp`.

    The rows ``grad · (u_i - u_j) >= b`` are the agent pairs ``(first[k], second[k])``, then
    the capsule pairs of agents ``agent[q]`` (a capsule's row is ``grad · u_i >= b``). Of a
    pair's row each agent takes half, ``grad · u_i >= b/2`` and ``-grad · u_j >= b/2``; an
    obstacle or wall row is its agent's whole. A row that holds for every ``|u| <= limit``
    (``rhs <= -|coef| limit``) cannot be active and is left out. As the NumPy statement in
    :func:`pmform.sim.safety.local_rows` orders them: by agent, each agent's own rows in row
    order, then its mirrored halves. A counting sort: one pass counts each agent's live
    rows, one places the own rows, one the mirrored halves.

    Returns
    -------
    start : (n + 1,) int array
        Agent i's rows are ``start[i]:start[i+1]``.
    coef : (M, 2) array
    rhs : (M,) array
    partner : (M,) int array
        For a row that is an agent pair's half, the pair's other agent; -1 for an
        obstacle's or a wall's row.
    """
    pairs, rows = first.shape[0], b.shape[0]
    finite = math.isfinite(limit)
    live = np.empty(rows, np.bool_)     # a pair's halves share their rhs, so live together
    count = np.zeros(n + 1, np.int64)
    for k in range(rows):
        rhs_k = 0.5 * b[k] if k < pairs else b[k]
        norm = math.sqrt(grad[k, 0] * grad[k, 0] + grad[k, 1] * grad[k, 1])
        live[k] = not finite or rhs_k > -norm * limit
        if live[k]:
            if k < pairs:
                count[first[k] + 1] += 1
                count[second[k] + 1] += 1
            else:
                count[agent[k - pairs] + 1] += 1
    for i in range(n):
        count[i + 1] += count[i]
    start = count
    fill = start[:-1].copy()
    coef = np.empty((start[n], 2))
    rhs = np.empty(start[n])
    partner = np.empty(start[n], np.int64)
    for k in range(rows):                                # the own rows, in row order
        if live[k]:
            i = first[k] if k < pairs else agent[k - pairs]
            slot = fill[i]
            fill[i] += 1
            coef[slot, 0], coef[slot, 1] = grad[k, 0], grad[k, 1]
            rhs[slot] = 0.5 * b[k] if k < pairs else b[k]
            partner[slot] = second[k] if k < pairs else -1
    for k in range(pairs):                               # then the mirrored halves
        if live[k]:
            j = second[k]
            slot = fill[j]
            fill[j] += 1
            coef[slot, 0], coef[slot, 1] = -grad[k, 0], -grad[k, 1]
            rhs[slot] = 0.5 * b[k]
            partner[slot] = first[k]
    return start, coef, rhs, partner


RELAX_STEPS = 40
"""Bisection steps for the shift of :func:`local_filter`'s relaxed halves (to 2^-40 of it)."""


@njit(cache=True)
def _nearest_feasible(px: float, py: float, coef: np.ndarray, rhs: np.ndarray, lo_row: int,
                      hi_row: int, shift: float, soft: np.ndarray,
                      limit: float) -> tuple[float, float, bool]:
    """The point nearest ``(px, py)`` meeting the rows ``lo_row:hi_row`` of
    ``coef · u >= rhs`` (each row marked ``soft`` lowered by ``shift·|coef|``, or by
    ``shift`` where ``coef = 0``: its half-plane moved ``shift`` toward the agent) and
    ``|u| <= limit``, as :func:`planar_qp` describes; ``ok`` False when there is none
    (the point is then ``(px, py)`` scaled down to the disc)."""
    finite = math.isfinite(limit)
    norm0 = math.sqrt(px * px + py * py)
    sx, sy = (px * limit / norm0, py * limit / norm0) if finite and norm0 > limit \
        else (px, py)
    ux, uy = sx, sy                                      # the optimum over the disc
    for k in range(lo_row, hi_row):
        gx, gy = coef[k, 0], coef[k, 1]
        g2 = gx * gx + gy * gy
        rk = rhs[k]
        if shift != 0.0 and soft[k]:
            rk -= shift * (math.sqrt(g2) if g2 > 0.0 else 1.0)
        slack = gx * ux + gy * uy - rk
        if slack >= -1e-12 * (abs(rk) + abs(gx * ux) + abs(gy * uy) + 1e-12):
            continue                                     # met: still the optimum
        if g2 == 0.0:                                    # 0 >= rhs > 0: nothing meets it
            if rk <= 0.0:
                continue
            return sx, sy, False
        # on the line g·u = rhs: u = q + t d, q the projection of u0, d along the line
        t0 = (rk - gx * px - gy * py) / g2
        qx, qy = px + t0 * gx, py + t0 * gy
        norm_g = math.sqrt(g2)
        dx, dy = -gy / norm_g, gx / norm_g
        lo, hi = -np.inf, np.inf
        if finite:                                       # |q + t d| <= limit
            along = qx * dx + qy * dy
            rest = limit * limit - (qx * qx + qy * qy) + along * along
            if rest < 0.0:
                return sx, sy, False
            w = math.sqrt(rest)
            lo, hi = -along - w, -along + w
        for j in range(lo_row, k):                       # the rows before: a t >= c
            hx, hy = coef[j, 0], coef[j, 1]
            rj = rhs[j]
            if shift != 0.0 and soft[j]:
                h2 = hx * hx + hy * hy
                rj -= shift * (math.sqrt(h2) if h2 > 0.0 else 1.0)
            a = hx * dx + hy * dy
            c = rj - (hx * qx + hy * qy)
            scale = 1e-12 * (abs(rj) + abs(hx * qx) + abs(hy * qy) + 1e-12)
            if abs(a) <= 1e-15 * math.sqrt(hx * hx + hy * hy):
                if c > scale:                            # parallel and beyond the line
                    return sx, sy, False
            elif a > 0.0:
                lo = max(lo, c / a)
            else:
                hi = min(hi, c / a)
        if lo > hi:
            if lo - hi > 1e-9 * (1.0 + abs(lo) + abs(hi)):
                return sx, sy, False
            lo = hi = 0.5 * (lo + hi)                    # a single point, up to rounding
        t = min(max(0.0, lo), hi)                        # nearest to the projection
        ux, uy = qx + t * dx, qy + t * dy
    return ux, uy, True


@njit(cache=True)
def planar_qp(u0: np.ndarray, start: np.ndarray, coef: np.ndarray, rhs: np.ndarray,
              limit: float) -> tuple[np.ndarray, np.ndarray]:
    """For every agent i the point of the plane nearest to ``u0[i]`` that meets its rows
    ``coef[k] · u >= rhs[k]``, ``k`` in ``start[i]:start[i+1]``, and ``|u| <= limit``.

    ``min |u - u0_i|²`` subject to those half-planes and the disc, a strictly convex problem
    in two variables, solved incrementally as Seidel's algorithm solves a planar linear
    programme (R. Seidel, "Small-dimensional linear programming and convex hulls made
    easy", Discrete Comput. Geom. 6, 1991): start from the optimum over the disc alone
    (``u0`` scaled down to it); add the rows one by one; while the optimum meets the new
    row it stays the optimum, else the new optimum lies on the row's line, where the
    problem is one-dimensional: the point of the line nearest ``u0`` (its projection),
    clipped to the interval the disc and the rows before leave on the line. An empty
    interval means no point meets them all. Exact, O(m²) at worst for m rows and O(m) when
    few rows bind, no work space.

    Returns
    -------
    u : (N, 2) array
        The optima (``u0`` clipped to the disc where an agent has no feasible point).
    feasible : (N,) bool array
    """
    n = u0.shape[0]
    u = np.empty((n, 2))
    feasible = np.ones(n, np.bool_)
    hard = np.zeros(coef.shape[0], np.bool_)
    for i in range(n):
        u[i, 0], u[i, 1], feasible[i] = _nearest_feasible(
            u0[i, 0], u0[i, 1], coef, rhs, start[i], start[i + 1], 0.0, hard, limit)
    return u, feasible


@njit(cache=True)
def _take_up_shortfalls(u: np.ndarray, u_law: np.ndarray, feasible: np.ndarray,
                        start: np.ndarray, coef: np.ndarray, rhs: np.ndarray,
                        partner: np.ndarray, limit: float) -> None:
    """Where an agent ``i`` without a feasible input misses its half of a pair's condition
    ``g·(u_i - u_j) >= b``, its partner ``j`` (feasible) takes up the rest if it can: its
    half ``-g·u_j >= b/2`` becomes ``-g·u_j >= b - g·u_i`` (raised by the shortfall
    ``b/2 - g·u_i``, never lowered), and ``j`` solves its problem again with those rows; if
    that has no solution it keeps its first input. In place on ``u``."""
    if feasible.all():
        return
    work_coef = np.empty((coef.shape[0], 2))
    work_rhs = np.empty(coef.shape[0])
    whole = np.zeros(coef.shape[0], np.bool_)
    n = u.shape[0]
    for j in range(n):
        if not feasible[j]:
            continue
        raised = False
        m = 0
        for k in range(start[j], start[j + 1]):
            work_coef[m, 0], work_coef[m, 1] = coef[k, 0], coef[k, 1]
            work_rhs[m] = rhs[k]
            i = partner[k]
            if i >= 0 and not feasible[i]:
                short = rhs[k] + coef[k, 0] * u[i, 0] + coef[k, 1] * u[i, 1]
                if short > 0.0:
                    work_rhs[m] += short
                    raised = True
            m += 1
        if not raised:
            continue
        ux, uy, ok = _nearest_feasible(u_law[j, 0], u_law[j, 1], work_coef, work_rhs, 0, m,
                                       0.0, whole, limit)
        if ok:
            u[j, 0], u[j, 1] = ux, uy


@njit(cache=True)
def local_filter(u_law: np.ndarray, x: np.ndarray, v: np.ndarray, radius: np.ndarray,
                 first: np.ndarray, second: np.ndarray, agent: np.ndarray,
                 capsule: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                 velocities: np.ndarray, radii: np.ndarray, k0: float, k1: float,
                 margin: float, limit: float,
                 brake_gain: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The decentralised filter of :func:`pmform.sim.safety.filter_inputs`
    (``solver = "local"``) in one call: the rows (:func:`barrier_rows`, the capsule pairs
    ``(agent[q], capsule[q])`` indexing the capsule arrays), each agent's share of them
    (:func:`agent_rows`), its 2-D QP (:func:`planar_qp`). An agent with no solution takes
    the point nearest ``u_law`` with its pair halves shifted by the smallest common amount
    that leaves one (bisection, :data:`RELAX_STEPS`), or, when its obstacle and wall rows
    alone leave none, the braking law ``-brake_gain v`` scaled down to ``limit``
    (:func:`pmform.sim.safety.braking_inputs`); its partners then take up what it misses
    (:func:`_take_up_shortfalls`).

    Returns
    -------
    u : (N, 2) array
    feasible : (N,) bool array
    smallest_barrier : float
        ``min h`` over the pairs, ``inf`` with none.
    """
    n = x.shape[0]
    grad, b, h = barrier_rows(x, v, radius, first, second, agent, starts[capsule],
                              ends[capsule], velocities[capsule], radii[capsule], k0, k1,
                              margin)
    start, coef, rhs, partner = agent_rows(n, first, agent, second, grad, b, limit)
    half = partner >= 0
    u, feasible = planar_qp(u_law, start, coef, rhs, limit)
    for i in range(n):
        if feasible[i]:
            continue
        px, py = u_law[i, 0], u_law[i, 1]
        ux, uy, ok = _nearest_feasible(px, py, coef, rhs, start[i], start[i + 1], np.inf,
                                       half, limit)
        if ok:             # the smallest common shift of the halves that leaves a point
            lo, hi = 0.0, 1.0
            while not _nearest_feasible(px, py, coef, rhs, start[i], start[i + 1], hi,
                                        half, limit)[2]:
                lo, hi = hi, 2.0 * hi
            for _ in range(RELAX_STEPS):
                mid = 0.5 * (lo + hi)
                if _nearest_feasible(px, py, coef, rhs, start[i], start[i + 1], mid, half,
                                     limit)[2]:
                    hi = mid
                else:
                    lo = mid
            ux, uy, _ = _nearest_feasible(px, py, coef, rhs, start[i], start[i + 1], hi,
                                          half, limit)
        else:              # its obstacles and walls alone leave none: it brakes
            ux, uy = -brake_gain * v[i, 0], -brake_gain * v[i, 1]
            if math.isfinite(limit):
                scale = min(1.0, limit / max(math.hypot(ux, uy), 1e-300))
                ux, uy = ux * scale, uy * scale
        u[i, 0], u[i, 1] = ux, uy
    _take_up_shortfalls(u, u_law, feasible, start, coef, rhs, partner, limit)
    smallest = np.inf
    for k in range(h.shape[0]):
        smallest = min(smallest, h[k])
    return u, feasible, smallest


TRAP, LEAVE, STOP = 1, 2, 3
"""What :func:`escape_watch` marks an agent with (0: nothing)."""


@njit(cache=True)
def escape_watch(x: np.ndarray, offsets: np.ndarray, n: int, runs: np.ndarray,
                 leader: np.ndarray, goal: np.ndarray, on: np.ndarray, anchor: np.ndarray,
                 target_anchor: np.ndarray, since: np.ndarray, following: np.ndarray,
                 hit: np.ndarray, hit_target: np.ndarray, started: np.ndarray,
                 gave_up: np.ndarray, near: np.ndarray, t: float, progress: np.ndarray,
                 wait: np.ndarray, limit: np.ndarray,
                 slow_radius: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bookkeeping of :class:`pmform.sim.escape.BoundaryEscape` for one control period,
    in one pass over the agents of every run; the anchors are updated in place.

    Run r's agents are the rows ``r·n .. r·n + n - 1`` of ``x``, ``offsets`` and ``near``,
    and their escape state is at the rows ``runs[r]·n + i`` of the state arrays (a pack
    keeps every run's state, whichever runs are in the shared space); ``leader[r]`` (-1 for
    none), ``goal[r]`` and the parameters ``progress[r]``, ``wait[r]``, ``limit[r]`` and
    ``slow_radius[r]`` are the run's; a run with ``on[r]`` False is left alone.

    Each agent's target is the goal (the leader, or every agent when ``leader < 0``) or its
    slot ``x_leader - h_leader + h_i``. An agent that is not ``near`` an obstacle and not
    following has no anchor (nan); one that is near, and has none or has moved, or whose
    target has moved, more than ``progress`` from its anchors gets new anchors at time
    ``t``: the time it may be trapped after counts from when it came near. A following agent
    stops following (new anchors) when it is not ``near`` an obstacle, its target has moved
    ``progress`` from where it was trapped, or it has followed ``limit`` seconds; in the
    last case an agent whose target is the goal has given up (``gave_up``) and is not
    trapped again until the goal moves (the stall watch then ends the run). ``following``
    is read, not changed.

    Returns
    -------
    target : (R·n, 2) array
        nan for the agents neither near, following nor given up (nothing reads it).
    marks : (R·n,) int8 array
        :data:`TRAP` for the agents not following, farther from their target than
        ``2·progress`` (the leader: than ``slow_radius``), ``near`` an obstacle and without
        moving for more than ``wait`` seconds: trapped if the way to their target climbs
        the potential; :data:`LEAVE` for the following agents ``progress`` closer to their
        target than where they were trapped: they leave if the way to their target is
        free; :data:`STOP` for the following agents that stop following; else 0.
    acting : (R,) bool array
        Whether an agent of the run is marked or goes on following.
    """
    target = np.full((x.shape[0], 2), np.nan)
    marks = np.zeros(x.shape[0], np.int8)
    acting = np.zeros(leader.shape[0], np.bool_)
    for r in range(leader.shape[0]):
        if not on[r]:
            continue
        a, b, lead = r * n, runs[r] * n, leader[r]
        step = progress[r]
        for i in range(n):
            q, k = a + i, b + i
            if not (following[k] or near[q] or gave_up[k]):
                anchor[k, 0] = math.nan        # the clock starts when it comes near
                continue
            if lead < 0 or i == lead:
                tx, ty = goal[r, 0], goal[r, 1]
            else:
                tx = x[a + lead, 0] - offsets[a + lead, 0] + offsets[q, 0]
                ty = x[a + lead, 1] - offsets[a + lead, 1] + offsets[q, 1]
            target[q, 0], target[q, 1] = tx, ty
            distance = math.hypot(tx - x[q, 0], ty - x[q, 1])
            still = (math.hypot(x[q, 0] - anchor[k, 0], x[q, 1] - anchor[k, 1]) <= step
                     and math.hypot(tx - target_anchor[k, 0], ty - target_anchor[k, 1])
                     <= step)                                  # nan anchors: moved
            reset = not still
            target_moved = math.hypot(tx - hit_target[k, 0], ty - hit_target[k, 1]) > step
            if following[k]:
                acting[r] = True
                if not near[q] or t - started[k] > limit[r] or target_moved:
                    marks[q] = STOP
                    reset = True
                    gave_up[k] = (lead < 0 or i == lead) and near[q] and not target_moved
                elif distance < hit[k] - step:
                    marks[q] = LEAVE
            else:
                gave_up[k] = gave_up[k] and not target_moved      # a new goal: try again
                if not near[q]:                # the clock starts when it comes near
                    anchor[k, 0] = math.nan
                    continue
                if (still and t - since[k] > wait[r] and not gave_up[k]
                        and distance > (slow_radius[r] if i == lead else 2.0 * step)):
                    marks[q] = TRAP
                    acting[r] = True
            if reset:
                anchor[k, 0], anchor[k, 1] = x[q, 0], x[q, 1]
                target_anchor[k, 0], target_anchor[k, 1] = tx, ty
                since[k] = t
    return target, marks, acting


@njit(cache=True)
def boundary_inputs(u: np.ndarray, x: np.ndarray, v: np.ndarray, following: np.ndarray,
                    side: np.ndarray, level: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                    capsule_radii: np.ndarray, radius: np.ndarray, term: Any, slope: Any,
                    arguments: np.ndarray, leader: int, level_gain: float, cruise: float,
                    fastest: float, gain: float, team: np.ndarray) -> None:
    """The inputs of the agents that follow a boundary
    (:class:`pmform.sim.escape.BoundaryEscape`), written into their rows of ``u``.

    With ``U, g`` the obstacle potential and its gradient at ``x_i`` (:func:`field_at`),
    ``ĝ = g/|g|`` and ``τ = side_i·ĝ⊥``, agent i tracks (``u = gain·(v_d - v)``,
    :func:`pmform.core.switching.velocity_tracking`) the velocity
    ``speed · unit(τ - level_gain·(U - level_i)/|g| · ĝ)``, ``speed`` being ``cruise`` for
    the ``leader`` and ``fastest`` for the others, plus the teammates' repulsion
    ``team_i``. An agent where the gradient vanishes keeps its input.
    """
    for i in range(x.shape[0]):
        if not following[i]:
            continue
        value, gx, gy = field_at(x[i, 0], x[i, 1], radius[i], starts, ends, capsule_radii,
                                 term, slope, arguments)
        size = math.hypot(gx, gy)
        if not size > 0:
            continue
        nx, ny = gx / size, gy / size
        pull = level_gain * (value - level[i]) / size
        dx = side[i] * -ny - pull * nx
        dy = side[i] * nx - pull * ny
        length = max(math.hypot(dx, dy), 1e-300)
        speed = cruise if i == leader else fastest
        u[i, 0] = gain * (speed * (dx / length) - v[i, 0]) + team[i, 0]
        u[i, 1] = gain * (speed * (dy / length) - v[i, 1]) + team[i, 1]


@njit(cache=True)
def formation_summary(x: np.ndarray, h: np.ndarray, leader: int,
                      goal: np.ndarray) -> tuple[float, float, float, float, float]:
    """What the loop checks after every step, in one pass over the agents.

    With ``e = x - h`` and the reference ``c = e[leader]`` (``leader >= 0``) or
    ``e.mean(axis=0)``:

    * ``error = sqrt(((e - c)**2).sum() / N)``, the formation error of
      :func:`pmform.core.formation.formation_error`;
    * ``c``, the formation's reference point (:func:`pmform.core.formation.reference`);
    * ``spread = abs(x - goal).max()``, nan when the state is not finite;
    * ``leader_distance = |x[leader] - goal|`` (nan without a leader).

    Returns
    -------
    error, cx, cy, spread, leader_distance : float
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
        return np.nan, np.nan, np.nan, np.nan, np.nan
    leader_distance = np.nan
    if leader < 0:
        cx /= n
        cy /= n
    else:
        cx = x[leader, 0] - h[leader, 0]
        cy = x[leader, 1] - h[leader, 1]
        dx = x[leader, 0] - goal[0]
        dy = x[leader, 1] - goal[1]
        leader_distance = math.sqrt(dx * dx + dy * dy)
    total = 0.0
    for i in range(n):
        dx = x[i, 0] - h[i, 0] - cx
        dy = x[i, 1] - h[i, 1] - cy
        total += dx * dx + dy * dy
    return math.sqrt(total / n), cx, cy, spread, leader_distance


# ------------------------------------------------- calls into pymunk's extension

# Calls into pymunk's extension from compiled loops: Chipmunk stepped, and the bodies'
# forces written and state read, through the C entry points pymunk's batch API calls.
#
# ``pymunk.batch.set_space_bodies`` and ``get_space_bodies`` each make one call,
# ``cpSpaceEachBody(space, iterator, data)``, with one of pymunk's batch iterators and a
# ``pmBatchedData`` naming the fields and the buffer, after a few CFFI steps in Python (a
# new ``pmBatchedData``, its fields set, the cursor reset and put back): 5–10 µs a call,
# beside a read of 1000 bodies' state that takes a few µs in C. Here the same calls are
# made from compiled code with the same data, prepared once
# (:class:`pmform.sim.world.DirectSteps`: addresses as integers, the buffers' headers as
# NumPy views), so the bodies get the same forces and give the same state, bit for bit.
# :class:`pmform.sim.world.BatchIO` writes and reads through :func:`write_forces` and
# :func:`read_state`, and the compiled substeps (:mod:`pmform.sim.substeps`) step the space
# with them and :func:`space_step`.
#
# The function pointers are called from their addresses (two intrinsics), so a kernel taking
# them stays cached on disk and its call costs no ctypes conversion (about 2 µs a function
# pointer).
#
# ``handles`` is :attr:`pmform.sim.world.DirectSteps.handles`: the ``cpSpace``, pymunk's set
# iterator and its data (the force buffer), its get iterator and its data (the state
# buffer), the address of the state buffer's rows, ``cpSpaceStep`` and ``cpSpaceEachBody``.


@intrinsic
def _space_step(typingctx: object, address: types.Integer, space: types.Integer,
                dt: types.Float) -> tuple:
    """``cpSpaceStep(space, dt)``, the function at ``address`` (compiled only)."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        function = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.DoubleType()])
        builder.call(builder.inttoptr(args[0], function.as_pointer()), [args[1], args[2]])
        return context.get_dummy_value()
    return types.void(types.uint64, types.uint64, types.float64), codegen


@intrinsic
def _each_body(typingctx: object, address: types.Integer, space: types.Integer,
               iterator: types.Integer, data: types.Integer) -> tuple:
    """``cpSpaceEachBody(space, iterator, data)``, the function at ``address`` (compiled
    only): pointers called from their addresses, so a kernel taking them stays cached on
    disk and its call costs no ctypes conversion (about 2 µs a function pointer)."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        word = ir.IntType(64)
        function = ir.FunctionType(ir.VoidType(), [word, word, word])
        builder.call(builder.inttoptr(args[0], function.as_pointer()), list(args[1:]))
        return context.get_dummy_value()
    return types.void(types.uint64, types.uint64, types.uint64, types.uint64), codegen


@njit(cache=True)
def write_forces(handles: np.ndarray, set_count: np.ndarray, force_count: int) -> None:
    """``pymunk.batch.set_space_bodies(space, FORCE, force buffer)``: every body's force
    from the force buffer, in Chipmunk's body order (its cursor ``set_count[0]`` from 0,
    then put back to ``force_count``)."""
    set_count[0] = 0
    _each_body(handles[7], handles[0], handles[1], handles[2])
    set_count[0] = force_count


@njit(cache=True)
def space_step(handles: np.ndarray, dt: float) -> None:
    """``cpSpaceStep(space, dt)``: what ``Space.step`` calls while nothing waits to be added
    or removed after it (:meth:`pmform.sim.world.World.direct_steps`)."""
    _space_step(handles[6], handles[0], dt)


@njit(cache=True)
def read_state(handles: np.ndarray, get_count: np.ndarray, get_buffer: np.ndarray,
               rows: np.ndarray, agent_rows: np.ndarray, x: np.ndarray,
               v: np.ndarray) -> None:
    """``pymunk.batch.get_space_bodies(space, POSITION | VELOCITY, state buffer)`` into a
    cleared buffer (``get_count[0] = 0``), then the agents' rows of it, ``rows[agent_rows]``,
    into ``x`` and ``v`` (:func:`gather_state`). The rows must not have
    moved (``get_buffer[1]``, the buffer's address of them, equal to ``handles[5]``): a read
    of the same bodies never grows the buffer."""
    get_count[0] = 0
    _each_body(handles[7], handles[0], handles[3], handles[4])
    if get_buffer[1] != handles[5]:
        raise RuntimeError("pymunk moved its state buffer during a read")
    gather_state(rows, agent_rows, x, v)


# ------------------------------------------ the substeps between two control ticks

GLIDE_TICK, GLIDE_GOAL, GLIDE_CONTACT, GLIDE_REBUILD, GLIDE_DIVERGED = range(5)
"""Why :func:`glide` stopped at a step: measured, the step of the next control tick (or the
last) and the goal reached; not measured, a contact began, a clearance list must be built
again, the state diverged."""


@njit(cache=True)
def _min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: ``b`` if ``b < a``, else ``a`` (also when one is nan)."""
    return b if b < a else a


@njit(cache=True)
def glide(handles: np.ndarray, set_count: np.ndarray, get_count: np.ndarray, force_count: int,
          get_buffer: np.ndarray, rows: np.ndarray, agent_rows: np.ndarray, begun: np.ndarray,
          clock: np.ndarray, dt: float, first: int, stop: int, every: int, x: np.ndarray,
          v: np.ndarray, positions: np.ndarray, velocities: np.ndarray, rec_t: np.ndarray,
          rec_modes: np.ndarray, rec_error: np.ndarray, rec_obstacle: np.ndarray,
          rec_agents: np.ndarray, rec_walls: np.ndarray, size: np.ndarray, modes: np.ndarray,
          h: np.ndarray, leader: int, goal: np.ndarray, tolerance: float,
          formation_tolerance: float, runaway: float, horizon: float, walls: bool,
          built_at: np.ndarray, starts: np.ndarray, starts0: np.ndarray, agent: np.ndarray,
          capsule: np.ndarray, ends: np.ndarray, capsule_radius_sum: np.ndarray,
          is_wall: np.ndarray, obstacle_limit: float, wall_limit: float,
          pairs_at: np.ndarray, first_agent: np.ndarray, second_agent: np.ndarray,
          pair_radius_sum: np.ndarray, built_gap: np.ndarray, pair_limit: float,
          gaps: np.ndarray, last: np.ndarray, summary: np.ndarray) -> tuple[int, int]:
    """Take physics steps ``first, first + 1, ...`` until one needs the loop's stages
    (the module's list), and return ``(step, why)`` for that step, taken and read.

    Each step, as :meth:`pmform.sim.world.World.step` and the loop's stages do it:

    1. the held forces written (:func:`write_forces` with
       ``handles``, ``set_count`` and ``force_count``);
    2. ``clock[0] += dt`` and the space stepped (:func:`space_step`);
    3. the state read (:func:`read_state` with ``get_count``,
       ``get_buffer``, ``rows`` and ``agent_rows``) into the recording's next rows
       ``positions[k]``, ``velocities[k]`` (``k = size[0]``) on a step that ``every``
       divides, else into ``x`` and ``v``;
    4. a new contact (``begun[0]`` changed): stop here (``GLIDE_CONTACT``);
    5. the summary (:func:`formation_summary` over ``h``, ``leader``,
       ``goal``): a spread beyond ``runaway`` (or nan) stops here (``GLIDE_DIVERGED``);
    6. the clearances' minima from their lists, as
       :meth:`pmform.sim.proximity.ObstacleClearance.min_gaps` (``built_at``, ``starts``,
       ``starts0``, ``agent``, ``capsule``, ``ends``, ``capsule_radius_sum``, ``is_wall``,
       ``obstacle_limit``, ``wall_limit``) and
       :meth:`pmform.sim.proximity.AgentClearance.min_gap` (``pairs_at``, ``first_agent``,
       ``second_agent``, ``pair_radius_sum``, ``built_gap``, ``pair_limit``; no list when
       ``pairs_at`` is empty: fewer than two agents) compute them, capped at ``horizon``:
       a failed bound stops here (``GLIDE_REBUILD``);
    7. the step is measured, as the measure stage keeps it: ``last`` = the three answers
       (obstacles, walls, agents), the running minima ``gaps`` (obstacles, agents, walls if
       ``walls``) lowered;
    8. the step of the next tick or the last (``step == stop``: ``GLIDE_TICK``), or the goal
       reached (:func:`pmform.core.stops.in_goal` with ``tolerance`` and
       ``formation_tolerance``: ``GLIDE_GOAL``): ``summary`` = the summary, and stop here;
    9. on a recorded step the sample written (``rec_t``, ``rec_modes`` = ``modes``,
       ``rec_error``, the minima capped as :meth:`pmform.sim.loop._Recorder.append` caps
       them), ``size[0]`` raised and ``gaps`` set back to inf.

    Of a step that stops at 4–6 nothing is kept but its physics, its clock and its state
    read: the loop measures it again. One that stops at 8 is measured: the loop goes on
    from its checks.
    """
    begun_before = begun[0]
    agents = x.shape[0]
    for step in range(first, stop + 1):
        write_forces(handles, set_count, force_count)
        clock[0] += dt
        space_step(handles, dt)
        k = size[0]
        recorded = step % every == 0
        xs = positions[k] if recorded else x
        vs = velocities[k] if recorded else v
        read_state(handles, get_count, get_buffer, rows, agent_rows, xs, vs)
        if begun[0] != begun_before:
            return step, GLIDE_CONTACT
        error, cx, cy, spread, leader_distance = formation_summary(xs, h, leader, goal)
        if not spread <= runaway:
            return step, GLIDE_DIVERGED
        obstacle, wall, moved = listed_capsule_minima(
            xs, built_at, starts, starts0, agent, capsule, ends, capsule_radius_sum, is_wall)
        obstacle = _min(obstacle, horizon)
        wall = _min(wall, horizon)
        if not (obstacle <= obstacle_limit - moved and wall <= wall_limit - moved):
            return step, GLIDE_REBUILD
        pair = horizon
        if pairs_at.shape[0] == agents and agents >= 2:
            smallest, moved = listed_pair_gaps(xs, pairs_at, first_agent,
                                                       second_agent, pair_radius_sum,
                                                       built_gap)
            pair = _min(smallest, horizon)
            if not pair <= pair_limit - 2.0 * moved:
                return step, GLIDE_REBUILD
        last[0] = obstacle
        last[1] = wall
        last[2] = pair
        if obstacle < gaps[0]:
            gaps[0] = obstacle
        if walls and wall < gaps[2]:
            gaps[2] = wall
        if pair < gaps[1]:
            gaps[1] = pair
        reached = _in_goal(error, cx, cy, goal[0], goal[1], tolerance,
                                   formation_tolerance)
        if step == stop or reached:
            summary[0] = error
            summary[1] = cx
            summary[2] = cy
            summary[3] = spread
            summary[4] = leader_distance
            return step, GLIDE_TICK if step == stop else GLIDE_GOAL
        if recorded:
            rec_t[k] = step * dt
            rec_modes[k] = modes
            rec_error[k] = error
            rec_obstacle[k] = _min(gaps[0], horizon)
            rec_agents[k] = gaps[1]
            if walls:
                rec_walls[k] = _min(gaps[2], horizon)
            size[0] = k + 1
            gaps[0] = gaps[1] = gaps[2] = math.inf
    return stop, GLIDE_TICK       # not reached: the loop returns at ``stop``


def cached(folder: Path | None = None) -> bool:
    """Whether Numba's cache on disk holds compiled kernels of this module; if not, the first
    call of each compiles it, several seconds in all, once after installing.

    Numba keeps the cache in ``__pycache__`` beside this file, or under ``NUMBA_CACHE_DIR``
    (``numba.config.CACHE_DIR``) when that is set or the package folder is read-only;
    ``folder`` names another place to look.
    """
    import numba

    places = [Path(folder)] if folder is not None else [Path(__file__).parent / "__pycache__"]
    if folder is None and numba.config.CACHE_DIR:
        places.append(Path(numba.config.CACHE_DIR))
    pattern = f"{Path(__file__).stem}.*.nbi"
    return any(next(place.rglob(pattern), None) is not None for place in places
               if place.is_dir())


def announce_compilation() -> None:
    """Say on stderr why the first run after installing pauses, when it will (see
    :func:`cached`)."""
    if not cached():
        print("pmform: compiling the simulation kernels, once after installing (10–20 s)",
              file=sys.stderr)


# ------------------------------------------------------------------ packs of runs
# :mod:`pmform.sim.packed`: R runs of n agents each, run r's agents the rows r*n:(r+1)*n,
# each pass one loop over the runs calling the single run's kernels and rules.

RUNNING, GOAL, DIVERGED, STALLED = 0, 1, 2, 3
"""How a run of a pack stands after :func:`packed_measure`."""


@njit(cache=True)
def packed_measure(x: np.ndarray, h: np.ndarray, n: int, leader: np.ndarray,
                   goal: np.ndarray, pair_agent: np.ndarray, pair_capsule: np.ndarray,
                   pair_gap: np.ndarray, is_wall: np.ndarray, radius: np.ndarray,
                   runaway: np.ndarray, tolerance: np.ndarray,
                   formation_tolerance: np.ndarray, patience: np.ndarray,
                   escaping: np.ndarray, best: np.ndarray, since: np.ndarray, checking: bool,
                   tick: bool, t: float, gaps: np.ndarray, summary: np.ndarray,
                   status: np.ndarray) -> None:
    """The measure and checks stages of :class:`pmform.sim.loop._Run` for every run of a
    pack at once.

    For run r: ``summary[r]`` = :func:`formation_summary` of its rows (with
    ``leader[r]``, -1 for none, and ``goal[r]``). Then, when ``checking``: ``status[r] =
    DIVERGED`` if its spread is not below ``runaway[r]`` (nothing else is measured then);
    else the running minima ``gaps[r] = (obstacle, agent, wall)`` take the run's smallest
    listed agent-obstacle and agent-wall gaps (``pair_gap`` of the agent-capsule pairs
    ``(pair_agent, pair_capsule)``, a wall where ``is_wall[capsule]``) and agent-agent gap
    (every pair of its agents: what :class:`pmform.sim.proximity.AgentClearance` keeps
    exactly, here by brute force); ``status[r] = GOAL`` if
    :func:`pmform.core.stops.in_goal`, else, while its leader follows a boundary
    (``escaping[r]``), the stall watch begins again (``best = inf``, ``since = t``), else at
    a control ``tick`` for a run with a leader ``STALLED`` if
    :func:`pmform.core.stops.stall_check` (``best``, ``since`` updated).
    """
    runs = leader.shape[0]
    for r in range(runs):
        a = r * n
        error, cx, cy, spread, distance = formation_summary(x[a:a + n], h[a:a + n],
                                                            leader[r], goal[r])
        summary[r, 0], summary[r, 1], summary[r, 2] = error, cx, cy
        summary[r, 3], summary[r, 4] = spread, distance
        if checking and not spread <= runaway[r]:
            status[r] = DIVERGED
            continue
        smallest = gaps[r, 1]
        for i in range(a, a + n):
            for j in range(i + 1, a + n):
                dx = x[i, 0] - x[j, 0]
                dy = x[i, 1] - x[j, 1]
                g = math.sqrt(dx * dx + dy * dy) - radius[i] - radius[j]
                if g < smallest:
                    smallest = g
        gaps[r, 1] = smallest
        if not checking:
            continue
        if _in_goal(error, cx, cy, goal[r, 0], goal[r, 1], tolerance[r],
                    formation_tolerance[r]):
            status[r] = GOAL
        elif escaping[r]:                        # on its way out of a trap
            best[r], since[r] = math.inf, t
        elif leader[r] >= 0 and tick:
            best[r], since[r], stuck = _stall_check(distance, t, best[r], since[r],
                                                    tolerance[r], patience[r])
            if stuck:
                status[r] = STALLED
    for k in range(pair_agent.shape[0]):         # the listed obstacle and wall gaps
        r = pair_agent[k] // n
        column = 2 if is_wall[pair_capsule[k]] else 0
        if status[r] != DIVERGED and pair_gap[k] < gaps[r, column]:
            gaps[r, column] = pair_gap[k]


@njit(cache=True)
def packed_record(step: int, t: float, x: np.ndarray, v: np.ndarray, offset: np.ndarray,
                  n: int, modes: np.ndarray, summary: np.ndarray, gaps: np.ndarray,
                  horizon: np.ndarray, every: np.ndarray, last: np.ndarray,
                  status: np.ndarray, ids: np.ndarray, size: np.ndarray, rec_t: np.ndarray,
                  rec_x: np.ndarray, rec_v: np.ndarray, rec_modes: np.ndarray,
                  rec_error: np.ndarray, rec_gaps: np.ndarray) -> np.ndarray:
    """The record stage of :class:`pmform.sim.loop._Run` (:meth:`_Recorder.append`) for
    every run of a pack at once; returns which runs ended at ``step``.

    Run r ends when ``status[r]`` is not ``RUNNING`` or ``step == last[r]``; it records a
    sample when it ends or ``step % every[r] == 0``: into row ``size[k]`` of the arrays of
    run ``k = ids[r]`` (``rec_x[k, size[k]]``), the time, its positions ``x - offset[r]``
    (its own coordinates), velocities and modes, ``summary[r, 0]`` (the formation error)
    and its running minima ``gaps[r]`` capped at ``horizon[r]``, which then start again
    from inf.
    """
    runs = ids.shape[0]
    ended = np.zeros(runs, np.bool_)
    for r in range(runs):
        ending = status[r] != RUNNING or step == last[r]
        ended[r] = ending
        if not (ending or step % every[r] == 0):
            continue
        k = ids[r]
        row = size[k]
        a = r * n
        rec_t[k, row] = t
        for i in range(n):
            rec_x[k, row, i, 0] = x[a + i, 0] - offset[r, 0]
            rec_x[k, row, i, 1] = x[a + i, 1] - offset[r, 1]
            rec_v[k, row, i, 0] = v[a + i, 0]
            rec_v[k, row, i, 1] = v[a + i, 1]
            rec_modes[k, row, i] = modes[a + i]
        rec_error[k, row] = summary[r, 0]
        for c in range(3):
            rec_gaps[k, c, row] = min(gaps[r, c], horizon[r])
            gaps[r, c] = np.inf
        size[k] = row + 1
    return ended


@njit(cache=True)
def packed_switching(u: np.ndarray, modes: np.ndarray, x: np.ndarray, v: np.ndarray,
                     near: np.ndarray, n: int, leader: np.ndarray, goal: np.ndarray,
                     offsets: np.ndarray, first: np.ndarray, capsule: np.ndarray,
                     starts: np.ndarray, ends: np.ndarray, radii: np.ndarray,
                     agent_radius: np.ndarray, headings: np.ndarray, term: Any,
                     potential: np.ndarray,
                     team_start: np.ndarray, team_other: np.ndarray, team_term: Any,
                     team: np.ndarray, gains: np.ndarray, codes: tuple[int, int, int]) -> None:
    """:func:`switching_inputs` for every run of a pack: run r's rows of ``u`` and
    ``modes``, with its ``leader[r]``, ``goal[r]``, ``potential[r]``, ``team[r]`` and
    ``gains[r]``; the lists ``first`` (of the capsules of every run's obstacles and walls)
    and ``team_start`` are by agent over all rows, ``team_other`` holds each teammate's row
    within its run."""
    for r in range(leader.shape[0]):
        a = r * n
        switching_inputs(u[a:a + n], modes[a:a + n], x[a:a + n], v[a:a + n], near[a:a + n],
                         leader[r], goal[r], offsets[a:a + n], first[a:a + n + 1], capsule,
                         starts, ends, radii, agent_radius[a:a + n], headings, term,
                         potential[r],
                         team_start[a:a + n + 1], team_other, team_term, team[r], gains[r],
                         codes)


@njit(cache=True)
def packed_team_gradient(x: np.ndarray, first: np.ndarray, second: np.ndarray,
                         pair_start: np.ndarray, n: int, agent_radius: np.ndarray,
                         slope: Any, team: np.ndarray) -> np.ndarray:
    """:func:`team_gradient` for every run of a pack: run r's pairs are
    ``first[pair_start[r]:pair_start[r+1]]`` (rows of x, within its rows) with its
    ``team[r]``."""
    grad = np.zeros((x.shape[0], 2))
    for r in range(pair_start.shape[0] - 1):
        lo, hi = pair_start[r], pair_start[r + 1]
        if lo == hi:
            continue
        a = r * n
        grad[a:a + n] = team_gradient(x[a:a + n], first[lo:hi] - a, second[lo:hi] - a,
                                      agent_radius[a:a + n], slope, team[r])
    return grad


@njit(cache=True)
def outside_fences(x: np.ndarray, v: np.ndarray, centers: np.ndarray, n: int, fence: float,
                   reach: float) -> np.ndarray:
    """The runs of a pack (rows ``r*n:(r+1)*n``) with an agent outside its fence, the
    square of half-width ``fence`` about ``centers[r]``, or moving faster than ``reach`` per
    unit time along an axis (or whose state is not finite): ``~((abs(x - c).max(1) <= fence)
    & (abs(v).max(1) <= reach))`` reduced over each run's agents."""
    runs = centers.shape[0]
    out = np.zeros(runs, np.bool_)
    for r in range(runs):
        for i in range(r * n, (r + 1) * n):
            if not (abs(x[i, 0] - centers[r, 0]) <= fence and abs(x[i, 1] - centers[r, 1])
                    <= fence and abs(v[i, 0]) <= reach and abs(v[i, 1]) <= reach):
                out[r] = True
                break
    return out
