"""Control laws: second-order consensus with formation offsets, the leader's input, and the
report's switching obstacle-avoidance scheme, as pure functions of ``(x, v, t)``.

Reference: *Formation Control and Obstacle Avoidance in Second-Order Multi-agent Systems*
(the report). The laws, with its typos corrected (see ``docs/theory.md``):

* consensus with formation offsets h (eq. 6, 11-14), per axis::

      u = -alpha * L @ (x - h) - beta * L @ v

* velocity tracking of a desired velocity (how a planned heading becomes a force)::

      u = k_v * (v_desired - v)

* paper mode (§IV): every control tick, an agent whose surface distance to some obstacle is
  below the detection radius runs the sampled-heading planner (eq. 19) toward its formation
  slot (the target itself for the leader, or when there is no leader) and tracks the chosen
  heading; the other followers run consensus; the leader heads straight for the target at
  the cruise speed when clear, slowing down linearly inside ``slow_radius``.
* blended mode (the report's future work, avoidance with second-order dynamics): consensus
  plus the negative gradient of the obstacle potential for every follower, and for the leader
  velocity tracking along the negative gradient of the total potential (eq. 20 + 21); no
  switching.

Obstacles are circles (standing or moving) and walls (segments, whose potential is measured
from their nearest point), both capsules (a segment grown by a radius; a circle is the
zero-length case) on one neighbour list; both count for detection, the planner and the
blended force. The controller reads them from a shared
:class:`pmform.sim.proximity.Obstacles`, kept current by the simulation loop, and
:meth:`FormationController.update` takes the changes an event makes (formation, target,
gains).

Accelerations are limited in magnitude per agent (``accel_limit``). Nothing here knows about
pymunk: the world turns ``u`` into ``force = mass * u``.

The mode's law is a registered :class:`pmform.core.laws.ControlLaw` whose ``inputs``
function lives in :mod:`pmform.sim.laws` (``switching.py``, ``blended.py``) or in a user's
module; the controller holds what every law shares (gains, formation, neighbour lists, the
compiled pair functions of the potential kind) and limits the acceleration. The laws run
at every control tick, so the sparse consensus product, the planner, the tracking, the
cruise and the potential's gradient run as compiled loops (:mod:`pmform.sim.kernels`), which
compute what :func:`consensus`, :func:`pmform.core.switching.switching_scheme` and
:mod:`pmform.core.potentials` state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse
from numpy.typing import ArrayLike

from ..core import graph, potentials
from ..core.laws import FILTERS, LAWS
from ..core.modes import AVOIDING, FORMATION, LEADER
from . import kernels
from .escape import BoundaryEscape, EscapeParams
from .proximity import GROWTH, AgentPairs, ObstacleNeighbours, Obstacles

if TYPE_CHECKING:
    from ..scenario import Scenario
    from .laws.safety import SafetyRecord


def consensus(laplacian: np.ndarray | scipy.sparse.sparray | scipy.sparse.spmatrix,
              x: np.ndarray, v: np.ndarray, h: np.ndarray, alpha: float,
              beta: float) -> np.ndarray:
    """Second-order consensus with formation offsets, eq. 6 and 14.

    Parameters
    ----------
    laplacian : (N, N) array or sparse array
        L = D - A of the communication graph.
    x, v, h : (N, 2) arrays
        Positions, velocities and formation offsets.
    alpha, beta : float
        Position and velocity gains.

    Returns
    -------
    (N, 2) array
        ``-alpha L (x - h) - beta L v``. A row of zeros in L (a leader) gives zero.

    Notes
    -----
    A sparse L goes through the compiled :func:`pmform.sim.kernels.laplacian_feedback`, which
    makes the product in one pass over its rows.
    """
    if scipy.sparse.issparse(laplacian):
        lap = laplacian if isinstance(laplacian, scipy.sparse.csr_array) else laplacian.tocsr()
        return kernels.laplacian_feedback(lap.indptr, lap.indices, lap.data, x, v, h, alpha,
                                          beta)
    return -(laplacian @ (alpha * (x - h) + beta * v))


SMALL_TEAM = 64
"""Teams up to this size find their closing pairs by trying every pair in one compiled call
(:meth:`FormationController.with_closing_teammates`), larger ones through a neighbour list."""


def limit_acceleration(u: np.ndarray, limit: float) -> np.ndarray:
    """Scale every row of ``u`` whose norm exceeds ``limit`` down to ``limit``."""
    if not math.isfinite(limit):
        return u
    return kernels.limited_rows(u, limit)


@dataclass(frozen=True)
class ControlParams:
    """Gains of the control laws: the ``[control]`` section of a resolved scenario (its
    defaults and meanings are in :data:`pmform.scenario.SCHEMA`); the keys a registered law
    brings (:class:`pmform.core.laws.ControlLaw`) are in ``options``."""

    mode: str
    alpha: float
    beta: float
    detection_radius: float
    cruise_speed: float
    max_speed: float
    track_gain: float
    slow_radius: float
    accel_limit: float
    obstacle_gain: float
    team_avoidance: bool = False
    team_horizon: float = 0.0
    escape: str = "auto"
    escape_time: float = 5.0
    escape_progress: float = 1.0
    escape_limit: float = 120.0
    safety: str = "none"
    cbf_k0: float = 4.0
    cbf_k1: float = 4.0
    cbf_margin: float = 0.1
    cbf_range: float = 6.0
    cbf_solver: str = "local"
    options: dict[str, Any] = field(default_factory=dict)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, f.name) for f in fields(self)[:-1]))

    @property
    def escapes(self) -> bool:
        """Whether trapped agents follow a boundary out (:mod:`pmform.sim.escape`):
        ``escape = "boundary"``, or ``"auto"`` with team avoidance on."""
        return self.escape == "boundary" or (self.escape == "auto" and self.team_avoidance)

    @classmethod
    def from_table(cls, table: dict) -> ControlParams:
        """The gains of a resolved ``[control]`` table: its fields, the rest in ``options``."""
        names = {f.name for f in fields(cls)} - {"options"}
        return cls(**{k: v for k, v in table.items() if k in names},
                   options={k: v for k, v in table.items() if k not in names})


class FormationController:
    """The controller of a scenario: ``controller(x, v, t) -> (u, modes)``.

    Parameters
    ----------
    adjacency : (N, N) array or sparse array
        ``A[i, j] > 0`` when agent i receives from agent j.
    offsets : (N, 2) array
        Formation offsets h (relative to the leader's slot when there is a leader).
    leader : int or None
    goal : (2,) array
    radius : (N,) array
        Agent radii.
    obstacles : pmform.sim.proximity.Obstacles
        The obstacles and walls, shared with the simulation loop, which keeps them current.
    params : ControlParams
    potential : potentials.PotentialParams
    neighbours : pmform.sim.proximity.ObstacleNeighbours, optional
        A neighbour list over ``obstacles`` to share between detection and the planner, so
        the distances of a state are computed once: used for detection while its horizon
        covers the detection radius, and for the planner while it covers the potential's
        reach (see :func:`neighbour_horizon`); otherwise the controller keeps lists of its
        own.
    """

    def __init__(self, adjacency: ArrayLike | scipy.sparse.sparray | scipy.sparse.spmatrix,
                 offsets: ArrayLike, leader: int | None, goal: ArrayLike, radius: ArrayLike,
                 obstacles: Obstacles, params: ControlParams,
                 potential: potentials.PotentialParams,
                 neighbours: ObstacleNeighbours | None = None) -> None:
        self.laplacian = scipy.sparse.csr_array(graph.laplacian(adjacency))
        self.leader = leader
        self.radius = np.asarray(radius, dtype=float)
        self.obstacles = obstacles
        self._shared = neighbours
        n = len(offsets)
        self.is_follower = np.ones(n, dtype=bool)
        nobody = np.zeros(n + 1, dtype=np.intp)
        self._nothing_listed = nobody, nobody[:0]
        if leader is not None:
            self.is_follower[leader] = False
        self._team: tuple[np.ndarray, ...] | None = None
        self.escape: BoundaryEscape | None = None
        """The leader's way out of local minima (``control.escape``), None when off."""
        self.safety_record: SafetyRecord | None = None
        """What the safety filter did (:class:`pmform.sim.laws.safety.SafetyRecord`), None
        while no filter has run."""
        self.update(offsets=offsets, goal=goal, params=params, potential=potential)

    @classmethod
    def from_scenario(cls, scenario: Scenario, obstacles: Obstacles | None = None,
                      neighbours: ObstacleNeighbours | None = None) -> FormationController:
        """The controller a :class:`pmform.Scenario` describes; ``obstacles`` defaults to
        the scenario's at t = 0 (see :func:`scenario_obstacles`); ``neighbours`` is a
        neighbour list to share (see the class). The radii are
        :attr:`pmform.Scenario.control_radius` (for unicycle robots, the disc around the
        point ahead that holds the body)."""
        return cls(scenario.adjacency, scenario.offsets, scenario.leader, scenario.goal,
                   scenario.control_radius, obstacles or scenario_obstacles(scenario),
                   ControlParams.from_table(scenario.data["control"]), scenario.potential,
                   neighbours)

    def update(self, *, offsets: ArrayLike | None = None, goal: ArrayLike | None = None,
               params: ControlParams | None = None,
               potential: potentials.PotentialParams | None = None) -> None:
        """Take a new formation (offsets h), target, control gains or potential (what an
        event changes; §III.A, eq. 6, 20, 21). Arguments left None stay as they are; the
        neighbour lists are made again, so call it also after the obstacles changed."""
        if offsets is not None:
            self.offsets = np.asarray(offsets, dtype=float)
        if goal is not None:
            self.goal = np.asarray(goal, dtype=float)
        if params is not None:
            self.params = params
        if potential is not None:
            self.potential = potential
        shared = self._shared
        if shared is not None and shared.horizon >= self.params.detection_radius:
            self._detected = shared
        else:
            self._detected = ObstacleNeighbours(self.obstacles, self.radius,
                                                horizon=self.params.detection_radius)
        reach = planner_reach(self.potential, self.radius, self.obstacles)
        if shared is not None and shared.horizon >= reach:
            self._influencing = shared
        else:
            self._influencing = ObstacleNeighbours(self.obstacles, self.radius, reach)
        p, pot = self.params, self.potential
        self.term, self.slope = kernels.kind_callbacks(pot.kind)
        self.gains = np.array([p.track_gain, p.max_speed, p.cruise_speed, p.slow_radius])
        self.law = LAWS.get(p.mode).function()
        self.team_term, self.team_slope = kernels.kind_callbacks("gaussian")
        self._team_pairs = AgentPairs(self.radius, pot.team_range, self._slot_limits)
        self._closing_pairs = AgentPairs(self.radius, 0.0)       # widened as asked
        self.team_arguments = np.array([pot.team_weight, pot.team_sigma, 0.0])
        self.safety = FILTERS.get(p.safety).function()
        if p.escapes and self.escape is None:
            self.escape = BoundaryEscape(EscapeParams.of([p]), len(self.radius))
        elif not p.escapes:
            self.escape = None
        if p.safety != "none":
            from .laws.safety import SafetyRecord, barrier_params

            self.barrier = barrier_params(self)
            if self.safety_record is None:
                self.safety_record = SafetyRecord()
            if self._detected.horizon < p.cbf_range:
                self._barrier_lists = ObstacleNeighbours(self.obstacles, self.radius,
                                                         horizon=p.cbf_range)
            else:
                self._barrier_lists = self._detected
            self._wide_barrier_lists = self._barrier_lists
            self._barrier_pairs = AgentPairs(self.radius, p.cbf_range)

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations (N, 2) and modes (N,) (``FORMATION``, ``AVOIDING``, ``LEADER``):
        the mode's law (:mod:`pmform.sim.laws`), then the acceleration limit."""
        near, anyone = self._near_obstacle(x)
        self.new_state()
        u, modes = self.law(self, x, v, near, anyone)
        if self.escape is not None:
            u = self.escape.adjust(self, x, v, t, u, near, anyone)
        u = self.safety(self, x, v, u)
        return limit_acceleration(u, self.params.accel_limit), modes

    @property
    def escaping(self) -> bool:
        """Whether the leader (any agent, without a leader) is following a boundary out of
        a local minimum now."""
        return self.escape is not None and bool(self.escape.escaping[0])

    def new_state(self) -> None:
        """Forget what was found for the last state (the teammates), as every call does."""
        self._team = None

    def teammates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
        """``(start, other, first, second)``: the pairs of agents whose surfaces are closer
        than ``potential.team_range`` and than half the surface distance between their
        formation slots (a Verlet list, :class:`pmform.sim.proximity.AgentPairs`), as pairs
        ``first[k] < second[k]`` and listed by agent (agent i's teammates are
        ``other[start[i]:start[i+1]]``); none with ``control.team_avoidance`` off. Found
        once per control period."""
        if self._team is None:
            n = len(x)
            first = second = np.zeros(0, dtype=np.int64)
            if self.params.team_avoidance and n > 1:
                first, second, _, _ = self._team_pairs.within(x)
            start, other = kernels.pairs_by_agent(n, first, second)
            self._team = start, other, first, second
        return self._team

    def with_closing_teammates(self, x: np.ndarray, v: np.ndarray,
                               near: np.ndarray) -> tuple[np.ndarray, bool]:
        """``near`` (the agents within the detection radius of an obstacle or a wall) with
        the agents of every pair that closes on itself fast: closer than the detection
        radius and touching within ``control.team_horizon`` at its closing speed
        (:func:`pmform.sim.kernels.flag_closing`), and whether it added any (``near``
        itself with team avoidance off or a horizon of 0, else a new array)."""
        p = self.params
        if not (p.team_avoidance and p.team_horizon > 0 and p.detection_radius > 0
                and len(x) > 1):
            return near, False
        if len(x) <= SMALL_TEAM:
            return kernels.flag_closing_all(near, x, v, self.radius, p.detection_radius,
                                            p.team_horizon)
        # a flagged pair's gap is below horizon · closing speed, which the speeds bound
        reach = min(p.detection_radius, p.team_horizon * kernels.relative_speed_bound(v))
        if not reach > 0:
            return near, False
        first, second, _, _ = self._closing_pairs.within(x, reach)
        return kernels.flag_closing(near, x, v, self.radius, first, second,
                                    p.detection_radius, p.team_horizon)

    def _slot_limits(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """:func:`slot_limits` of the formation now (compiled)."""
        return kernels.slot_limits(self.offsets, self.radius, first, second)

    def team_force(self, x: np.ndarray) -> np.ndarray:
        """``-∇U_team`` at every agent: the repulsion between teammates, eq. 21 with both
        agents' radii and the weight and width ``potential.team_weight``, ``team_sigma``
        (:func:`pmform.sim.kernels.team_gradient`)."""
        _, _, first, second = self.teammates(x)
        return -kernels.team_gradient(x, first, second, self.radius, self.team_slope,
                                      self.team_arguments)

    def agent_pairs(self, x: np.ndarray,
                    reach: float | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(first, second, finite)``: the agent pairs closer than ``reach`` (default
        ``control.cbf_range``; a Verlet list, :class:`pmform.sim.proximity.AgentPairs`),
        ordered by ``first`` then ``second``; ``finite`` False when a position is not."""
        first, second, _, finite = self._barrier_pairs.within(x, reach)
        return first, second, finite

    def obstacle_pairs(self, x: np.ndarray, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """``(agent, capsule)``: the agent–obstacle and agent–wall pairs closer than
        ``distance``, from the neighbour lists (capsule rows of
        :class:`pmform.sim.proximity.Obstacles`): the list for ``control.cbf_range`` (shared
        with detection where it reaches as far) while the distance is within it, else a wider
        one, made again ``GROWTH`` times wider than asked when a distance reaches beyond it."""
        lists = self._barrier_lists
        if distance > lists.horizon:
            lists = self._wide_barrier_lists
            if distance > lists.horizon:
                lists = self._wide_barrier_lists = ObstacleNeighbours(
                    self.obstacles, self.radius, horizon=GROWTH * distance)
        return lists.pairs_within(x, distance)

    def consensus(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """eq. 6 and 14 with the scenario's formation and gains (:func:`consensus`)."""
        return consensus(self.laplacian, x, v, self.offsets, self.params.alpha,
                         self.params.beta)

    def influence_lists(self, x: np.ndarray,
                        wanted: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(first, capsule)``: the obstacles and walls (capsule rows of
        :class:`pmform.sim.proximity.Obstacles`) within the potential's reach of each agent
        (:meth:`pmform.sim.proximity.ObstacleNeighbours.by_agent`); empty lists when not
        ``wanted`` (nobody is avoiding)."""
        return self._influencing.by_agent(x) if wanted else self._nothing_listed

    def _near_obstacle(self, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """Who is inside the detection radius, and whether anyone is."""
        obs = self.obstacles
        if len(obs.capsule_radii) == 0 or self.params.detection_radius <= 0:
            return np.zeros(len(x), dtype=bool), False
        return self._detected.near(x, self.params.detection_radius)

    def modes_from(self, near: np.ndarray) -> np.ndarray:
        """``AVOIDING`` for the agents ``near`` an obstacle, ``LEADER`` for a clear leader,
        ``FORMATION`` for the others."""
        modes = np.where(near, np.int8(AVOIDING), np.int8(FORMATION))
        if self.leader is not None and not near[self.leader]:
            modes[self.leader] = LEADER
        return modes


def slot_limits(offsets: np.ndarray, radius: np.ndarray, first: np.ndarray,
                second: np.ndarray) -> np.ndarray:
    """Half the surface distance between the formation slots ``offsets`` of each pair
    ``(first[k], second[k])``: teammates repel only closer than that, so a formation that
    holds feels no repulsion and its equilibrium (eq. 6, 14) is unchanged. (The NumPy
    statement; the lists compute it with :func:`pmform.sim.kernels.slot_limits`.)"""
    return 0.5 * (np.hypot(*(offsets[first] - offsets[second]).T) - radius[first]
                  - radius[second])


def close_teammates(found: tuple[np.ndarray, np.ndarray, np.ndarray], radius: np.ndarray,
                    offsets: np.ndarray,
                    team_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(first, second, gap)``: of the pairs ``found`` (``first``, ``second``, ``gap``, as
    :func:`pmform.sim.kernels.close_pairs` lists them at a limit of ``team_range`` or more,
    O(N) on a grid), those whose surfaces are closer than ``team_range`` and than their
    :func:`slot_limits`, ordered by ``first`` then ``second`` as
    :meth:`FormationController.teammates` lists them (its Verlet list finds the same
    pairs); for a pack of runs, which finds them afresh each tick."""
    first, second, gap = found
    keep = (gap < team_range) & (gap < kernels.slot_limits(offsets, radius, first, second))
    first, second, gap = first[keep], second[keep], gap[keep]
    order = np.lexsort((second, first))
    return first[order], second[order], gap[order]


def planner_reach(potential: potentials.PotentialParams, radius: ArrayLike,
                  obstacles: Obstacles) -> float:
    """Surface distance within which an obstacle can change a planner decision: one heading
    step plus the potential's :func:`pmform.core.potentials.influence_distance` for the largest
    agent and obstacle (the reach depends on the potential and on the obstacles present)."""
    return potential.step + potentials.influence_distance(potential, float(np.max(radius)),
                                                          obstacles.largest_radius)


def neighbour_horizon(detection_radius: float, potential: potentials.PotentialParams,
                      radius: ArrayLike,
                      obstacles: Obstacles) -> float:
    """The horizon a shared :class:`pmform.sim.proximity.ObstacleNeighbours` needs to serve a
    controller both for detection and for the planner."""
    return max(detection_radius, planner_reach(potential, radius, obstacles))


def scenario_obstacles(scenario: Scenario) -> Obstacles:
    """The obstacles and walls of a scenario as they are at t = 0."""
    return Obstacles(scenario.obstacle_centers, scenario.obstacle_radii,
                     moving=scenario.obstacle_moving, walls=scenario.walls)
