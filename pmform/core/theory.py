"""Linear theory of the consensus formation law: closed loop, stability conditions, sampling.

References
----------
- *Formation Control and Obstacle Avoidance in Second-Order Multi-agent Systems*: the double
  integrator and the law (eq. 6, with formation offsets eq. 11-14), the digitisation (§III.B).
- W. Yu, G. Chen and M. Cao, "Some necessary and sufficient conditions for second-order
  consensus in multi-agent dynamical systems", *Automatica* 46(6), 1089-1095, 2010.

The model, per axis (the two axes decouple). Every agent is a double integrator
``x' = v, v' = u`` with ``A = [[0, 1], [0, 0]]`` and ``B = [[0], [1]]`` (the report prints
``[[0, 1], [0, 1]]``, a typo), driven by the law of eq. 6 and 14::

    u = -alpha L (x - h) - beta L v.

With the constant offsets ``h`` absorbed into ``e = x - h``, the state ``xi = [e; v]`` (first
all positions, then all velocities) obeys ``xi' = (A ⊗ I - B K ⊗ L) xi`` with ``K = [alpha,
beta]`` (:func:`closed_loop_matrix`). If ``L`` has eigenvalue ``mu``, the closed loop has the
two eigenvalues of the 2x2 block ``A - mu B K = [[0, 1], [-alpha mu, -beta mu]]``
(:func:`modal_matrices`), the roots of ``s^2 + beta mu s + alpha mu``; so everything here works
per Laplacian eigenvalue and costs O(n) once the spectrum is known.

The eigenvalue ``mu = 0`` is the team's common motion (with a leader: the leader's own mode,
driven by its own input), and the formation error is governed by the other eigenvalues, the
*formation eigenvalues* (:func:`formation_eigenvalues`).

A sampled controller (period ``T``, zero-order hold, §III.B) sees the double integrator as
``(Ad, Bd)`` (:func:`discretize`), and the sampled closed loop per eigenvalue is
``Ad - mu Bd K`` (:func:`sampled_modal_matrices`). Three discretisations are compared:

- ``"zoh"``: the exact hold, ``Ad = e^{AT}``, from ``expm`` of the input-augmented matrix;
- ``"euler"``: the report's choice, ``Ad = I + T A``, ``Bd = T B``;
- ``"pymunk"``: what :func:`pmform.sim.loop` does. The controller holds ``u`` for ``m =
  substeps`` physics steps of ``dt = T / m``, and each pymunk step first moves the position
  with the current velocity, then changes the velocity by the force: ``x += dt v; v += dt u``.
  Over one period that gives ``Ad = [[1, T], [0, 1]]`` (exact) and ``Bd = [[T^2 (m-1) /
  (2 m)], [T]]`` instead of the exact ``[[T^2 / 2], [T]]``; for ``m = 1`` it is the Euler map.

Examples
--------
>>> import numpy as np
>>> mu = np.array([1.0 + 1.0j])
>>> round(critical_beta(mu, alpha=1.0), 6)       # sqrt(Im^2 / (Re |mu|^2)) = sqrt(1/2)
0.707107
>>> bool(second_order_consensus(mu, alpha=1.0, beta=0.8))
True
>>> Ad, Bd = discretize(0.1, "pymunk", substeps=2)
>>> Bd.ravel().round(6)
array([0.0025, 0.1   ])
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.linalg import expm
from scipy.optimize import brentq
from scipy.sparse.csgraph import connected_components

from . import graph

A_DOUBLE_INTEGRATOR = np.array([[0.0, 1.0], [0.0, 0.0]])
"""``A`` of one agent's double integrator per axis, state ``[x, v]`` (report §II)."""
B_DOUBLE_INTEGRATOR = np.array([[0.0], [1.0]])
"""``B`` of the double integrator: the input ``u`` is an acceleration."""

DISCRETIZATIONS = ("pymunk", "zoh", "euler")
"""Methods of :func:`discretize`: what the simulation does, the exact hold, the report's."""

STABILITY_TOLERANCE = 1e-12
"""A sampled loop counts as stable when its spectral radius is below ``1 - tolerance``."""

_PERIOD_GROWTH = 1.05
_LONGEST_PERIOD_SEARCH = 1e6


