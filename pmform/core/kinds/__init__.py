"""Obstacle potential kinds: the registry (``potential.kind``).

An obstacle potential is a function of one agent–obstacle pair: the squared distance ``d2``
from the agent's centre to the obstacle's nearest centre point (the centre of a circle, the
nearest point of a wall's centre line), the agent's radius ``R``, the obstacle's radius (or
a wall's half-thickness) ``r``, and up to three parameters ``a, b, c`` of the kind. Each kind
is a :class:`PotentialKind` in a module of this package (``gaussian.py`` is eq. 21 of the
report, ``classical.py`` eq. 9); a module that defines ``KIND`` here is registered on import
of this package, and :func:`register` adds one from anywhere else (a Python scenario, a
package of one's own). See ``docs/extending.md``.

A kind states its formula once, as plain Python on floats and NumPy arrays alike (NumPy
functions and module constants only: no branches on values, no calls to other Python
functions, so that Numba can compile each function on its own): the NumPy API of
:mod:`pmform.core.potentials` evaluates it over arrays, and :mod:`pmform.sim.kernels`
compiles the very same function as a C callback for the per-step loops. This room may
import NumPy and nothing of pmform above ``pmform.core``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..registry import NumberKey, Registry

__all__ = ["KINDS", "NumberKey", "PotentialKind", "SLOTS", "get", "names", "register"]

#: Most parameters a kind may have: the slots ``a, b, c`` of its functions.
SLOTS = 3


@dataclass(frozen=True)
class PotentialKind:
    """One obstacle potential: ``U = value(d2, R, r, a, b, c)`` per agent–obstacle pair.

    Parameters
    ----------
    name : str
        The value of ``potential.kind`` that selects it.
    summary : str
        One line for ``pmform keys`` and errors (cite the equation or paper).
    value : callable
        ``value(d2, R, r, a, b, c) -> U`` on floats and on broadcasting NumPy arrays,
        written with NumPy functions only (Numba compiles it as written).
    slope : callable
        ``slope(d2, R, r, a, b, c) -> dU/d(d2)``, same rules; the gradient with respect to
        the agent position ``P`` is ``2·slope·(P - q)``, ``q`` the obstacle's nearest
        centre point.
    parameters : tuple of str
        The ``[potential]`` keys (or :class:`pmform.core.potentials.PotentialParams` fields)
        passed as ``a, b, c``, in order; at most three. Missing slots are passed as 0.
    reach : callable
        ``reach(a, b, c, R, r) -> float``: a surface distance ``d - R - r`` beyond which the
        pair's potential is zero or negligible (the neighbour lists use it).
    keys : dict of str to NumberKey
        The kind's own scenario keys, added to ``[potential]``; a key already there (say
        another kind's) is shared.
    """

    name: str
    summary: str
    value: Callable[..., Any]
    slope: Callable[..., Any]
    parameters: tuple[str, ...]
    reach: Callable[[float, float, float, float, float], float]
    keys: dict[str, NumberKey] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.parameters) > SLOTS:
            raise ValueError(f"potential kind {self.name!r}: at most {SLOTS} parameters, "
                             f"got {len(self.parameters)}")


KINDS: Registry[PotentialKind] = Registry("potential.kind")
"""Every registered kind by name, in registration order (the built-in ones first)."""

register = KINDS.register
get = KINDS.get
names = KINDS.names


KINDS.register_package(__name__, __path__, "KIND", PotentialKind, first=("gaussian", "classical"))
