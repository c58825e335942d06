"""The touching pairs of a step against the previous step's: contact episodes from arbiter rows.

After every physics step :class:`pmform.sim.world.BatchContactRecorder` reads all of pymunk's
arbiters with one ``pymunk.batch.get_space_arbiters`` call: one row per arbiter Chipmunk
keeps (body ids, contact count, total impulse, normal, contact points). This module, which
imports no pymunk, compares those rows with the pairs touching after the previous step in
one compiled pass (:func:`diff_arbiters`, Numba):

* a pair touching now and not after the previous step has **begun**;
* every touching pair updates its deepest penetration, ``max(depth, -distance)`` over its
  contact points, and its peak impulse, ``max(peak, |total_impulse|)`` (the norm computed
  bit for bit as pymunk's ``Vec2d.length``, :func:`impulse_norm`) — what the recorder's
  ``post_solve`` callback computes;
* a pair touching after the previous step and not now has **ended**.

"Touching" is ``CONTACT_COUNT > 0``: Chipmunk also keeps the arbiters of pairs that separated
during the last ``collision_persistence`` steps (their count reads 0, as it does in a
``separate`` callback) and those of two infinite-mass bodies (count 0).

Bodies are known by ``Body.id`` (a pointer value), mapped to *entity codes* by an
open-addressing hash table: agent ``i`` is code ``i``, obstacle ``j`` is ``n + 2 j`` and wall
``w`` is ``n + 2 w + 1`` (:func:`obstacle_code`, :func:`wall_code`), so the codes stay fixed
when obstacles come and go. An open pair is a *slot*, linked into a short list under its
agent (the smaller index of two agents), so finding a pair walks the few contacts of one
agent. Slots live in preallocated arrays (:class:`OpenPairs`), grown when a step could
outgrow them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_HASH = 0x5851F42D4C957F2D
"""Odd multiplier of the id hash (Knuth's MMIX LCG constant, below 2**63)."""

PEAK_MARGIN = 2.0 ** -40
"""Relative margin under which an impulse norm computed as ``sqrt(x*x + y*y)`` may still be
a new peak once computed as pymunk does (:func:`impulse_norm`)."""

TINY = 1.0e-150
"""Peaks below this are always rechecked (the relative margin does not hold for subnormal
squares)."""

DEPTH_ROSE = 1
"""Flag of :meth:`OpenPairs.update`: the pair's deepest penetration grew."""
PEAK_ROSE = 2
"""Flag of :meth:`OpenPairs.update`: the pair's peak impulse grew."""

# columns of ``cols`` (offsets in the arbiter rows, see OpenPairs.update)
_BODY_A, _BODY_B, _COUNT, _IMPULSE, _NORMAL, _POINT_A1, _POINT_B1, _POINT_A2, _POINT_B2 = (
    range(9))


def obstacle_code(n_agents: int, index: int) -> int:
    """Entity code of obstacle ``index``: ``n_agents + 2 * index``."""
    return n_agents + 2 * index


def wall_code(n_agents: int, index: int) -> int:
    """Entity code of wall ``index``: ``n_agents + 2 * index + 1``."""
    return n_agents + 2 * index + 1


@njit(cache=True)
def impulse_norm(ix: float, iy: float, square: float) -> float:
    """``|(ix, iy)|`` as pymunk's ``Vec2d.length`` computes it in Python,
    ``math.sqrt(ix**2 + iy**2)``, bit for bit; ``square`` must be 2.0.

    Python's ``x**2`` calls the C library's ``pow(|x|, 2.0)``, which differs from ``x * x``
    in the last bit for about one value in a thousand. ``math.pow`` with an exponent known
    only at run time compiles to the same ``pow`` call (a constant 2 would become ``x * x``).
    """
    return math.sqrt(math.pow(abs(ix), square) + math.pow(abs(iy), square))


@njit(cache=True)
def _bucket(key: int, mask: int) -> int:
    """First bucket of ``key`` in a table of ``mask + 1`` buckets (multiplicative hash of the
    id, whose low bits are an allocator's alignment)."""
    h = (key >> 4) * _HASH
    return (h ^ (h >> 29)) & mask


@njit(cache=True)
def build_id_table(ids: np.ndarray, codes: np.ndarray, keys: np.ndarray,
                   values: np.ndarray) -> None:
    """Fill the open-addressing table ``keys -> values`` (linear probing, 0 = empty) with
    ``ids[k] -> codes[k]``; ``len(keys)`` is a power of two larger than ``len(ids)``."""
    keys[:] = 0
    mask = keys.shape[0] - 1
    for k in range(ids.shape[0]):
        b = _bucket(ids[k], mask)
        while keys[b] != 0 and keys[b] != ids[k]:
            b = (b + 1) & mask
        keys[b] = ids[k]
        values[b] = codes[k]


@njit(cache=True)
def codes_of(ids: np.ndarray, keys: np.ndarray, values: np.ndarray,
             out: np.ndarray) -> None:
    """``out[i] = table[ids[i]]`` for every entry of the 1-D or 2-D ``ids``, -1 where the
    table does not hold the id.

    One loop over all ids rather than a lookup function per id: a compiled call that takes
    arrays costs their reference counting, about 20 ns, as much as the lookup."""
    flat, found = ids.reshape(-1), out.reshape(-1)
    mask = keys.shape[0] - 1
    for i in range(flat.shape[0]):
        key = flat[i]
        b = _bucket(key, mask)
        k = keys[b]
        code = -1
        while k != 0:
            if k == key:
                code = values[b]
                break
            b = (b + 1) & mask
            k = keys[b]
        found[i] = code


@njit(cache=True)
def _unlink(s: int, head: np.ndarray, nxt: np.ndarray, owner: np.ndarray,
            stamp: np.ndarray, free: np.ndarray, counters: np.ndarray) -> None:
    """Take slot ``s`` out of its agent's list and give it back to the free stack."""
    a = owner[s]
    if head[a] == s:
        head[a] = nxt[s]
    else:
        p = head[a]
        while nxt[p] != s:
            p = nxt[p]
        nxt[p] = nxt[s]
    stamp[s] = -1
    free[counters[0]] = s
    counters[0] += 1


@njit(cache=True)
def diff_arbiters(ints: np.ndarray, floats: np.ndarray, cols: np.ndarray, n_agents: int,
                  keys: np.ndarray, values: np.ndarray, head: np.ndarray, nxt: np.ndarray,
                  owner: np.ndarray, other: np.ndarray, stamp: np.ndarray,
                  depth: np.ndarray, peak: np.ndarray, free: np.ndarray,
                  counters: np.ndarray, new_rows: np.ndarray, new_xy: np.ndarray,
                  changed: np.ndarray, values_out: np.ndarray, closed: np.ndarray,
                  square: float) -> tuple[int, int, int]:
    """One step's arbiter rows against the open pairs; returns ``(n_new, n_changed,
    n_closed)``, the numbers of filled rows of ``new_rows`` and ``new_xy``, of ``changed``
    and ``values_out``, and of ``closed``.

    For each row with ``count > 0`` whose bodies have codes ``ca``, ``cb`` of an agent and
    an agent, obstacle or wall (the pair ``(a, o)`` is ``(min, max)`` of two agents, else
    ``(agent, other)``):

    * a pair not open: a new slot ``s`` with ``depth = peak = 0``, ``(s, a, o)`` in
      ``new_rows`` and in ``new_xy`` the first contact point on the agent's surface,
      ``POINT_A_1`` if body A is an agent, else ``POINT_B_1``;
    * for each contact point ``i``: ``d = (pb_i - pa_i) · normal``, the
      ``ContactPoint.distance`` of pymunk's contact point set computed in its order, and
      ``depth = max(depth, -d)``;
    * ``peak = max(peak, impulse_norm(ix, iy))``, the norm computed only when the plain
      ``sqrt(ix*ix + iy*iy) >= peak * (1 - PEAK_MARGIN)`` or ``peak < TINY``;
    * ``(s, flags)`` in ``changed`` and ``(peak, depth)`` in ``values_out`` when the depth
      (``DEPTH_ROSE``) or the peak (``PEAK_ROSE``) grew.

    Every open slot not seen in this step is closed: listed in ``closed`` and freed.

    Parameters
    ----------
    ints, floats : (R, ·) arrays
        The rows' integer (int64) and floating-point fields.
    cols : (9,) int array
        Offsets of body A id, body B id, contact count (in ``ints``), total impulse, normal,
        point A 1, point B 1, point A 2, point B 2 (in ``floats``).
    n_agents : int
    keys, values : arrays
        The id table (:func:`build_id_table`).
    head, nxt, owner, other, stamp, depth, peak, free, counters : arrays
        The open pairs: first slot of each agent's list, next slot, agent and other code
        of each slot, the stamp of the last call that saw it (-1: free), its depth and
        peak, the free stack and ``counters = (free-stack size, this call's stamp)``.
    new_rows, new_xy, changed, values_out, closed : arrays
        Outputs, with room for ``R`` rows (``closed``: for every slot).
    square : float
        2.0, the exponent :func:`impulse_norm` needs at run time.
    """
    counters[1] += 1
    now = counters[1]
    n_new = 0
    n_changed = 0
    keep = 1.0 - PEAK_MARGIN
    c_count, c_impulse, c_normal = cols[_COUNT], cols[_IMPULSE], cols[_NORMAL]
    c_a1, c_b1, c_a2, c_b2 = cols[_POINT_A1], cols[_POINT_B1], cols[_POINT_A2], cols[_POINT_B2]
    bodies = np.empty((ints.shape[0], 2), dtype=np.int64)
    for r in range(ints.shape[0]):
        bodies[r, 0], bodies[r, 1] = ints[r, cols[_BODY_A]], ints[r, cols[_BODY_B]]
    codes = np.empty_like(bodies)
    codes_of(bodies, keys, values, codes)
    for r in range(ints.shape[0]):
        count = ints[r, c_count]
        if count <= 0:
            continue
        ca, cb = codes[r, 0], codes[r, 1]
        if ca < 0 or cb < 0 or (ca >= n_agents and cb >= n_agents):
            continue
        if ca < n_agents and cb < n_agents:
            a, o = min(ca, cb), max(ca, cb)
        elif ca < n_agents:
            a, o = ca, cb
        else:
            a, o = cb, ca
        s = head[a]
        while s >= 0 and other[s] != o:
            s = nxt[s]
        flags = 0
        if s < 0:
            counters[0] -= 1
            s = free[counters[0]]
            owner[s], other[s] = a, o
            nxt[s] = head[a]
            head[a] = s
            depth[s] = 0.0
            peak[s] = 0.0
            point = c_a1 if ca < n_agents else c_b1
            new_rows[n_new, 0], new_rows[n_new, 1], new_rows[n_new, 2] = s, a, o
            new_xy[n_new, 0] = floats[r, point]
            new_xy[n_new, 1] = floats[r, point + 1]
            n_new += 1
        stamp[s] = now
        nx, ny = floats[r, c_normal], floats[r, c_normal + 1]
        deepest = depth[s]
        for i in range(min(count, 2)):
            pa = c_a1 if i == 0 else c_a2
            pb = c_b1 if i == 0 else c_b2
            d = ((floats[r, pb] - floats[r, pa]) * nx
                 + (floats[r, pb + 1] - floats[r, pa + 1]) * ny)
            if -d > deepest:
                deepest = -d
                flags |= DEPTH_ROSE
        depth[s] = deepest
        ix, iy = floats[r, c_impulse], floats[r, c_impulse + 1]
        if np.sqrt(ix * ix + iy * iy) >= peak[s] * keep or peak[s] < TINY:
            norm = impulse_norm(ix, iy, square)
            if norm > peak[s]:
                peak[s] = norm
                flags |= PEAK_ROSE
        if flags:
            changed[n_changed, 0], changed[n_changed, 1] = s, flags
            values_out[n_changed, 0], values_out[n_changed, 1] = peak[s], deepest
            n_changed += 1
    n_closed = 0
    for s in range(stamp.shape[0]):
        if stamp[s] >= 0 and stamp[s] != now:
            _unlink(s, head, nxt, owner, stamp, free, counters)
            closed[n_closed] = s
            n_closed += 1
    return n_new, n_changed, n_closed


@njit(cache=True)
def close_entity(code: int, head: np.ndarray, nxt: np.ndarray, owner: np.ndarray,
                 other: np.ndarray, stamp: np.ndarray, free: np.ndarray,
                 counters: np.ndarray, closed: np.ndarray) -> int:
    """Close every open pair with entity ``code`` (an obstacle taken out of the space):
    their slots in ``closed[:n]``, ``n`` returned."""
    n = 0
    for s in range(stamp.shape[0]):
        if stamp[s] >= 0 and other[s] == code:
            _unlink(s, head, nxt, owner, stamp, free, counters)
            closed[n] = s
            n += 1
    return n


def _grown(a: np.ndarray, size: int, fill: float) -> np.ndarray:
    """``a`` extended to ``size`` entries with ``fill``."""
    return np.concatenate([a, np.full(size - len(a), fill, dtype=a.dtype)])


class OpenPairs:
    """The pairs touching after the last step (slots in NumPy arrays) and the id table.

    Parameters
    ----------
    n_agents : int
        Agents are entity codes ``0 .. n_agents - 1``.
    cols : sequence of 9 int
        Column offsets of the arbiter rows, see :func:`diff_arbiters`.

    Attributes
    ----------
    depth, peak : (S,) float arrays
        Deepest penetration and peak impulse of each open slot so far.
    """

    def __init__(self, n_agents: int, cols: np.ndarray) -> None:
        self.n_agents = n_agents
        self.cols = np.asarray(cols, dtype=np.int64)
        self.head = np.full(n_agents, -1, dtype=np.int64)
        self.counters = np.zeros(2, dtype=np.int64)     # free-stack size, step stamp
        self._keys = np.zeros(2, dtype=np.int64)
        self._values = np.zeros(2, dtype=np.int64)
        self._allocate(64)

    def _allocate(self, size: int) -> None:
        """Room for ``size`` slots; the open ones keep their numbers."""
        used = len(getattr(self, "stamp", ()))
        if used:
            free = self.free[:self.counters[0]]
            self.nxt, self.owner, self.other = (_grown(self.nxt, size, -1),
                                                _grown(self.owner, size, 0),
                                                _grown(self.other, size, 0))
            self.depth, self.peak = _grown(self.depth, size, 0.0), _grown(self.peak, size, 0.0)
            self.stamp = _grown(self.stamp, size, -1)
        else:
            free = np.zeros(0, dtype=np.int64)
            self.nxt = np.full(size, -1, dtype=np.int64)
            self.owner = np.zeros(size, dtype=np.int64)
            self.other = np.zeros(size, dtype=np.int64)
            self.depth, self.peak = np.zeros(size), np.zeros(size)
            self.stamp = np.full(size, -1, dtype=np.int64)
        # a stack (room for every slot) popped from its top: the lowest new numbers first
        stack = np.concatenate([free, np.arange(size - 1, used - 1, -1, dtype=np.int64)])
        self.counters[0] = len(stack)
        self.free = _grown(stack, size, -1)
        self._out(max(size, len(getattr(self, "new_rows", ()))))

    def _out(self, rows: int) -> None:
        """Output rows of :func:`diff_arbiters` for up to ``rows`` arbiters."""
        self.new_rows = np.zeros((rows, 3), dtype=np.int64)
        self.new_xy = np.zeros((rows, 2))
        self.changed = np.zeros((rows, 2), dtype=np.int64)
        self.values_out = np.zeros((rows, 2))
        self.closed = np.zeros(len(self.stamp), dtype=np.int64)

    @property
    def size(self) -> int:
        """Number of slots (open or free)."""
        return len(self.stamp)

    def bind(self, ids: np.ndarray, codes: np.ndarray) -> None:
        """Map body ids ``ids`` (int64, nonzero) to entity codes ``codes`` from now on."""
        buckets = 1 << max(4, int(2 * max(len(ids), 1) - 1).bit_length())
        if len(self._keys) != buckets:
            self._keys = np.zeros(buckets, dtype=np.int64)
            self._values = np.zeros(buckets, dtype=np.int64)
        build_id_table(np.asarray(ids, dtype=np.int64), np.asarray(codes, dtype=np.int64),
                       self._keys, self._values)

    def update(self, ints: np.ndarray, floats: np.ndarray) -> tuple[
            np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Compare one step's arbiter rows (``ints`` (R, ·) int64, ``floats`` (R, ·)) with the
        open pairs (:func:`diff_arbiters`).

        Returns
        -------
        new : (k, 3) int array
            ``(slot, a, o)`` of the pairs that began.
        new_xy : (k, 2) array
            Their contact point on the agent's surface.
        changed : (m, 2) int array
            ``(slot, flags)`` of the pairs whose depth (``DEPTH_ROSE``) or peak impulse
            (``PEAK_ROSE``) grew.
        values : (m, 2) array
            ``(peak, depth)`` of the ``changed`` pairs.
        closed : (c,) int array
            Slots of the pairs that ended (free again).
        """
        rows = len(ints)
        open_now = self.size - int(self.counters[0])
        if open_now + rows > self.size:
            self._allocate(max(2 * self.size, open_now + rows))
        if len(self.new_rows) < rows:
            self._out(max(rows, 2 * len(self.new_rows)))
        n_new, n_changed, n_closed = diff_arbiters(
            ints, floats, self.cols, self.n_agents, self._keys, self._values, self.head,
            self.nxt, self.owner, self.other, self.stamp, self.depth, self.peak, self.free,
            self.counters, self.new_rows, self.new_xy, self.changed, self.values_out,
            self.closed, 2.0)
        return (self.new_rows[:n_new], self.new_xy[:n_new], self.changed[:n_changed],
                self.values_out[:n_changed], self.closed[:n_closed])

    def close(self, code: int) -> np.ndarray:
        """Close the open pairs of entity ``code`` now; their slots."""
        n = close_entity(code, self.head, self.nxt, self.owner, self.other, self.stamp,
                         self.free, self.counters, self.closed)
        return self.closed[:n]
