"""The sampled barrier condition of the CBF safety filter (``control.safety = "cbf"``):
whether the gains ``k0, k1`` of ``h'' + k1·h' + k0·h >= 0`` suit the control period, for
``pmform check`` (:mod:`pmform.scenario.stability`) and the filter (:mod:`pmform.sim.safety`,
whose module docstring derives it). Pure maths: imports nothing of pmform.
"""

from __future__ import annotations

import math


def gains_suit_period(k0: float, k1: float, period: float) -> tuple[bool, str]:
    """Whether the control period ``T`` is short enough for the barrier gains.

    Where the filter's constraint is active the barrier obeys ``h'' = -k1 h' - k0 h``; the
    controller samples ``(h, h')`` every ``T`` and holds the input, so over a period ``h`` is
    a double integrator driven by the held ``w = h''``:

        [h; h']_{k+1} = (Ad - Bd K) [h; h']_k,   Ad = [[1, T], [0, 1]],  Bd = [T^2/2; T],

    with ``K = [k0, k1]``: ``Phi = [[1 - k0 T^2/2, T - k1 T^2/2], [-k0 T, 1 - k1 T]]`` (the
    exact hold of the linearised barrier; ``h''`` itself drifts within a period, which this
    ignores). With ``a = k1 T`` and ``c = k0 T^2 / 2``, ``trace Phi = 2 - a - c`` and
    ``det Phi = 1 - a + c``. The sampled barrier decays monotonically, without crossing zero,
    when both eigenvalues are real and in ``(0, 1)``:

    - real continuous roots, ``k1^2 >= 4 k0`` (else the barrier itself overshoots); they make
      the discriminant ``(a + c)^2 - 8 c`` positive too;
    - ``p(1) = 1 - trace + det = k0 T^2 > 0`` always: no eigenvalue reaches 1;
    - ``det Phi > 0`` and ``trace Phi > 0``: none reaches 0. With real roots ``det`` binds
      first, so ``T < T* = 2 / (k1 + sqrt(k1^2 - 2 k0))``.

    In terms of the roots ``-s_max, -s_min`` (``rho = s_min / s_max``),
    ``s_max T* = 2 / (1 + rho + sqrt(1 + rho^2))``, between ``2 - sqrt(2) = 0.586`` (a double
    root) and 1 (``rho -> 0``): ``s_max T < 2 - sqrt(2)`` suffices for any real roots.

    Parameters
    ----------
    k0, k1 : float
        The barrier gains, positive.
    period : float
        Control period ``T > 0`` (s).

    Returns
    -------
    ok : bool
    explanation : str
        One line with the numbers.

    Examples
    --------
    >>> gains_suit_period(1.0, 2.0, 0.05)[0], gains_suit_period(1.0, 2.0, 0.6)[0]
    (True, False)
    >>> gains_suit_period(4.0, 1.0, 0.05)[0]      # complex roots: the barrier overshoots
    False
    """
    for name, value in (("k0", k0), ("k1", k1), ("period", period)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    T = period
    discriminant = k1 * k1 - 4.0 * k0
    if discriminant < 0:
        return False, (f"barrier gains k0={k0:g}, k1={k1:g} give complex roots "
                       f"(k1^2 = {k1 * k1:g} < 4 k0 = {4 * k0:g}): h overshoots and can "
                       f"cross zero; take k1 >= 2 sqrt(k0) = {2 * math.sqrt(k0):.4g}")
    s_max = 0.5 * (k1 + math.sqrt(discriminant))
    a, c = k1 * T, 0.5 * k0 * T * T
    trace, det = 2.0 - a - c, 1.0 - a + c
    root = math.sqrt(max((a + c) ** 2 - 8.0 * c, 0.0))
    z_low, z_high = 0.5 * (trace - root), 0.5 * (trace + root)
    t_star = 2.0 / (k1 + math.sqrt(k1 * k1 - 2.0 * k0))
    ok = det > 0.0 and trace > 0.0
    verdict = "<" if ok else ">="
    return ok, (f"barrier gains k0={k0:g}, k1={k1:g}: fastest root {s_max:.4g}/s, "
                f"s_max*T = {s_max * T:.4g} {verdict} {s_max * t_star:.4g} (T = {T:g} s "
                f"{verdict} {t_star:.4g} s); sampled barrier eigenvalues {z_low:.4g}, "
                f"{z_high:.4g} {'in' if ok else 'not in'} (0, 1)")


def entry_gap(closing_speed: float, contact: float, k0: float, k1: float) -> float:
    """The surface gap from which a pair closing at ``closing_speed`` is inside the set the
    barrier condition keeps.

    With ``h = d^2 - D^2`` (``D = contact``, the distance between centres at which the
    margins touch) and the roots ``-s1, -s2`` of ``s^2 + k1 s + k0`` (``s1`` the slower),
    ``h'' + k1 h' + k0 h >= 0`` keeps ``h >= 0`` from every state with ``h >= 0`` and
    ``h' + s1 h >= 0`` (the nested barriers of the filter's module docstring). A pair at
    centre distance ``d`` closing at ``c`` has ``h' = -2 d c``, so ``h' + s1 h >= 0`` while
    ``s1 (d^2 - D^2) >= 2 d c``, i.e. while ``d >= (c + sqrt(c^2 + s1^2 D^2)) / s1``. A
    pair first constrained farther apart than that, closing no faster than ``c``, is
    covered by the guarantee; the safety filter widens its range to this gap for the
    fastest closing speed present. With complex roots (``k1^2 < 4 k0``, which
    :func:`gains_suit_period` refuses) ``s1`` is taken as their real part ``k1 / 2``.

    Parameters
    ----------
    closing_speed : float
        ``c >= 0`` (m/s).
    contact : float
        ``D > 0`` (m).
    k0, k1 : float
        The barrier gains, positive.

    Returns
    -------
    float
        ``d - D`` (m), 0 for a pair at rest.

    Examples
    --------
    >>> round(entry_gap(0.0, 2.1, 4.0, 4.0), 12)
    0.0
    >>> round(entry_gap(12.0, 2.1, 4.0, 4.0), 3)   # s1 = 2: (12 + sqrt(144 + 17.64)) / 2 - 2.1
    10.256
    """
    s1 = 0.5 * k1 - math.sqrt(max(0.25 * k1 * k1 - k0, 0.0))
    c = max(closing_speed, 0.0)
    return (c + math.sqrt(c * c + (s1 * contact) ** 2)) / s1 - contact
