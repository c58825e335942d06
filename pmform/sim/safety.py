"""A control-barrier-function safety filter for double-integrator agents.

Every agent ``i`` is a point mass ``p_i' = v_i``, ``v_i' = u_i`` with a disc of radius ``r_i``.
Once per control period the filter replaces the nominal inputs ``u_nom`` (the formation law's
accelerations) by the closest inputs that keep every pair it is given safe: ONE sparse
quadratic programme over all the agents that appear in some constraint,

    minimise    sum_i |u_i - u_nom_i|^2
    subject to  h'' + k1 h' + k0 h >= 0            for every pair (agent-agent, -obstacle, -wall)
                |u_i| <= a_max                      for every agent in the programme.

References
----------
- A. D. Ames, S. Coogan, M. Egerstedt, G. Notomista, K. Sreenath and P. Tabuada, "Control
  barrier functions: theory and applications", *European Control Conference (ECC)*, 2019:
  the safety filter as a QP, and the exponential CBF for relative degree two.
- L. Wang, A. D. Ames and M. Egerstedt, "Safety barrier certificates for collisions-free
  multirobot systems", *IEEE Transactions on Robotics* 33(3), 661-674, 2017: pairwise
  barriers of double-integrator robots, one QP over the team.

The barriers
------------
For a pair the barrier is ``h = |dp|^2 - D^2`` (positive while the discs, grown by
``margin``, are apart), with

- two agents: ``dp = p_i - p_j``, ``dv = v_i - v_j``, ``D = r_i + r_j + margin``;
- an obstacle or a wall, one capsule (:class:`CapsulePairs`): the segment ``A-B`` grown by a
  radius ``R``, moving at a constant velocity ``w`` (zero but for moving obstacles). A wall
  is the segment of its half-thickness (the radius of pymunk's segment), a circular
  obstacle the zero-length case ``A = B = c``. ``dp = p_i - q`` with ``q`` the nearest point
  of the segment (:func:`pmform.core.potentials.segment_offsets`; ``q = c`` for a disc),
  ``dv = v_i - w``, ``D = r_i + R + margin``.

Then ``h' = 2 dp . dv`` and ``h'' = 2 |dv_eff|^2 + 2 dp . (u_i - u_j)`` (``u_j = 0`` for
obstacles and walls), where ``dv_eff = dv`` except for a capsule whose nearest point is
inside its segment: that point slides along it, ``dp`` is the normal offset, and
``dv_eff = (n . dv) n`` is the relative velocity's component across the segment. At an end
point (and always for a disc) the nearest point is fixed on the capsule and
``dv_eff = dv``. The exponential CBF condition
``h'' + k1 h' + k0 h >= 0`` (Ames et al. 2019) is linear in the inputs,

    2 dp . u_i - 2 dp . u_j  >=  -(2 |dv_eff|^2 + k1 h' + k0 h),

one row of ``A @ u.ravel() >= b`` (:func:`barrier_constraints`). With the roots ``-s1, -s2``
of ``s^2 + k1 s + k0`` real and negative, the condition keeps ``h >= 0`` for all time if it
holds at all times and ``h' + s1 h >= 0`` at the start (the two first-order barriers
``h`` and ``h' + s1 h`` nested); a pair that starts closing faster than that is not covered
(:func:`pmform.core.barriers.entry_gap` gives the gap from which a closing speed is covered,
and the controller widens the range of the pairs it gives the filter to it).
The filter holds under the controller's zero-order hold only approximately: the condition is
imposed at the sampling instants, and :func:`gains_suit_period` says when the period is short
enough for the sampled barrier to decay without crossing zero.

The programme
-------------
Only the agents that appear in some constraint enter the QP. Every other agent has no
constraint but its acceleration limit, and the nearest point of the disc ``|u| <= a_max`` to
``u_nom_i`` is ``u_nom_i`` scaled down to the disc: so they keep ``u_nom`` clipped to
``a_max``, which is exactly their part of the QP's solution. Before solving, the filter tries
the clipped nominal inputs: when they satisfy every barrier row, they are the solution
(distance zero from the problem without barriers) and no solver runs. In the QP each barrier
row is divided by its norm (the same constraint, better scaled), and a row with ``dp = 0``
(two centres on top of each other) is infeasible when it asks for anything (``b > 0``).

The matrices are assembled with :mod:`scipy.sparse` from vectorised NumPy (no Python loop
over pairs or agents). With Clarabel (the default) the acceleration limit is exact: one
second-order cone ``(a_max, u_i)`` per agent in the QP (none when ``a_max`` is infinite).
With OSQP (``solver="osqp"``), which takes only linear constraints, the disc is replaced by
the regular polygon of ``polygon_sides`` sides inscribed in it (``c_k . u <= a_max cos(pi /
K)``), a little more conservative than the true limit (1.9 % at K = 16).

When the solver reports the QP infeasible, or fails, or returns inputs that violate the
constraints by more than :data:`FEASIBILITY_TOLERANCE`, every agent of the QP brakes:
``u_i = -v_i min(brake_gain, a_max / |v_i|)``, i.e. ``-brake_gain v_i`` scaled down to the
acceleration limit. With a finite limit and a fast agent this is full braking
``-a_max v_i / |v_i|``; near standstill it is proportional, so that a held input does not
reverse a slow agent's motion during the period (``brake_gain · T < 1`` keeps the sampled
braking monotone). The outcome says so (``infeasible`` and ``status``). Agents outside the
QP keep their clipped ``u_nom``. The whole QP brakes, not only the infeasible part of it: the
programme is one, and finding which independent group of agents made it infeasible would
take one solve per group.

Why Clarabel (measured)
-----------------------
Both solvers on the same problems: N agents of radius 0.5 m on a jittered grid 1.15 m
apart (gaps of 0.15 m), random velocities (s.d. 0.5 m/s), nominal inputs ``2 (v_goal - v)``
with ``v_goal`` 1 m/s towards the crowd's centre, pairs closer than 2 m (3.8 per agent),
``k0 = 1, k1 = 2``, ``margin = 0.05``, ``a_max = 3``: every case needs the QP. Median over
15 seeds of :func:`filter_inputs` (assembly and solve, a fresh solver setup each call since
the pairs change every period; a shared 2-core machine under load, so +-30 % at N = 1000),
the worst violation over the seeds of the barrier rows (divided by their norms) and of the
true limit ``|u_i| <= a_max``, and the largest distance from Clarabel's inputs, all m/s^2:

=====  ===============  ======  ========  ========  =============  ======
N      solver           ms      barrier   limit     from clarabel  solved
=====  ===============  ======  ========  ========  =============  ======
10     clarabel         1.2     -4e-14    -3e-14    0              15/15
10     osqp, eps 1e-6   2.1     8e-16     0         0.17           15/15
100    clarabel         4.6     7e-14     1e-8      0              15/15
100    osqp, eps 1e-6   9.7     8e-16     4e-16     0.20           15/15
100    osqp, eps 1e-3   5.1     (braked)  4e-16     4.1            10/15
1000   clarabel         85-150  -1e-14    4e-9      0              15/15
1000   osqp, eps 1e-6   140-280 1e-15     9e-16     0.28           15/15
1000   osqp, eps 1e-3   54      (braked)  9e-16     4.4            6/15
=====  ===============  ======  ========  ========  =============  ======

(OSQP polished, 16-gon; "eps 1e-3" is OSQP's default tolerance, whose answers violate the
barriers by more than :data:`FEASIBILITY_TOLERANCE` in a third to a half of the cases, so
the filter brakes there. Printed by ``PMFORM_SAFETY_BENCHMARK=1 python -m pytest
tests/test_safety.py -k benchmark -s``.) Clarabel is chosen: it is the faster of the two at
every size once OSQP is asked for answers a filter can trust; it states the acceleration
limit exactly, where OSQP's polygon moves the answer 0.2-0.3 m/s^2 away from the optimum
(the polygon's faces cut up to 1.9 % off the disc and the optimum slides along them).
Clarabel's time grows faster than N: 11 to 18 interior-point iterations at every size, but
about 8 ms each at N = 1000 against 0.25 ms at N = 100, as the sparse factorisation of a 2-D
crowd's KKT system fills in.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ..core.barriers import gains_suit_period  # noqa: F401 - part of this module's API
from ..core.potentials import segment_offsets

SOLVERS = ("clarabel", "osqp", "local")

#: Largest violation (m/s^2, on barrier rows divided by their norm, and relative on the
#: acceleration limit) of a solver's answer still taken as a solution.
FEASIBILITY_TOLERANCE = 1e-5

#: An agent has intervened when ``|u_i - u_nom_i| > INTERVENTION_TOLERANCE * max(1,
#: |u_nom_i|)``.
INTERVENTION_TOLERANCE = 1e-6

#: Clarabel's duality-gap and feasibility tolerances (its defaults, 1e-8, leave the inputs
#: ~1e-5 from the optimum when acceleration cones are active; 1e-10 costs one or two
#: interior-point iterations more).
CLARABEL_TOLERANCE = 1e-10

#: OSQP's absolute and relative tolerances (its defaults, 1e-3, leave visible violations).
OSQP_TOLERANCE = 1e-6


@dataclass(frozen=True)
class BarrierParams:
    """Gains and limits of the safety filter.

    Parameters
    ----------
    k0, k1 : float
        Gains of the exponential CBF ``h'' + k1 h' + k0 h >= 0`` (1/s^2 and 1/s), both
        positive; ``k1^2 >= 4 k0`` gives real roots (no overshoot of the barrier), and
        :func:`gains_suit_period` checks them against the control period. The default is a
        double root at 1/s.
    margin : float
        Extra distance (m) added to the sum of the radii, ``>= 0``.
    accel_limit : float
        Largest acceleration magnitude ``a_max`` of an agent (m/s^2), positive, ``inf`` for
        none.
    brake_gain : float
        Gain ``k_b`` (1/s) of the braking law used when the QP is infeasible,
        ``u = -k_b v`` scaled down to ``accel_limit``; positive and finite.
    solver : {"clarabel", "osqp", "local"}
    polygon_sides : int
        Sides of the polygon inscribed in the disc ``|u| <= a_max`` (OSQP only), ``>= 3``.
    """

    k0: float = 1.0
    k1: float = 2.0
    margin: float = 0.0
    accel_limit: float = math.inf
    brake_gain: float = 10.0
    solver: str = "clarabel"
    polygon_sides: int = 16

    def __post_init__(self) -> None:
        for name in ("k0", "k1", "brake_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {self.margin!r}")
        if not self.accel_limit > 0:
            raise ValueError(f"accel_limit must be positive (inf for none), "
                             f"got {self.accel_limit!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; expected one of "
                             f"{', '.join(SOLVERS)}")
        if self.polygon_sides < 3:
            raise ValueError(f"polygon_sides must be >= 3, got {self.polygon_sides!r}")


class CapsulePairs(NamedTuple):
    """Agent-obstacle and agent-wall pairs, one form for both: agent ``agent[k]`` and the
    capsule ``starts[k]``-``ends[k]`` of radius ``radii[k]`` moving at ``velocities[k]``.

    A circular obstacle is the zero-length capsule at its centre (:meth:`discs`), a wall the
    segment of its half-thickness, pymunk's segment radius, standing still
    (:meth:`segments`).
    """

    agent: np.ndarray        #: (Q,) int
    starts: np.ndarray       #: (Q, 2)
    ends: np.ndarray         #: (Q, 2)
    velocities: np.ndarray   #: (Q, 2)
    radii: np.ndarray        #: (Q,)

    @classmethod
    def empty(cls) -> CapsulePairs:
        """No pairs."""
        return cls(np.empty(0, np.intp), np.empty((0, 2)), np.empty((0, 2)),
                   np.empty((0, 2)), np.empty(0))

    @classmethod
    def discs(cls, agent: ArrayLike, centers: ArrayLike, velocities: ArrayLike,
              radii: ArrayLike) -> CapsulePairs:
        """Agent-obstacle pairs: the discs ``(centers[k], radii[k])`` moving at
        ``velocities[k]`` (zero for a standing obstacle)."""
        centers = np.reshape(np.asarray(centers, dtype=float), (-1, 2))
        return cls(np.asarray(agent), centers, centers, np.asarray(velocities, dtype=float),
                   np.asarray(radii, dtype=float))

    @classmethod
    def segments(cls, agent: ArrayLike, starts: ArrayLike, ends: ArrayLike,
                 radii: ArrayLike) -> CapsulePairs:
        """Agent-wall pairs: the standing segments ``starts[k]``-``ends[k]`` of
        half-thickness ``radii[k]``."""
        starts = np.reshape(np.asarray(starts, dtype=float), (-1, 2))
        return cls(np.asarray(agent), starts, np.asarray(ends, dtype=float),
                   np.zeros_like(starts), np.asarray(radii, dtype=float))

    def __add__(self, other: tuple) -> CapsulePairs:         # type: ignore[override]
        """Both lists of pairs, ``self``'s first."""
        return CapsulePairs(*(np.concatenate([np.reshape(a, (-1, *np.shape(b)[1:])), b])
                              for a, b in zip(self, other, strict=True)))


