"""A control law in one file: consensus, and agents near an obstacle brake.

The formation law of eq. 6 and 14 for everyone in the clear; an agent inside the detection
radius stops avoiding by planning and brakes instead, ``u = -k_b·v`` (``control.brake_gain``).
A baseline for comparisons, not a method: the team stalls at the first obstacle. Importing
this module registers it as ``control.mode = "brake"``.
"""

from pmform.core.laws import LAWS, ControlLaw, NumberKey


def inputs(controller, x, v, near, anyone):
    """Consensus for all, ``-brake_gain·v`` for the agents near an obstacle."""
    u = controller.consensus(x, v)
    gain = controller.params.options["brake_gain"]
    u[near] = -gain * v[near]
    return u, controller.modes_from(near)


LAW = LAWS.register(ControlLaw(
    name="brake",
    summary="consensus; agents near an obstacle brake (a baseline)",
    inputs=inputs,
    keys={"brake_gain": NumberKey(1.0, 0.0, 1e6, "brake mode: braking rate k_b (1/s)")},
), replace=True)
