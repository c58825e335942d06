"""Assertions for your own tests of pmform runs, each failing with a message a person can act
on: what went wrong, when, and who was involved.

Use them with pytest (or any runner that reports ``AssertionError``)::

    import pmform
    from pmform.testing import assert_no_contacts, assert_reaches_goal

    def test_the_report_case_with_more_damping():
        sc = pmform.load_scenario("scenarios/paper.toml").with_overrides({"control.beta": 3})
        res = pmform.simulate(sc)
        assert_reaches_goal(res, within=120)
        assert_no_contacts(res, kind="agent-obstacle")

The messages look like this (times in seconds, distances in metres)::

    # assert_no_contacts(res, kind="agent-obstacle")
    2 agent-obstacle contact episodes, expected none:
      t = 41.20-41.85 s  agent 2 - obstacle 0  depth 0.014 m  at (45.31, 46.02)
      t = 43.05-ongoing  agent 1 - obstacle 0  depth 0.002 m  at (47.88, 45.10)
    # assert_reaches_goal(res) and assert_reaches_goal(res, within=60)
    goal not reached: the run ended "stalled" at t = 52.00 s (...); the formation
    reference ended 9.72 m from the target (100, 100)
    goal reached at t = 71.52 s, later than within = 60 s
    # assert_formation_holds(res, after=10, tol=0.5)
    formation error 1.234 m at t = 45.60 s, above tol = 0.5 m (after t = 10 s; 31 of
    500 samples above tol)
    # assert_min_clearance(res, at_least=0.5)
    clearance -0.012 m (agent-obstacle) near t = 43.20 s, expected at least 0.5 m;
    closest then: agent 2 - obstacle 0
    # assert_within_limits(res)        (unicycle robots)
    left wheel of agent 2 at 4.213 m/s at t = 12.30 s, above agents.max_wheel_speed =
    4 m/s (3 of 1500 samples above)

(each message is one line; they are wrapped here).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .core.contacts import AGENT_AGENT, AGENT_OBSTACLE, AGENT_WALL, CONTACT_KINDS, ContactEpisode
from .core.potentials import wall_distance

if TYPE_CHECKING:
    from .output.result import Result

__all__ = ["assert_formation_holds", "assert_min_clearance", "assert_no_contacts",
           "assert_reaches_goal", "assert_within_limits"]

_PARTNER = {AGENT_OBSTACLE: "obstacle", AGENT_WALL: "wall", AGENT_AGENT: "agent"}
_CLEARANCE = {AGENT_OBSTACLE: "clearance_obstacle", AGENT_AGENT: "clearance_agents",
              AGENT_WALL: "clearance_walls"}


def _check_kind(kind: str | None) -> None:
    if kind is not None and kind not in CONTACT_KINDS:
        raise ValueError(f"kind {kind!r}: expected one of {CONTACT_KINDS} or None")


def describe_episode(c: ContactEpisode) -> str:
    """One contact episode as a line: time span, who, deepest penetration, first point.

    Examples
    --------
    >>> describe_episode(ContactEpisode("agent-wall", 2, 1, 3.0, 3.5, 9.75, 0.0, 1.0, 0.01))
    't = 3.00-3.50 s  agent 2 - wall 1  depth 0.010 m  at (9.75, 0.00)'
    """
    span = f"{c.begin:.2f}-ongoing" if math.isnan(c.end) else f"{c.begin:.2f}-{c.end:.2f} s"
    return (f"t = {span}  agent {c.a} - {_PARTNER[c.kind]} {c.b}  depth {c.max_depth:.3f} m  "
            f"at ({c.x:.2f}, {c.y:.2f})")


def assert_no_contacts(result: Result, kind: str | None = None, *, show: int = 5) -> None:
    """Fail if the run has any contact episode (of ``kind``, or of any kind).

    Parameters
    ----------
    result : Result
    kind : {"agent-obstacle", "agent-agent", "agent-wall"}, optional
        Only count this kind; default all.
    show : int
        How many episodes the message lists (the first ones, by time).

    Raises
    ------
    AssertionError
        ``"<count> <kind> contact episodes, expected none:"`` followed by one line per
        episode (see :func:`describe_episode`) and ``"(and <k> more)"``.
    """
    _check_kind(kind)
    found = sorted((c for c in result.contacts if kind is None or c.kind == kind),
                   key=lambda c: c.begin)
    if not found:
        return
    what = "contact episode" if kind is None else f"{kind} contact episode"
    lines = [f"{len(found)} {what}{'' if len(found) == 1 else 's'}, expected none:"]
    lines += ["  " + describe_episode(c) for c in found[:show]]
    if len(found) > show:
        lines.append(f"  (and {len(found) - show} more)")
    raise AssertionError("\n".join(lines))


def assert_reaches_goal(result: Result, within: float | None = None) -> None:
    """Fail unless the run reached its goal in formation (status ``"goal_reached"``), and,
    with ``within``, no later than ``within`` seconds.

    Raises
    ------
    AssertionError
        ``'goal not reached: the run ended "<status>" at t = <t> s (<reason>); the formation
        reference ended <d> m from the target (<x>, <y>)'``, or ``"goal reached at t = <t> s,
        later than within = <within> s"``.
    """
    m = result.metrics
    if not m["reached_goal"]:
        goal = result.scenario.goal
        raise AssertionError(
            f'goal not reached: the run ended "{m["status"]}" at t = {m["sim_time"]:.2f} s '
            f'({m["reason"]}); the formation reference ended {m["final_goal_distance"]:.2f} m '
            f"from the target ({goal[0]:g}, {goal[1]:g})")
    if within is not None and m["time_to_goal"] > within:
        raise AssertionError(f"goal reached at t = {m['time_to_goal']:.2f} s, later than "
                             f"within = {within:g} s")


def assert_formation_holds(result: Result, after: float = 0.0, tol: float | None = None) -> None:
    """Fail if the formation error exceeds ``tol`` at any recorded sample with ``t >= after``.

    Parameters
    ----------
    result : Result
    after : float
        Time (s) from which the formation must hold (give it time to form).
    tol : float, optional
        Largest allowed formation error (m; RMS distance from the slots, see
        :func:`pmform.core.formation.formation_error`); default the scenario's
        ``goal.formation_tolerance``.

    Raises
    ------
    AssertionError
        ``"formation error <e> m at t = <t> s, above tol = <tol> m (after t = <after> s;
        <k> of <n> samples above tol)"``, or ``"no samples at or after t = <after> s ..."``.
    """
    if tol is None:
        tol = result.scenario.data["goal"]["formation_tolerance"]
    chosen = result.t >= after
    if not chosen.any():
        raise AssertionError(f"no samples at or after t = {after:g} s: the run ended at "
                             f"t = {result.t[-1]:.2f} s")
    error = result.formation_error[chosen]
    worst = int(np.argmax(error))
    if error[worst] > tol:
        above = int(np.count_nonzero(error > tol))
        raise AssertionError(
            f"formation error {error[worst]:.3f} m at t = {result.t[chosen][worst]:.2f} s, "
            f"above tol = {tol:g} m (after t = {after:g} s; {above} of {len(error)} samples "
            "above tol)")


def assert_min_clearance(result: Result, at_least: float = 0.0, *,
                         kind: str | None = None) -> None:
    """Fail if some surface-to-surface distance fell below ``at_least`` metres.

    The clearance is checked after every physics step during the run (the recorded
    ``clearance_*`` arrays); it is exact up to ``simulation.clearance_horizon``, so
    ``at_least`` may not exceed that.

    Parameters
    ----------
    result : Result
    at_least : float
        Smallest allowed clearance (m); 0 means no overlap.
    kind : {"agent-obstacle", "agent-agent", "agent-wall"}, optional
        Only distances of this kind; default all.

    Raises
    ------
    AssertionError
        ``"clearance <c> m (<kind>) near t = <t> s, expected at least <at_least> m; closest
        then: agent <i> - <obstacle|agent|wall> <j>"``.
    ValueError
        If ``at_least`` is beyond the clearance horizon (the check could not see it).
    """
    _check_kind(kind)
    horizon = result.scenario.data["simulation"]["clearance_horizon"]
    if at_least > horizon:
        raise ValueError(f"at_least = {at_least:g} m is beyond simulation.clearance_horizon = "
                         f"{horizon:g} m, where clearances are not measured; raise the horizon")
    kinds = [k for k in CONTACT_KINDS if kind in (None, k)
             and getattr(result, _CLEARANCE[k]) is not None]
    worst_value, worst_kind, worst_sample = math.inf, None, 0
    for k in kinds:
        gaps = getattr(result, _CLEARANCE[k])
        sample = int(np.argmin(gaps))
        if gaps[sample] < worst_value:
            worst_value, worst_kind, worst_sample = float(gaps[sample]), k, sample
    if worst_value < at_least:
        raise AssertionError(
            f"clearance {worst_value:.3f} m ({worst_kind}) near t = "
            f"{result.t[worst_sample]:.2f} s, expected at least {at_least:g} m; closest then: "
            f"{_closest_pair(result, worst_sample, worst_kind)}")


def assert_within_limits(result: Result, max_wheel_speed: float | None = None, *,
                         tol: float = 1e-9) -> None:
    """Fail if a unicycle robot's wheel ever turned faster than the limit.

    Parameters
    ----------
    result : Result
        A run of ``agents.model = "unicycle"`` (it records ``wheel_speeds``).
    max_wheel_speed : float, optional
        The limit (m/s); default the scenario's ``agents.max_wheel_speed``.
    tol : float
        Allowance for rounding (m/s).

    Raises
    ------
    AssertionError
        ``"<right|left> wheel of agent <i> at <s> m/s at t = <t> s, above
        agents.max_wheel_speed = <limit> m/s (<k> of <T> samples above)"``, for the fastest
        wheel of the run.
    ValueError
        If the run has no wheels (point masses).
    """
    wheels = result.wheel_speeds
    if wheels is None:
        raise ValueError("the run records no wheel speeds: its agents are point masses, "
                         'not agents.model = "unicycle" robots')
    limit = (result.scenario.data["agents"]["max_wheel_speed"] if max_wheel_speed is None
             else max_wheel_speed)
    fastest = np.abs(wheels)
    k, i, side = np.unravel_index(np.argmax(fastest), fastest.shape)
    if fastest[k, i, side] > limit + tol:
        above = int(np.count_nonzero((fastest > limit + tol).any(axis=(1, 2))))
        raise AssertionError(
            f"{('right', 'left')[side]} wheel of agent {i} at {fastest[k, i, side]:.3f} m/s at "
            f"t = {result.t[k]:.2f} s, above agents.max_wheel_speed = {limit:g} m/s ({above} "
            f"of {len(result.t)} samples above)")


def _closest_pair(result: Result, k: int, kind: str) -> str:
    """The pair of ``kind`` with the smallest surface distance at recorded sample ``k``."""
    sc, x = result.scenario, result.positions[k]
    radius = sc.radius
    if kind == AGENT_AGENT:
        gap = np.linalg.norm(x[:, None] - x[None], axis=-1) - radius[:, None] - radius[None]
        np.fill_diagonal(gap, np.inf)
    elif kind == AGENT_WALL:
        gap = wall_distance(x, *sc.walls, radius)
    else:
        centers = (sc.obstacle_centers if result.obstacle_positions is None
                   else result.obstacle_positions[k])
        radii = sc.obstacle_radii if result.obstacle_radii is None else result.obstacle_radii
        gap = np.linalg.norm(x[:, None] - centers[None], axis=-1) - radius[:, None] - radii
        gap = np.where(np.isnan(gap), np.inf, gap)
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    return f"agent {i} - {_PARTNER[kind]} {j}"
