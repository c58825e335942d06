"""Scenario keys and the checks of their values: :class:`Key` (default, what is expected,
checker, meaning) and the checkers that the schema (:mod:`pmform.scenario.schema`) and the
obstacle shapes (:mod:`pmform.scenario.shapes`) build their keys from. This room imports
nothing of pmform.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["LENGTH_TEXT", "MAX_LENGTH", "MAX_SPEED", "MISSING", "Key", "finite_number",
           "is_number", "number_in", "positive_length", "positive_up_to", "timed_waypoints",
           "xy_point", "xy_velocity"]

MISSING = object()
"""The default of a key that must be given."""


MAX_LENGTH = 1.0e6
"""Largest coordinate, size or distance (m) anywhere in a scenario: 1000 km."""


MAX_SPEED = 1.0e4
"""Largest speed (m/s)."""


LENGTH_TEXT = "a positive distance up to 1e6 m"
"""What a :func:`positive_length` key expects, as errors say it."""


@dataclass(frozen=True)
class Key:
    """One scenario key: its default (:data:`MISSING` if it must be given), what it is
    (shown in errors), a checker, and docs (``pmform keys``)."""

    default: Any
    expected: str
    check: Callable[[Any], bool]
    doc: str


def is_number(v: Any) -> bool:
    """An int or a float other than NaN (a bool is not a number here)."""
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and (isinstance(v, int) or not math.isnan(v)))


def number_in(low: float, high: float, *, open_low: bool = False) -> Callable[[Any], bool]:
    """A number in [low, high] (or (low, high] with ``open_low``)."""
    def check(v: Any) -> bool:
        return is_number(v) and (low < v if open_low else low <= v) and v <= high
    return check


def positive_up_to(high: float) -> Callable[[Any], bool]:
    """A number in (0, high]."""
    return number_in(0, high, open_low=True)


def finite_number(v: Any) -> bool:
    """A coordinate: a number in [-1e6, 1e6]."""
    return number_in(-MAX_LENGTH, MAX_LENGTH)(v)


def positive_length(v: Any) -> bool:
    """A distance in (0, 1e6] m."""
    return positive_up_to(MAX_LENGTH)(v)


def xy_point(v: Any) -> bool:
    """``[x, y]``, two coordinates."""
    return isinstance(v, list) and len(v) == 2 and all(map(finite_number, v))


def xy_velocity(v: Any) -> bool:
    """``[vx, vy]``, two numbers in [-1e4, 1e4] m/s."""
    return isinstance(v, list) and len(v) == 2 and all(map(number_in(-MAX_SPEED, MAX_SPEED), v))


def timed_waypoints(v: Any) -> bool:
    """``[[t, x, y], ...]`` with times > 0 strictly increasing."""
    return (isinstance(v, list) and len(v) > 0
            and all(isinstance(w, list) and len(w) == 3 and all(map(finite_number, w)) for w in v)
            and v[0][0] > 0 and all(a[0] < b[0] for a, b in zip(v, v[1:], strict=False)))
