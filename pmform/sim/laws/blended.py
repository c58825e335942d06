"""``control.mode = "blended"``: consensus plus the obstacle potential's force, no switching
(the report's future work: avoidance with second-order dynamics).

Every follower: ``u_i = consensus_i - obstacle_gain·∇U_ob(x_i)``; the leader tracks the
negative gradient of the total potential (eq. 20 + the obstacle potential) at its cruise
speed. ``∇U_ob`` sums the registered kind's pair terms over the neighbour lists in the
compiled :func:`pmform.sim.kernels.potential_gradient`, the same lists and pair functions
the switching scheme's planner uses. With ``control.team_avoidance`` (on by default) every
agent adds the repulsion from its teammates, ``-∇U_team`` (eq. 21 between two agents, with
``potential.team_weight`` and ``team_sigma``, within ``team_range``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import kernels

if TYPE_CHECKING:
    from ..control import FormationController


def inputs(controller: FormationController, x: np.ndarray, v: np.ndarray, near: np.ndarray,
           anyone: bool) -> tuple[np.ndarray, np.ndarray]:
    """The blended law's accelerations and modes (see :class:`pmform.sim.laws.LawInputs`)."""
    c = controller
    p = c.params
    obs = c.obstacles
    first, capsule = c.influence_lists(x, True)
    grad = kernels.potential_gradient(x, first, capsule, obs.starts, obs.ends,
                                      obs.capsule_radii, c.radius, c.slope,
                                      np.array(c.potential.arguments()))
    u = c.consensus(x, v)
    u -= p.obstacle_gain * grad             # the leader's row is replaced below
    if c.leader is not None:               # down the total potential at its cruise speed
        u[c.leader] = kernels.blended_leader(x[c.leader], v[c.leader], c.goal, grad[c.leader],
                                             c.potential.w_a, p.cruise_speed, p.slow_radius,
                                             p.track_gain)
    if len(c.teammates(x)[2]):
        u += c.team_force(x)
    return u, c.modes_from(near)
