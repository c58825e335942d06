"""The control laws a scenario selects with ``control.mode`` (registered in
:data:`pmform.core.laws.LAWS`): one module per law, each an ``inputs`` function of the
shape :class:`LawInputs`.

``switching.py`` is the report's switching scheme (§IV) and ``blended.py`` the blended
second-order law; a new law is one module (here or anywhere) with its function and a
:class:`pmform.core.laws.ControlLaw` registered for it (``docs/extending.md``). A law reads
what it needs from the :class:`pmform.sim.control.FormationController` it is given and may
use its helpers (:meth:`~pmform.sim.control.FormationController.consensus`,
:meth:`~pmform.sim.control.FormationController.influence_lists`,
:meth:`~pmform.sim.control.FormationController.leader_speed`,
:meth:`~pmform.sim.control.FormationController.modes_from`); the controller limits the
acceleration afterwards. May import what :mod:`pmform.sim` may.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from ..control import FormationController


class LawInputs(Protocol):
    """``inputs(controller, x, v, near, anyone) -> (u, modes)``.

    Parameters
    ----------
    controller : FormationController
        The scenario's controller: gains (``params``, with a law's own keys in
        ``params.options``), ``potential``, ``offsets``, ``goal``, ``leader``, ``radius``,
        ``obstacles`` and its neighbour lists.
    x, v : (N, 2) arrays
        Positions and velocities now.
    near : (N,) bool array
        Agents inside the detection radius of an obstacle or wall (§IV).
    anyone : bool
        ``near.any()``.

    Returns
    -------
    u : (N, 2) array
        Accelerations, before the controller's acceleration limit.
    modes : (N,) int8 array
        ``FORMATION``, ``AVOIDING`` or ``LEADER`` per agent (:mod:`pmform.core.modes`).
    """

    def __call__(self, controller: FormationController, x: np.ndarray, v: np.ndarray,
                 near: np.ndarray, anyone: bool) -> tuple[np.ndarray, np.ndarray]: ...