def source_components(adjacency: ArrayLike | sp.sparray | sp.spmatrix) -> list[list[int]]:
    """Groups of agents that hear no one outside their group (§II.A).

    These are the strongly connected components without incoming edge in the condensation of
    the information-flow graph (edge ``j -> i`` when ``A[i, j] > 0``). A directed spanning tree
    exists exactly when there is one such group; its members are the roots. Their number is
    the multiplicity of the Laplacian eigenvalue 0.

    Parameters
    ----------
    adjacency : array_like or scipy.sparse array
        Validated by :func:`pmform.core.graph.as_adjacency`.

    Returns
    -------
    list of list of int
        The groups, each sorted, ordered by their smallest member.

    Examples
    --------
    >>> source_components([[0, 0, 0], [1, 0, 0], [0, 0, 0]])
    [[0], [2]]
    """
    A = sp.csr_array(graph.as_adjacency(adjacency))
    count, component = connected_components(A, directed=True, connection="strong")
    receiver, sender = A.nonzero()
    hears_outside = component[receiver] != component[sender]
    fed = np.bincount(component[receiver[hears_outside]], minlength=count) > 0
    groups = [np.flatnonzero(component == c).tolist() for c in np.flatnonzero(~fed)]
    return sorted(groups)


def formation_eigenvalues(eigenvalues: ArrayLike) -> np.ndarray:
    """The Laplacian eigenvalues that govern the formation error: all but one zero.

    One eigenvalue 0 is the team's common motion (with a leader: the leader's mode, run by its
    own input), which the formation error does not see; every further 0 (no spanning tree) is
    a formation mode that never converges, and is kept.

    Parameters
    ----------
    eigenvalues : array_like
        All eigenvalues of ``L`` (:func:`pmform.core.graph.laplacian_eigenvalues`).

    Returns
    -------
    numpy.ndarray
        Complex array of the ``n - 1`` formation eigenvalues (empty for one agent).
    """
    mu = np.asarray(eigenvalues, dtype=complex).ravel()
    if mu.size == 0:
        return mu
    return np.delete(mu, np.argmin(np.abs(mu)))


def closed_loop_matrix(laplacian: ArrayLike | sp.sparray | sp.spmatrix, alpha: float,
                       beta: float) -> np.ndarray:
    """Continuous closed loop ``A ⊗ I - B K ⊗ L`` of eq. 6 / 14 for ``xi = [x - h; v]``.

    Parameters
    ----------
    laplacian : (n, n) array_like or scipy.sparse array
        ``L = D - A`` of the communication graph.
    alpha, beta : float
        Position and velocity gains, ``K = [alpha, beta]``.

    Returns
    -------
    numpy.ndarray
        ``(2n, 2n)`` matrix ``[[0, I], [-alpha L, -beta L]]``.
    """
    return sampled_closed_loop_matrix(laplacian, alpha, beta, A_DOUBLE_INTEGRATOR,
                                      B_DOUBLE_INTEGRATOR)


def sampled_closed_loop_matrix(laplacian: ArrayLike | sp.sparray | sp.spmatrix, alpha: float,
                               beta: float, Ad: ArrayLike, Bd: ArrayLike) -> np.ndarray:
    """Closed loop ``Ad ⊗ I - Bd K ⊗ L`` of a discretised double integrator (§III.B).

    With ``(Ad, Bd) = (A, B)`` this is the continuous :func:`closed_loop_matrix`; with the
    output of :func:`discretize` it maps the state at one control tick to the next.

    Returns
    -------
    numpy.ndarray
        ``(2n, 2n)`` dense matrix.
    """
    L = laplacian.toarray() if sp.issparse(laplacian) else np.asarray(laplacian, dtype=float)
    gain = np.asarray(Bd, dtype=float).reshape(2, 1) @ np.array([[alpha, beta]])
    return np.kron(Ad, np.eye(len(L))) - np.kron(gain, L)


def modal_matrices(mu: ArrayLike, alpha: float, beta: float) -> np.ndarray:
    """The 2x2 blocks ``A - mu B K = [[0, 1], [-alpha mu, -beta mu]]``, one per eigenvalue.

    Their eigenvalues are the roots of ``s^2 + beta mu s + alpha mu`` and together make up the
    spectrum of :func:`closed_loop_matrix`.

    Returns
    -------
    numpy.ndarray
        ``(k, 2, 2)`` complex array for ``k`` eigenvalues ``mu``.
    """
    return sampled_modal_matrices(mu, alpha, beta, A_DOUBLE_INTEGRATOR, B_DOUBLE_INTEGRATOR)


def sampled_modal_matrices(mu: ArrayLike, alpha: float, beta: float, Ad: ArrayLike,
                           Bd: ArrayLike) -> np.ndarray:
    """The 2x2 blocks ``Ad - mu Bd K`` of the sampled closed loop, one per eigenvalue (§III.B).

    Returns
    -------
    numpy.ndarray
        ``(k, 2, 2)`` complex array; its eigenvalues make up the spectrum of
        :func:`sampled_closed_loop_matrix`.
    """
    mu = np.asarray(mu, dtype=complex).reshape(-1, 1, 1)
    gain = np.asarray(Bd, dtype=float).reshape(2, 1) @ np.array([[alpha, beta]])
    return np.asarray(Ad, dtype=complex) - mu * gain