@dataclass(frozen=True)
class SafetyOutcome:
    """What the filter did in one control period.

    Attributes
    ----------
    u : (N, 2) numpy.ndarray
        The filtered inputs.
    intervened : int
        Agents whose input differs from ``u_nom`` by more than
        ``INTERVENTION_TOLERANCE * max(1, |u_nom_i|)`` (the acceleration limit counts: pass
        a nominal input already limited to count the barriers alone).
    change : float
        ``max_i |u_i - u_nom_i|`` (0 with no agents).
    infeasible : bool
        The QP had no solution (or the solver failed) and the braking law was used.
    smallest_barrier : float
        ``min h`` over all pairs (``inf`` with none); negative when some pair overlaps.
    status : str
        ``"unconstrained"`` (no pairs), ``"nominal"`` (the clipped nominal inputs satisfied
        every barrier), ``"solved"``, ``"infeasible"`` or ``"failed"`` (braking in both).
    solver_seconds : float
        Time spent in the solver (setup and solve), 0 when none ran.
    """

    u: np.ndarray
    intervened: int
    change: float
    infeasible: bool
    smallest_barrier: float
    status: str
    solver_seconds: float = 0.0


def _as_points(a: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {a.shape}")
    return a


def _agent_index(a: ArrayLike, n: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.intp)
    if a.size and (a.min() < 0 or a.max() >= n):
        raise ValueError(f"{name} holds an agent index outside 0..{n - 1}")
    return a


def _pairs(agent_pairs: ArrayLike | None, capsule_pairs: CapsulePairs | None,
           n: int) -> tuple[np.ndarray, CapsulePairs]:
    """The pair inputs as arrays of the documented shapes, checked."""
    pairs = _agent_index(np.empty((0, 2)) if agent_pairs is None else agent_pairs, n,
                         "agent_pairs").reshape(-1, 2)
    if np.any(pairs[:, 0] == pairs[:, 1]):
        raise ValueError("agent_pairs pairs an agent with itself")
    cp = CapsulePairs.empty() if capsule_pairs is None else capsule_pairs
    cp = CapsulePairs(_agent_index(cp.agent, n, "capsule_pairs.agent").reshape(-1),
                      _as_points(np.reshape(cp.starts, (-1, 2)), "capsule starts"),
                      _as_points(np.reshape(cp.ends, (-1, 2)), "capsule ends"),
                      _as_points(np.reshape(cp.velocities, (-1, 2)), "capsule velocities"),
                      np.asarray(cp.radii, dtype=float).reshape(-1))
    return pairs, cp


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def barrier_constraints(
    x: ArrayLike, v: ArrayLike, radius: ArrayLike | float,
    agent_pairs: ArrayLike | None = None, capsule_pairs: CapsulePairs | None = None,
    params: BarrierParams | None = None,
) -> tuple[sp.csr_array, np.ndarray, np.ndarray]:
    """The exponential-CBF rows ``A @ u.ravel() >= b`` of every pair, and the barriers.

    Rows come in the order agent pairs, capsule pairs; row ``k`` reads
    ``2 dp . (u_i - u_j) >= -(2 |dv_eff|^2 + k1 h' + k0 h)`` (see the module's docstring).

    Parameters
    ----------
    x, v : (N, 2) array_like
        Positions and velocities.
    radius : float or (N,) array_like
        Agent radii.
    agent_pairs : (P, 2) int array_like, optional
        Pairs ``(i, j)``, ``i != j`` (by convention ``i < j``).
    capsule_pairs : CapsulePairs, optional
        Agent-obstacle and agent-wall pairs (:meth:`CapsulePairs.discs`,
        :meth:`CapsulePairs.segments`, joined with ``+``).
    params : BarrierParams, optional

    Returns
    -------
    A : (P + Q, 2 N) scipy.sparse.csr_array
        Columns ``2 i`` and ``2 i + 1`` are agent ``i``'s ``u_x`` and ``u_y``.
    b : (P + Q,) numpy.ndarray
    h : (P + Q,) numpy.ndarray
        The barriers ``|dp|^2 - D^2``.

    Examples
    --------
    >>> A, b, h = barrier_constraints([[0.0, 0.0], [3.0, 0.0]], [[1.0, 0.0], [0.0, 0.0]],
    ...                               0.5, [[0, 1]])
    >>> A.toarray().tolist(), b.tolist(), h.tolist()   # dp = (-3, 0), dv = (1, 0): h' = -6
    ([[-6.0, 0.0, 6.0, 0.0]], [2.0], [8.0])
    """
    n = len(_as_points(x, "x"))
    first, second, grad, b, h = barrier_rows(x, v, radius, agent_pairs, capsule_pairs,
                                             params)
    rows, p = len(h), int(np.count_nonzero(second >= 0))
    pair = second >= 0                                  # agent pairs come first
    row_ids = np.concatenate([np.repeat(np.arange(rows), 2), np.repeat(np.arange(p), 2)])
    cols = np.concatenate([(2 * first[:, None] + [0, 1]).ravel(),
                           (2 * second[pair][:, None] + [0, 1]).ravel()])
    data = np.concatenate([grad.ravel(), -grad[pair].ravel()])
    A = sp.csr_array((data, (row_ids, cols)), shape=(rows, 2 * n))
    return A, b, h


def barrier_rows(
    x: ArrayLike, v: ArrayLike, radius: ArrayLike | float,
    agent_pairs: ArrayLike | None = None, capsule_pairs: CapsulePairs | None = None,
    params: BarrierParams | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The barrier condition of every pair as ``grad . (u_first - u_second) >= b``.

    Returns
    -------
    first, second : (R,) int arrays
        The agents of each row; ``second`` is -1 for obstacles and walls (``u_j = 0``).
    grad : (R, 2) array
        ``2 dp``.
    b : (R,) array
        ``-(2 |dv_eff|^2 + k1 h' + k0 h)``.
    h : (R,) array
        The barriers ``|dp|^2 - D^2``.
    """
    params = BarrierParams() if params is None else params
    x, v = _as_points(x, "x"), _as_points(v, "v")
    n = len(x)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    pairs, cp = _pairs(agent_pairs, capsule_pairs, n)
    i, j = pairs[:, 0], pairs[:, 1]

    # one (dp, dv_eff, D) per row: agent pairs, then obstacles and walls (capsules)
    ax, ay = (x[cp.agent] - cp.starts).T
    ex, ey = (cp.ends - cp.starts).T
    cdx, cdy = segment_offsets(ax, ay, ex, ey)
    along, length2 = ax * ex + ay * ey, ex * ex + ey * ey
    inside = (along > 0) & (along < length2)          # nearest point strictly inside
    vc = v[cp.agent] - cp.velocities
    slide = np.divide(_dot(vc, cp.ends - cp.starts), length2, out=np.zeros(len(vc)),
                      where=inside)
    vc_eff = vc - slide[:, None] * (cp.ends - cp.starts)   # the tangent part removed
    dp = np.concatenate([x[i] - x[j], np.stack([cdx, cdy], 1)])
    dv = np.concatenate([v[i] - v[j], vc])
    dv_eff = np.concatenate([dv[:len(pairs)], vc_eff])
    reach = np.concatenate([r[i] + r[j], r[cp.agent] + cp.radii]) + params.margin

    h = _dot(dp, dp) - reach * reach
    h_dot = 2.0 * _dot(dp, dv)
    b = -(2.0 * _dot(dv_eff, dv_eff) + params.k1 * h_dot + params.k0 * h)
    first = np.concatenate([i, cp.agent])
    second = np.concatenate([j, np.full(len(cp.agent), -1, dtype=j.dtype)])
    return first, second, 2.0 * dp, b, h


def limit_inputs(u: np.ndarray, limit: float) -> np.ndarray:
    """Rows of ``u`` scaled down to norm ``limit`` where they exceed it (a new array): the
    nearest point of the disc ``|u| <= limit``."""
    if not math.isfinite(limit):
        return u.copy()
    norms = np.hypot(u[:, 0], u[:, 1])
    return u * np.minimum(1.0, limit / np.maximum(norms, 1e-300))[:, None]


def braking_inputs(v: np.ndarray, params: BarrierParams) -> np.ndarray:
    """The fallback ``u = -v min(brake_gain, accel_limit / |v|)``: ``-brake_gain v`` scaled
    down to the acceleration limit (full braking ``-a_max v / |v|`` when fast)."""
    return limit_inputs(-params.brake_gain * np.asarray(v, dtype=float), params.accel_limit)


def _solve_clarabel(A: sp.csr_array, b: np.ndarray, u_nom: np.ndarray,
                    limit: float) -> tuple[np.ndarray | None, str]:
    """Clarabel: ``min |z - u_nom|^2 / 2`` s.t. ``A z >= b`` and one cone per agent."""
    import clarabel

    m2 = A.shape[1]
    cones = [clarabel.NonnegativeConeT(A.shape[0])]
    G, g = -A, -b                                      # s = g - G z >= 0
    if math.isfinite(limit):
        m = m2 // 2
        # s = (a_max, u_x, u_y) in the second-order cone: rows (0, -1, -1) per agent
        S = sp.csr_array((-np.ones(m2), ((3 * np.arange(m)[:, None] + [1, 2]).ravel(),
                                         np.arange(m2))), shape=(3 * m, m2))
        G = sp.vstack([G, S])
        g = np.concatenate([g, np.tile([limit, 0.0, 0.0], m)])
        cones += [clarabel.SecondOrderConeT(3)] * m
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = CLARABEL_TOLERANCE
    solver = clarabel.DefaultSolver(sp.identity(m2, format="csc"), -u_nom.ravel(),
                                    sp.csc_array(G), g, cones, settings)
    solution = solver.solve()
    status = solution.status
    if status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
        return np.asarray(solution.x).reshape(-1, 2), "solved"
    if status in (clarabel.SolverStatus.PrimalInfeasible,
                  clarabel.SolverStatus.AlmostPrimalInfeasible):
        return None, "infeasible"
    return None, "failed"


def _osqp_csc(M: sp.sparray | sp.spmatrix) -> sp.csc_matrix:
    """``M`` as the CSC matrix with 32-bit indices that OSQP's interface takes."""
    M = sp.csc_matrix(M)
    M.indices, M.indptr = M.indices.astype(np.int32), M.indptr.astype(np.int32)
    return M


def _solve_osqp(A: sp.csr_array, b: np.ndarray, u_nom: np.ndarray, limit: float,
                sides: int) -> tuple[np.ndarray | None, str]:
    """OSQP: the same QP with the disc replaced by its inscribed ``sides``-gon."""
    import osqp

    m2 = A.shape[1]
    G, lower, upper = A, b, np.full(len(b), np.inf)
    if math.isfinite(limit):
        angles = 2.0 * np.pi * np.arange(sides) / sides
        C = sp.kron(sp.identity(m2 // 2), np.column_stack([np.cos(angles), np.sin(angles)]))
        G = sp.vstack([G, C])
        lower = np.concatenate([lower, np.full(C.shape[0], -np.inf)])
        upper = np.concatenate([upper, np.full(C.shape[0], limit * math.cos(math.pi / sides))])
    solver = osqp.OSQP()
    solver.setup(_osqp_csc(sp.identity(m2)), -u_nom.ravel(), _osqp_csc(G), lower, upper,
                 verbose=False, eps_abs=OSQP_TOLERANCE, eps_rel=OSQP_TOLERANCE, polishing=True,
                 max_iter=20000)
    result = solver.solve(raise_error=False)
    status = result.info.status_val
    if status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
        return np.asarray(result.x).reshape(-1, 2), "solved"
    if status in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                  osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
        return None, "infeasible"
    return None, "failed"


def _solve(A: sp.csr_array, b: np.ndarray, u_nom: np.ndarray,
           params: BarrierParams) -> tuple[np.ndarray | None, str]:
    """The QP over the columns of ``A`` (its agents), rows normalised; checked after."""
    norms = np.sqrt(np.asarray(A.multiply(A).sum(axis=1)).ravel())
    zero = norms == 0.0
    if np.any(b[zero] > 0.0):
        return None, "infeasible"                     # dp = 0: 0 >= b > 0
    keep = np.flatnonzero(~zero)
    scale = sp.diags_array(1.0 / norms[keep])
    An, bn = sp.csr_array(scale @ A[keep]), b[keep] / norms[keep]
    if params.solver == "clarabel":
        z, status = _solve_clarabel(An, bn, u_nom, params.accel_limit)
    else:
        z, status = _solve_osqp(An, bn, u_nom, params.accel_limit, params.polygon_sides)
    if z is None:
        return None, status
    violation = np.max(bn - An @ z.ravel(), initial=0.0)
    excess = np.max(np.hypot(z[:, 0], z[:, 1]) / params.accel_limit - 1.0, initial=0.0)
    if not (np.all(np.isfinite(z)) and violation <= FEASIBILITY_TOLERANCE
            and excess <= FEASIBILITY_TOLERANCE):
        return None, "failed"
    return z, "solved"


def filter_inputs(
    u_nominal: ArrayLike, x: ArrayLike, v: ArrayLike, radius: ArrayLike | float,
    agent_pairs: ArrayLike | None = None, capsule_pairs: CapsulePairs | None = None,
    params: BarrierParams | None = None,
) -> SafetyOutcome:
    """The inputs nearest to ``u_nominal`` that satisfy every barrier and the limit.

    One QP over the agents that appear in some pair (see the module's docstring); the
    others keep ``u_nominal`` clipped to ``accel_limit``. When the QP is infeasible or the
    solver fails, the agents of the QP brake (:func:`braking_inputs`).

    Parameters
    ----------
    u_nominal : (N, 2) array_like
        Nominal accelerations.
    x, v, radius, agent_pairs, capsule_pairs, params
        As :func:`barrier_constraints`.

    Returns
    -------
    SafetyOutcome

    Examples
    --------
    >>> out = filter_inputs([[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [1.2, 0.0]],
    ...                     [[0.0, 0.0], [0.0, 0.0]], 0.5, [[0, 1]])
    >>> out.status, out.intervened, out.u.round(6).tolist()   # 2.4 (u_j - u_i)_x >= -0.44
    ('solved', 2, [[0.591667, 0.0], [0.408333, 0.0]])
    """
    params = BarrierParams() if params is None else params
    u_nom = _as_points(u_nominal, "u_nominal")
    x, v = _as_points(x, "x"), _as_points(v, "v")
    if not (len(u_nom) == len(x) == len(v)):
        raise ValueError(f"u_nominal, x and v must have the same length, got {len(u_nom)}, "
                         f"{len(x)} and {len(v)}")
    if params.solver == "local":
        return _local_filter(u_nom, x, v, radius, agent_pairs, capsule_pairs, params)
    A, b, h = barrier_constraints(x, v, radius, agent_pairs, capsule_pairs, params)
    pairs, cp = _pairs(agent_pairs, capsule_pairs, len(x))
    u = limit_inputs(u_nom, params.accel_limit)
    status, seconds = "unconstrained", 0.0
    if len(b):
        status = "nominal"
        if np.any(A @ u.ravel() < b):
            agents = np.unique(np.concatenate([pairs.ravel(), cp.agent]))
            columns = (2 * agents[:, None] + [0, 1]).ravel()
            start = time.perf_counter()
            z, status = _solve(sp.csr_array(A[:, columns]), b, u_nom[agents], params)
            seconds = time.perf_counter() - start
            u[agents] = braking_inputs(v[agents], params) if z is None else z
    diff = np.hypot(*(u - u_nom).T)
    tolerance = INTERVENTION_TOLERANCE * np.maximum(1.0, np.hypot(*u_nom.T))
    return SafetyOutcome(
        u=u, intervened=int(np.count_nonzero(diff > tolerance)),
        change=float(np.max(diff, initial=0.0)),
        infeasible=status in ("infeasible", "failed"),
        smallest_barrier=float(np.min(h, initial=math.inf)), status=status,
        solver_seconds=seconds)


def local_rows(n: int, first: np.ndarray, second: np.ndarray, grad: np.ndarray,
               b: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each agent's own rows of the decentralised filter (Wang, Ames & Egerstedt 2017).

    Of every agent pair's row ``grad · (u_i - u_j) >= b`` (``second >= 0``) agent ``i``
    takes ``grad · u_i >= b/2`` and agent ``j`` ``-grad · u_j >= b/2``; an obstacle or wall
    row is its agent's whole. A half-plane that holds for every ``|u| <= limit`` cannot be
    active and is dropped (the optimum is the same: far pairs, or pairs moving apart).

    Returns
    -------
    start : (n + 1,) int array
        Agent i's rows are ``start[i]:start[i+1]``: its own rows in row order, then the
        halves it takes as a pair's second agent.
    coef : (M, 2) array
    rhs : (M,) array
    """
    pair = second >= 0
    owner = np.concatenate([first, second[pair]])
    coef = np.concatenate([grad, -grad[pair]])
    rhs = np.concatenate([np.where(pair, 0.5 * b, b), 0.5 * b[pair]])
    if math.isfinite(limit):
        live = rhs > -np.hypot(*coef.T) * limit
        owner, coef, rhs = owner[live], coef[live], rhs[live]
    order = np.argsort(owner, kind="stable")
    start = np.searchsorted(owner[order], np.arange(n + 1))
    return start, coef[order], rhs[order]


def local_inputs(u_nom: np.ndarray, x: np.ndarray, v: np.ndarray, radius: np.ndarray,
                 first: np.ndarray, second: np.ndarray, agent: np.ndarray,
                 capsule: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                 velocities: np.ndarray, radii: np.ndarray,
                 params: BarrierParams) -> tuple[np.ndarray, np.ndarray, float]:
    """``solver = "local"``: the decentralised filter of Wang, Ames & Egerstedt (2017), on
    arrays as the controller holds them (no checks; :func:`filter_inputs` checks).

    Each agent solves its own QP in two variables: its obstacle and wall rows whole, and of
    every agent pair's row ``grad · (u_i - u_j) >= b`` the half ``grad · u_i >= b/2`` (agent
    j takes ``-grad · u_j >= b/2``), so that two agents meeting their halves meet the pair's
    condition (:func:`local_rows`); with the acceleration limit, the 2-D problem is solved
    exactly (:func:`pmform.sim.kernels.planar_qp`). An agent whose problem has no solution
    (halves of teammates on either side that no input meets) takes the input nearest
    ``u_nom`` that meets its obstacle and wall rows whole and its halves each shifted toward
    it by the smallest common ``t`` (m/s², the rows taken per unit normal) that leaves one,
    found by bisection; only when its obstacle and wall rows alone leave none does it brake
    (:func:`braking_inputs`). Each partner of such an agent then takes up what it misses of
    their pair's condition (its half raised by the shortfall) where its own problem still
    has a solution. The others keep their optimum. All of it is one
    compiled call (:func:`pmform.sim.kernels.local_filter`, whose rows and split compute
    what :func:`barrier_rows` and :func:`local_rows` state): O(N + pairs) work, no solver
    library.

    Parameters
    ----------
    u_nom, x, v : (N, 2) float arrays
    radius : (N,) float array
    first, second : (P,) int arrays
        The agent pairs.
    agent, capsule : (Q,) int arrays
        The agent–capsule pairs: agent ``agent[q]`` and row ``capsule[q]`` of ``starts``,
        ``ends``, ``velocities`` and ``radii`` (the capsules of
        :class:`pmform.core.capsules`).
    params : BarrierParams

    Returns
    -------
    u : (N, 2) array
        The filtered inputs; with no pair at all, ``u_nom`` limited (:func:`limit_inputs`).
    feasible : (N,) bool array
        False for the agents whose rows had no common point (shifted, or braking).
    smallest_barrier : float
    """
    from . import kernels

    if not (len(first) or len(agent)):
        return limit_inputs(u_nom, params.accel_limit), np.ones(len(x), dtype=bool), math.inf
    return kernels.local_filter(u_nom, x, v, radius, first, second, agent, capsule, starts,
                                ends, velocities, radii, params.k0, params.k1, params.margin,
                                params.accel_limit, params.brake_gain)


def _local_filter(u_nom: np.ndarray, x: np.ndarray, v: np.ndarray, radius: ArrayLike | float,
                  agent_pairs: ArrayLike | None, capsule_pairs: CapsulePairs | None,
                  params: BarrierParams) -> SafetyOutcome:
    """:func:`filter_inputs` with ``solver = "local"``: :func:`local_inputs` on the checked
    inputs."""
    n = len(x)
    pairs, cp = _pairs(agent_pairs, capsule_pairs, n)
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=float), (n,)))
    u, feasible, smallest = local_inputs(u_nom, x, v, r, pairs[:, 0], pairs[:, 1], cp.agent,
                                         np.arange(len(cp.agent)), cp.starts, cp.ends,
                                         cp.velocities, cp.radii, params)
    infeasible = not feasible.all()
    if not (len(pairs) or len(cp.agent)):
        status = "unconstrained"
    elif infeasible:
        status = "infeasible"
    else:
        status = "nominal" if np.array_equal(u, limit_inputs(u_nom, params.accel_limit)) \
            else "solved"
    diff = np.hypot(*(u - u_nom).T)
    tolerance = INTERVENTION_TOLERANCE * np.maximum(1.0, np.hypot(*u_nom.T))
    return SafetyOutcome(
        u=u, intervened=int(np.count_nonzero(diff > tolerance)),
        change=float(np.max(diff, initial=0.0)), infeasible=infeasible,
        smallest_barrier=smallest, status=status)
