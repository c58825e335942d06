"""``control.safety``: filters of every law's inputs, applied after the mode's law.

``"none"`` passes the inputs on. ``"cbf"`` is the control-barrier-function filter of
:mod:`pmform.sim.safety` (Ames et al. 2019; Wang, Ames & Egerstedt 2017): once per control
period, every agent–agent pair, agent–obstacle pair (a moving obstacle with its velocity)
and agent–wall pair whose surfaces are closer than the filter's range (``control.cbf_range``,
wider when agents move fast: :func:`filter_reach`) gets the barrier
``h = d² - (r_i + r_j + cbf_margin)²`` with ``h'' + cbf_k1·h' + cbf_k0·h >= 0``, and the
inputs are the closest to the law's that meet them all, with ``control.accel_limit`` inside
the problem. The pairs come from Verlet lists (agents: :class:`pmform.sim.proximity.AgentPairs`;
obstacles and walls: the lists the laws and the clearance use), so the problem grows with
the close pairs, not with N². Each period's outcome is added to the controller's
:class:`SafetyRecord`, which the run's metrics report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...core.barriers import entry_gap
from .. import kernels
from ..control import limit_acceleration
from ..safety import BarrierParams, CapsulePairs, filter_inputs, local_inputs

if TYPE_CHECKING:
    from ..control import FormationController


@dataclass
class SafetyRecord:
    """What a safety filter did over a run.

    Attributes
    ----------
    periods : int
        Control periods filtered.
    interventions : int
        Periods in which the filter changed some agent's input (beyond the acceleration
        limit's own scaling).
    agent_interventions : int
        Agent-periods whose input was changed.
    largest_change : float
        Largest change of a component of any agent's input (m/s²), the acceleration
        limit's own scaling aside.
    infeasible : int
        Periods in which the barrier problem had no solution and the agents braked.
    smallest_barrier : float
        Smallest barrier value ``h`` seen (m²; negative means a pair was inside its margin).
    """

    periods: int = 0
    interventions: int = 0
    agent_interventions: int = 0
    largest_change: float = 0.0
    infeasible: int = 0
    smallest_barrier: float = math.inf

    def metrics(self) -> dict[str, float | int]:
        """The record as ``metrics.json`` entries (``safety_*``)."""
        return {"safety_periods": self.periods, "safety_interventions": self.interventions,
                "safety_agent_interventions": self.agent_interventions,
                "safety_largest_change": self.largest_change,
                "safety_infeasible_periods": self.infeasible,
                "safety_smallest_barrier": self.smallest_barrier}


def unfiltered(controller: FormationController, x: np.ndarray, v: np.ndarray,
               u: np.ndarray) -> np.ndarray:
    """``control.safety = "none"``: the law's inputs."""
    return u


def barrier_filter(controller: FormationController, x: np.ndarray, v: np.ndarray,
                   u: np.ndarray) -> np.ndarray:
    """``control.safety = "cbf"``: the closest inputs to ``u`` that keep every close pair's
    barrier condition, and the acceleration limit (:func:`pmform.sim.safety.filter_inputs`)."""
    c = controller
    p = c.params
    obs = c.obstacles
    team_reach, obstacle_reach = filter_reach(c, v)
    first, second, finite = c.agent_pairs(x, team_reach)
    if not finite:
        return u
    agent, capsule = c.obstacle_pairs(x, obstacle_reach)
    limited = limit_acceleration(u, p.accel_limit)      # the filter's own changes counted
    if c.barrier.solver == "local":
        safe, feasible, smallest = local_inputs(
            limited, x, v, c.radius, first, second, agent, capsule, obs.starts, obs.ends,
            obs.capsule_velocities, obs.capsule_radii, c.barrier)
        infeasible = not feasible.all()
    else:
        capsules = CapsulePairs(agent, obs.starts[capsule], obs.ends[capsule],
                                obs.capsule_velocities[capsule], obs.capsule_radii[capsule])
        outcome = filter_inputs(limited, x, v, c.radius, np.stack([first, second], axis=1),
                                capsules, c.barrier)
        safe, infeasible, smallest = outcome.u, outcome.infeasible, outcome.smallest_barrier
    record = c.safety_record
    record.periods += 1
    changed, largest = kernels.input_changes(safe, limited, 1e-9)
    record.interventions += changed > 0
    record.agent_interventions += changed
    record.largest_change = max(record.largest_change, largest)
    record.infeasible += bool(infeasible)
    record.smallest_barrier = min(record.smallest_barrier, float(smallest))
    return safe


def filter_reach(controller: FormationController, v: np.ndarray) -> tuple[float, float]:
    """The surface gaps within which agent pairs and agent–capsule pairs get barriers now:
    ``control.cbf_range``, or wider where a pair closing at the fastest speed present
    (twice the fastest agent's speed for two agents; the fastest agent's plus the fastest
    obstacle's for an obstacle) would already be past :func:`pmform.core.barriers.entry_gap`
    at that range, so that every pair is first constrained from a state the barrier
    condition keeps (up to the sampling). The range grows with the speeds without bound, and
    with it the pairs the filter constrains."""
    c = controller
    p, obs = c.params, c.obstacles
    speed = kernels.fastest_speed(v)
    if not math.isfinite(speed):        # a state gone wrong: the run's checks stop it
        return p.cbf_range, p.cbf_range
    smallest = float(c.radius.min(initial=math.inf))
    team = entry_gap(2.0 * speed, 2.0 * smallest + p.cbf_margin, p.cbf_k0, p.cbf_k1)
    obstacle_speed = kernels.fastest_speed(obs.capsule_velocities)
    contact = smallest + float(obs.capsule_radii.min(initial=0.0)) + p.cbf_margin
    obstacle = entry_gap(speed + obstacle_speed, contact, p.cbf_k0, p.cbf_k1)
    return max(p.cbf_range, team), max(p.cbf_range, obstacle)


def barrier_params(controller: FormationController) -> BarrierParams:
    """The :class:`pmform.sim.safety.BarrierParams` of the controller's gains."""
    p = controller.params
    return BarrierParams(k0=p.cbf_k0, k1=p.cbf_k1, margin=p.cbf_margin,
                         accel_limit=p.accel_limit, solver=p.cbf_solver)
