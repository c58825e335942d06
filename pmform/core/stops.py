"""When a run stops: the goal test and the stall rule, as scalar functions.

The simulation loop (:mod:`pmform.sim.loop`) calls them for a run after every physics step,
and a pack of runs (:mod:`pmform.sim.packed`) compiles them as written for its pass over all
its runs (:func:`pmform.sim.kernels.packed_measure`), so each rule is stated once.
"""

from __future__ import annotations

import math


def in_goal(error: float, ref_x: float, ref_y: float, goal_x: float, goal_y: float,
            tolerance: float, formation_tolerance: float) -> bool:
    """Whether the goal is reached: the formation holds (its error below
    ``formation_tolerance``) with its reference point within ``tolerance`` of the target.

    >>> in_goal(0.1, 99.5, 100.0, 100.0, 100.0, 1.0, 0.5), in_goal(0.6, 100, 100, 100, 100, 1, 0.5)
    (True, False)
    """
    return error < formation_tolerance and math.hypot(ref_x - goal_x,
                                                      ref_y - goal_y) < tolerance


def stall_check(distance: float, t: float, best: float, since: float, tolerance: float,
                patience: float) -> tuple[float, float, bool]:
    """One look at the leader, ``distance`` from the goal at time ``t``: progress counts
    when it is within ``tolerance`` or has come ``0.1 · tolerance`` closer than its ``best``
    distance (reached at time ``since``).

    Returns
    -------
    best, since : float
        Updated.
    stuck : bool
        No progress for longer than ``patience`` seconds (never when it is 0).

    >>> stall_check(50.0, 40.0, 50.01, 5.0, 1.0, 30.0)
    (50.01, 5.0, True)
    """
    if distance < tolerance or distance < best - 0.1 * tolerance:
        best, since = distance, t
    return best, since, patience > 0 and t - since > patience
