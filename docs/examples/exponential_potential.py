"""A potential kind in one file: the exponential repulsion of the social force model.

``U = A·exp(-ρ/B)`` of the surface distance ``ρ = d - R - r`` (D. Helbing and P. Molnár,
"Social force model for pedestrian dynamics", Phys. Rev. E 51, 1995, eq. 3 with a circular
potential). Importing this module registers it: ``potential.kind = "exponential"`` with its
keys ``potential.exp_weight`` (A) and ``potential.exp_length`` (B).
"""

import numpy as np

from pmform.core.kinds import NumberKey, PotentialKind, register

CLIP = 600.0
"""Largest exponent, so that potential and gradient stay finite on deep penetration."""


def value(d2, R, r, weight, length, _unused):
    """``A·exp(-ρ/B)``, the exponent clipped at ``CLIP``."""
    return weight * np.exp(np.minimum((R + r - np.sqrt(d2)) / length, CLIP))


def slope(d2, R, r, weight, length, _unused):
    """``dU/d(d²) = -U/B · 1/(2d)``, zero at ``d = 0``."""
    d = np.sqrt(d2)
    u = weight * np.exp(np.minimum((R + r - d) / length, CLIP))
    return -u / length * 0.5 * (d > 0.0) / np.maximum(d, 1e-300)


def reach(weight, length, _unused, R, r):
    """Beyond ``30·B`` the term is below ``A·e^-30``."""
    return 30.0 * length


KIND = register(PotentialKind(
    name="exponential",
    summary="exponential repulsion A exp(-rho/B) (Helbing and Molnar 1995)",
    value=value,
    slope=slope,
    parameters=("exp_weight", "exp_length"),
    reach=reach,
    keys={
        "exp_weight": NumberKey(300.0, 0.0, 1e9, "exponential kind: weight A"),
        "exp_length": NumberKey(4.0, 0.0, 1e6, "exponential kind: length B (m)",
                                open_low=True),
    },
), replace=True)
