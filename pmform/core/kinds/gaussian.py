"""The Gaussian obstacle potential of the report, eq. 21 (§III.C).

For an agent of radius ``R`` whose centre is ``d`` from an obstacle's centre of radius ``r``::

    U = w_2 · exp(-(d² - R² - r²) / σ²)

with the exponent clipped to ``[EXP_MIN, EXP_MAX]`` so that potential and gradient stay
finite on deep penetration and the exponential stays off its slow subnormal path far away.
"""

from __future__ import annotations

import math

import numpy as np

from . import NumberKey, PotentialKind

EXP_MAX = 600.0
"""Upper clip of the exponent: ``U < w_2·e^600 ≈ w_2·3.8e260``, finite with its gradient."""

EXP_MIN = -700.0
"""Lower clip of the exponent: ``e^-700 ≈ 1e-304`` is negligible next to any other term, and
it keeps ``exp`` off its subnormal path, 10–100 times slower (far obstacles are common)."""

NEGLIGIBLE_EXPONENT = 30.0
"""Beyond :func:`reach` a pair's term is below ``w_2·e^-30``."""


def value(d2, R, r, w2, sigma, _unused):  # noqa: ANN001, ANN201 - floats or arrays alike
    """eq. 21, ``w_2·exp((R² + r² - d²)/σ²)``, the exponent clipped."""
    return w2 * np.exp(np.minimum(np.maximum((R * R + r * r - d2) / (sigma * sigma), EXP_MIN),
                                  EXP_MAX))


def slope(d2, R, r, w2, sigma, _unused):  # noqa: ANN001, ANN201 - floats or arrays alike
    """``dU/d(d²) = -U/σ²`` (where the exponent is clipped the magnitude saturates and the
    gradient's direction stays exact)."""
    s2 = sigma * sigma
    return -w2 * np.exp(np.minimum(np.maximum((R * R + r * r - d2) / s2, EXP_MIN), EXP_MAX)) / s2


def reach(w2: float, sigma: float, _unused: float, R: float, r: float) -> float:
    """Surface distance beyond which the term is below ``w_2·e^-30``: ``d² > R² + r² + 30σ²``
    (a centre distance, a safe bound on the surface distance)."""
    return math.sqrt(R * R + r * r + NEGLIGIBLE_EXPONENT * sigma * sigma)


KIND = PotentialKind(
    name="gaussian",
    summary="Gaussian eq. 21",
    value=value,
    slope=slope,
    parameters=("w2", "sigma"),
    reach=reach,
    keys={
        "w2": NumberKey(100.0, 0.0, 1e9, "Gaussian weight w_2, eq. 21",
                      expected="a number in [0, 1e9]"),
        "sigma": NumberKey(4.0, 0.0, 1e6, "Gaussian width sigma, eq. 21",
                         expected="a positive distance up to 1e6 m", open_low=True),
    },
)