def closed_loop_poles(mu: ArrayLike, alpha: float, beta: float) -> np.ndarray:
    """Roots of ``s^2 + beta mu s + alpha mu`` for every eigenvalue ``mu``.

    Returns
    -------
    numpy.ndarray
        ``(k, 2)`` complex poles of the continuous closed loop, eq. 6 / 14.
    """
    return np.linalg.eigvals(modal_matrices(mu, alpha, beta)).reshape(-1, 2)


def consensus_bound(mu: ArrayLike) -> np.ndarray:
    """``Im(mu)^2 / (Re(mu) |mu|^2)`` per eigenvalue: the value ``beta^2 / alpha`` must exceed.

    Yu, Chen & Cao (2010): with a directed spanning tree, ``x'' = -alpha L x - beta L x'``
    reaches second-order consensus if and only if ``beta^2 / alpha`` exceeds this for every
    nonzero eigenvalue. It is 0 for a real eigenvalue and ``inf`` when ``Re(mu) <= 0``.

    Derivation: a root of ``s^2 + beta mu s + alpha mu`` reaches the imaginary axis, ``s = i w``,
    only where ``mu = a + i b`` satisfies ``beta a w + alpha b = 0`` and ``-w^2 - beta b w +
    alpha a = 0``; eliminating ``w`` leaves ``beta^2 a |mu|^2 = alpha b^2``. For large ``beta``
    both roots, about ``-beta mu`` and ``-alpha / beta``, are stable, so they are stable exactly
    above that boundary.
    """
    mu = np.asarray(mu, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = mu.imag**2 / (mu.real * np.abs(mu) ** 2)
    return np.where(mu.real > 0, bound, np.inf)


def critical_beta(mu: ArrayLike, alpha: float) -> float:
    """Smallest ``beta`` for the Yu-Chen-Cao condition: ``sqrt(alpha max consensus_bound)``.

    The condition is strict: consensus needs ``beta >`` this value (and ``beta > 0``, so the
    value 0 of undirected or real spectra means "any positive beta"). ``inf`` when no beta
    works (an eigenvalue with ``Re(mu) <= 0``).
    """
    bound = consensus_bound(mu)
    if bound.size == 0:
        return 0.0
    worst = float(bound.max())
    return math.inf if math.isinf(worst) else math.sqrt(alpha * worst)


def second_order_consensus(mu: ArrayLike, alpha: float, beta: float) -> bool:
    """Whether ``alpha > 0`` and ``beta^2 / alpha > consensus_bound(mu)`` for all ``mu``.

    The necessary and sufficient condition of Yu, Chen & Cao (2010) for the formation
    eigenvalues ``mu`` of eq. 6 / 14 in continuous time.
    """
    bound = consensus_bound(mu)
    return alpha > 0 and bool(np.all(beta**2 / alpha > bound))


def discretize(period: float, method: str = "zoh",
               substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Discretise the double integrator for a zero-order hold of period ``T`` (§III.B).

    The hold augments the state with the input, ``[x; v; u]`` with ``u' = 0``, so that
    ``F = [[A, B], [0, 0]]`` and one period maps ``[x; v; u]`` by

    - ``"zoh"``: ``e^{F T}`` (``scipy.linalg.expm``), the exact hold;
    - ``"euler"``: ``I + T F``, the report's ``Ad = I + T A``, ``Bd = T B``;
    - ``"pymunk"``: ``(I + dt F)^m`` with ``dt = T / m``, ``m = substeps``: ``m`` pymunk steps,
      each ``x += dt v`` (position with the current velocity first), then ``v += dt u``.

    Parameters
    ----------
    period : float
        Control period ``T > 0`` (s).
    method : {"zoh", "euler", "pymunk"}
    substeps : int
        Physics steps per control period (``"pymunk"`` only).

    Returns
    -------
    Ad : (2, 2) numpy.ndarray
    Bd : (2, 1) numpy.ndarray

    Examples
    --------
    >>> Ad, Bd = discretize(2.0, "zoh")
    >>> Ad, Bd.ravel()
    (array([[1., 2.],
           [0., 1.]]), array([2., 2.]))
    """
    if method not in DISCRETIZATIONS:
        raise ValueError(f"unknown discretisation {method!r}; expected one of "
                         f"{', '.join(DISCRETIZATIONS)}")
    F = np.zeros((3, 3))
    F[:2, :2], F[:2, 2:] = A_DOUBLE_INTEGRATOR, B_DOUBLE_INTEGRATOR
    if method == "zoh":
        E = expm(period * F)
    elif method == "euler":
        E = np.eye(3) + period * F
    else:
        E = np.linalg.matrix_power(np.eye(3) + (period / substeps) * F, substeps)
    return E[:2, :2], E[:2, 2:]


def spectral_radius(matrices: ArrayLike) -> float:
    """Largest eigenvalue magnitude over a stack of square matrices (0 for an empty stack)."""
    matrices = np.asarray(matrices)
    if matrices.size == 0:
        return 0.0
    return float(np.abs(np.linalg.eigvals(matrices)).max())


def sampled_spectral_radius(mu: ArrayLike, alpha: float, beta: float, period: float, method: str,
                            substeps: int = 1) -> float:
    """Spectral radius of the sampled closed loop over the eigenvalues ``mu`` (§III.B).

    Below 1, the formation error decays by about this factor per control period.
    """
    Ad, Bd = discretize(period, method, substeps)
    return spectral_radius(sampled_modal_matrices(mu, alpha, beta, Ad, Bd))


def largest_stable_period(mu: ArrayLike, alpha: float, beta: float, method: str = "zoh",
                          dt: float | None = None) -> float:
    """Longest control period ``T`` such that every period up to it gives a stable loop.

    The spectral radius of the sampled loop is evaluated on a geometric grid of periods
    (5 % apart) up to the first unstable one; the crossing of 1 between that grid point and
    the one before is then found by bisection (Brent's method on the spectral radius minus 1).

    Parameters
    ----------
    mu : array_like
        Formation eigenvalues.
    alpha, beta : float
    method : {"zoh", "euler", "pymunk"}
        For ``"pymunk"`` the physics step ``dt`` is fixed and the period is ``m dt`` with ``m``
        physics steps of :func:`discretize`; the search runs over whole ``m``.
    dt : float, optional
        Physics step, required for ``"pymunk"``.

    Returns
    -------
    float
        The period (s); ``inf`` without formation eigenvalues; 0 when even the shortest
        period (``dt`` for ``"pymunk"``, a vanishing one otherwise) is unstable.
    """
    mu = np.asarray(mu, dtype=complex).ravel()
    if mu.size == 0:
        return math.inf
    if method == "pymunk":
        if dt is None:
            raise ValueError("method 'pymunk' needs the physics step dt")
        return _largest_stable_substeps(mu, alpha, beta, dt) * dt

    def margin(period: float) -> float:
        return sampled_spectral_radius(mu, alpha, beta, period, method) - (
            1.0 - STABILITY_TOLERANCE)

    def stable(period: float) -> bool:
        return margin(period) < 0

    fastest = float(np.abs(closed_loop_poles(mu, alpha, beta)).max())
    period = 1e-3 / fastest if fastest > 0 else 1e-3
    if not stable(period):
        return 0.0
    while stable(period * _PERIOD_GROWTH):
        period *= _PERIOD_GROWTH
        if period > _LONGEST_PERIOD_SEARCH:
            return math.inf
    longer = period * _PERIOD_GROWTH
    return brentq(margin, period, longer, xtol=1e-12 * longer)


def _largest_stable_substeps(mu: np.ndarray, alpha: float, beta: float, dt: float) -> int | float:
    """Largest ``m`` such that ``1..m`` pymunk steps of ``dt`` per period all give a stable
    loop: a geometric search over ``m``, then bisection over whole numbers."""

    def stable(m: int) -> bool:
        radius = sampled_spectral_radius(mu, alpha, beta, m * dt, "pymunk", m)
        return radius < 1.0 - STABILITY_TOLERANCE

    previous, m = 0, 1
    while stable(m):
        if m * dt > _LONGEST_PERIOD_SEARCH:
            return math.inf
        previous, m = m, max(m + 1, math.ceil(m * _PERIOD_GROWTH))
    while m - previous > 1:
        middle = (m + previous) // 2
        if stable(middle):
            previous = middle
        else:
            m = middle
    return previous


def convergence_rate(poles: ArrayLike) -> float:
    """Decay rate of the slowest mode, ``-max Re(s)`` (1/s); negative means growth.

    ``inf`` for no poles (nothing to converge).
    """
    poles = np.asarray(poles)
    return math.inf if poles.size == 0 else -float(poles.real.max())


def sampled_convergence_rate(radius: float, period: float) -> float:
    """Decay rate ``-ln(rho) / T`` (1/s) of a sampled loop with spectral radius ``rho``."""
    if radius == 0:
        return math.inf
    return -math.log(radius) / period


def settling_time(rate: float, initial_error: float, tolerance: float) -> float:
    """Time for an error decaying as ``e^{-rate t}`` to fall from ``initial_error`` to
    ``tolerance``: ``ln(initial / tolerance) / rate`` (0 when already within it, ``inf`` when
    the rate is not positive)."""
    if initial_error <= tolerance:
        return 0.0
    if rate <= 0:
        return math.inf
    return math.log(initial_error / tolerance) / rate
