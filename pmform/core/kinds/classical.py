"""The classical repulsive potential, eq. 9 of the report (§II.B), kept for comparison.

With ``ρ = max(d - R - r, ρ_floor)`` the distance between the two surfaces (floored so the
repulsion stays finite on contact)::

    U = ½·η·(1/ρ - 1/ρ₀)²   if ρ < ρ₀, else 0
"""

from __future__ import annotations

import numpy as np

from . import NumberKey, PotentialKind


def value(d2, R, r, eta, rho0, rho_floor):  # noqa: ANN001, ANN201 - floats or arrays alike
    """eq. 9, ``½·η·f²`` with the factor ``f = (1/ρ - 1/ρ₀)⁺`` (clipping at zero switches
    the repulsion off beyond ``ρ₀``)."""
    f = np.maximum(1.0 / np.maximum(np.sqrt(d2) - R - r, rho_floor) - 1.0 / rho0, 0.0)
    return 0.5 * eta * f * f


def slope(d2, R, r, eta, rho0, rho_floor):  # noqa: ANN001, ANN201 - floats or arrays alike
    """``dU/d(d²) = dU/dρ · 1/(2d)`` with ``dU/dρ = -η·f·(f + 1/ρ₀)²``, ``f`` the factor
    (``f + 1/ρ₀ = 1/ρ`` where ``f > 0``; bounded by the floor); zero where ``d = 0``."""
    d = np.sqrt(d2)
    f = np.maximum(1.0 / np.maximum(d - R - r, rho_floor) - 1.0 / rho0, 0.0)
    inv_rho = f + 1.0 / rho0
    half_inverse = 0.5 * (d > 0.0) / np.maximum(d, 1e-300)     # 1/(2d), and 0 at d = 0
    return -eta * f * inv_rho * inv_rho * half_inverse


def reach(eta: float, rho0: float, rho_floor: float, R: float, r: float) -> float:
    """eq. 9 is exactly zero beyond ``ρ₀``."""
    return float(rho0)


KIND = PotentialKind(
    name="classical",
    summary="classical eq. 9",
    value=value,
    slope=slope,
    parameters=("eta", "rho0", "rho_floor"),
    reach=reach,
    keys={
        "eta": NumberKey(50.0, 0.0, 1e9, "classical gain eta, eq. 9",
                       expected="a number in [0, 1e9]"),
        "rho0": NumberKey(8.0, 0.0, 1e6, "classical influence distance rho_0, eq. 9",
                        expected="a positive distance up to 1e6 m", open_low=True),
    },
)
