"""``control.mode = "paper"``: the report's switching scheme (§IV).

Consensus (eq. 6, 14) for the followers in the clear; the sampled-heading planner (eq. 19)
toward the formation slot for the agents inside the detection radius; the cruise toward the
goal for the clear leader. All but consensus run in the compiled
:func:`pmform.sim.kernels.switching_inputs`, which computes what
:func:`pmform.core.switching.switching_scheme` states.

Teammates (``control.team_avoidance``, on by default; an addition to the report): an
avoiding agent's planner counts the agents within ``potential.team_range`` as obstacles of
their own radius where they are now (eq. 21 with ``team_weight`` and ``team_sigma``), and
the agents that are not avoiding (forming up, holding the formation, the cruising leader) add
the repulsion ``-∇U_team`` to their input, so that consensus does not drive two agents
through each other while the formation forms. A pair of agents closer than the detection
radius that would touch within ``control.team_horizon`` at its closing speed counts as
detected too: both agents plan, with each other among the planner's obstacles and at most
``max_speed``, instead of consensus driving one at the other (a follower that comes out of
avoidance far behind its slot catches up at up to three times ``max_speed``, straight
through a teammate still avoiding)
(:meth:`pmform.sim.control.FormationController.with_closing_teammates`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ...core import potentials
from ...core.modes import AVOIDING, FORMATION, LEADER
from .. import kernels

if TYPE_CHECKING:
    from ..control import FormationController


def inputs(controller: FormationController, x: np.ndarray, v: np.ndarray, near: np.ndarray,
           anyone: bool) -> tuple[np.ndarray, np.ndarray]:
    """The switching scheme's accelerations and modes (see :class:`pmform.sim.laws.LawInputs`)."""
    c = controller
    u = c.consensus(x, v)
    near, closing = c.with_closing_teammates(x, v, near)
    first, capsule = c.influence_lists(x, anyone or closing)
    obs, pot = c.obstacles, c.potential
    team_start, team_other, pair_first, _ = c.teammates(x)
    u, modes = kernels.switching_inputs(
        u, np.empty(len(x), dtype=np.int8), x, v, near,
        -1 if c.leader is None else c.leader, c.goal, c.offsets, first, capsule, obs.starts,
        obs.ends, obs.capsule_radii, c.radius, potentials.heading_directions(pot.headings),
        c.term, np.array([pot.step, pot.w_a, *pot.arguments()]), team_start, team_other,
        c.team_term, c.team_arguments, c.gains, (FORMATION, AVOIDING, LEADER))
    if len(pair_first):
        clear = modes != AVOIDING
        u[clear] += c.team_force(x)[clear]
    return u, modes
