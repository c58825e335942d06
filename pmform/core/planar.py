"""Small helpers for arrays of planar vectors, shape (N, 2), for scripts and analysis.

For (N, 2) arrays NumPy's general machinery (``np.linalg.norm(a, axis=1)``) costs several
times more than the explicit forms below. The simulation's per-step path no longer calls
them (the blended leader's input is :func:`pmform.sim.kernels.blended_leader`, which
states :func:`unit` as written here); ``pmform.planar`` still imports this module.
"""

from __future__ import annotations

import numpy as np


def norm2(a: np.ndarray) -> np.ndarray:
    """Squared length of every row: ``a[:, 0]**2 + a[:, 1]**2``."""
    return a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1]


def norm(a: np.ndarray) -> np.ndarray:
    """Length of every row."""
    return np.sqrt(norm2(a))


def unit(a: np.ndarray) -> np.ndarray:
    """Row-wise unit vectors; zero rows stay zero."""
    length = norm(a)
    return a / np.where(length > 0, length, 1.0)[:, None]
