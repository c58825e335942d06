"""Obstacle shapes: the registry of the scenario's list sections (``[[obstacles]]``,
``[[walls]]``, …).

A shape is one list section of a scenario: its tables' keys, and how one table becomes the
pieces the simulation knows, :class:`Circle` obstacles (standing or moving; pymunk circles,
contacts AGENT–OBSTACLE) and :class:`Wall` segments (static capsules; contacts AGENT–WALL).
Every distance, neighbour list, control law and barrier measures both as capsules
(:mod:`pmform.core.capsules`), the world builds their pymunk shapes and the renderer draws
them from the derived arrays, so a shape made of circles and walls needs nothing beyond its
own module. ``circle.py`` (``[[obstacles]]``) and ``wall.py`` (``[[walls]]``) are built in;
a module of this package defining ``SHAPE`` is registered on import of this package, and
:func:`register` adds one from anywhere else (see ``docs/extending.md``).

Pieces are numbered in registration order of their shapes and then in table order: the
obstacles of ``[[obstacles]]`` come first, so their numbers (used by script events and
``pmform`` messages) are their table indices. This room may import the scenario keys
(:mod:`pmform.scenario.keys`), :mod:`pmform.core` and :mod:`pmform.errors`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ...core.registry import Registry
from ..keys import Key

__all__ = ["SHAPES", "Circle", "ObstacleShape", "Wall", "get", "names", "pieces", "register"]


@dataclass(frozen=True)
class Circle:
    """A circular obstacle of ``radius`` centred at ``(x, y)`` (at t = 0 if it moves): it
    moves on at ``velocity`` (m/s), or through the timed ``path`` ``[[t, x, y], ...]``, or
    stands (both None)."""

    x: float
    y: float
    radius: float
    velocity: list[float] | None = None
    path: list[list[float]] | None = None


@dataclass(frozen=True)
class Wall:
    """A static wall: every point within ``radius`` of the segment from ``a`` to ``b``
    (``a != b``)."""

    a: tuple[float, float]
    b: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class ObstacleShape:
    """One list section of a scenario and the pieces each of its tables stands for.

    Parameters
    ----------
    name : str
        The section's name: ``[[name]]`` tables in a TOML file, ``"name.j.key"`` in overrides.
    summary : str
        One line for ``pmform keys``.
    keys : dict of str to Key
        Every key of a table, with its default (:data:`pmform.scenario.keys.MISSING` when
        required), what it expects and its meaning.
    pieces : callable
        ``pieces(table, where, source) -> list of Circle | Wall``: the pieces of one
        resolved table (its keys checked, defaults filled in). ``where`` is the table's name
        (``"walls.3"``) and ``source`` the scenario's file, for a
        :class:`pmform.errors.ScenarioError` on a value the keys alone cannot refuse.
    """

    name: str
    summary: str
    keys: dict[str, Key]
    pieces: Callable[[dict, str, str], list[Circle | Wall]]


SHAPES: Registry[ObstacleShape] = Registry("obstacle shape")
"""Every registered shape by section name, in registration order (the built-in ones first)."""

register = SHAPES.register
get = SHAPES.get
names = SHAPES.names


def pieces(data: dict, source: str) -> tuple[list[Circle], list[Wall]]:
    """The circles and the walls of every shape section of the resolved ``data``, in
    registration order of the shapes and table order within each."""
    circles: list[Circle] = []
    walls: list[Wall] = []
    for shape in SHAPES:
        for j, table in enumerate(data.get(shape.name, ())):
            for piece in shape.pieces(table, f"{shape.name}.{j}", source):
                (circles if isinstance(piece, Circle) else walls).append(piece)
    return circles, walls


SHAPES.register_package(__name__, __path__, "SHAPE", ObstacleShape, first=("circle", "wall"))
