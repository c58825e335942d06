"""Seeded random cluttered fields: the scenarios ``pmform compare`` runs every method on.

:func:`random_field` draws one field from ``numpy.random.default_rng(seed)``: a team of six
agents (agent 0 leads, a complete graph, a hexagon or a wedge formation facing the target)
starts in ``start_box``, in formation or at random, and crosses ``region``, where ``count``
circular obstacles of radius ``radius`` stand at random, to ``goal``. No obstacle's surface
comes within ``gap`` of another's, within ``clearance`` of the start box or of the agents'
discs in their final slots around the goal, or covers the goal, so every field can be
crossed by a team that finds its way. The defaults are at least as dense as the bundled
``cluttered.toml`` (nine obstacles on a similar area).

May import what :mod:`pmform.scenario` may.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core import formation
from .model import Scenario

__all__ = ["COMPARED_METHODS", "FORMATIONS", "FieldSpec", "random_field"]

COMPARED_METHODS = ("paper", "paper+team", "paper+cbf", "paper+team+cbf", "blended",
                    "blended+team", "blended+cbf", "blended+team+cbf")
"""The methods ``pmform compare`` runs on the fields by default (see
:func:`pmform.sweeps.compare.method_overrides`)."""

N_AGENTS = 6
AGENT_RADIUS = 1.0
LEADER = 0

FORMATIONS: dict[str, dict[str, Any]] = {
    "hexagon": {"shape": "polygon", "size": 8.0, "rotation": 45.0},   # neighbours 8 m apart
    "wedge": {"shape": "wedge", "spacing": 5.0, "rotation": 45.0},    # 5 m along each arm
}
"""The teams' formations (``[formation]`` tables); both face the target at (120, 120)."""


@dataclass(frozen=True)
class FieldSpec:
    """How a field is drawn.

    Attributes
    ----------
    team : {"hexagon", "wedge"}
        The team's formation (:data:`FORMATIONS`).
    starts : {"formation", "random"}
        ``"formation"``: the agents start on their slots, the formation centred in
        ``start_box``; ``"random"``: drawn inside ``start_box`` (seeded by the field's seed).
    count : (int, int)
        Fewest and most obstacles (inclusive).
    radius : (float, float)
        Smallest and largest obstacle radius (m).
    gap : float
        Least surface distance between two obstacles (m): wider than an agent.
    clearance : float
        Least surface distance from an obstacle to the start box and to the agents' discs in
        their final slots (m); above the detection radius (6 m), so that no agent avoids when
        it starts or when it holds its slot at the goal.
    region, start_box : (float, float, float, float)
        ``(xmin, ymin, xmax, ymax)`` of the obstacle field (every obstacle wholly inside) and
        of the start area (m).
    goal : (float, float)
        The target (m).
    control : dict
        The ``[control]`` keys every field sets (methods override them): the settings of the
        bundled ``cluttered.toml`` and an acceleration limit, which the barrier filter needs
        as a constraint and every method gets, so that a comparison is about avoidance alone.
    """

    team: str = "hexagon"
    starts: str = "formation"
    count: tuple[int, int] = (12, 16)
    radius: tuple[float, float] = (2.0, 4.0)
    gap: float = 3.0
    clearance: float = 8.0
    region: tuple[float, float, float, float] = (10.0, 10.0, 110.0, 110.0)
    start_box: tuple[float, float, float, float] = (0.0, 0.0, 20.0, 20.0)
    goal: tuple[float, float] = (120.0, 120.0)
    control: dict[str, Any] = field(default_factory=lambda: {
        "detection_radius": 6.0, "cruise_speed": 2.0, "accel_limit": 20.0})

    def __post_init__(self) -> None:
        if self.team not in FORMATIONS:
            raise ValueError(f"team {self.team!r}: expected one of {', '.join(FORMATIONS)}")
        if self.starts not in ("formation", "random"):
            raise ValueError(f'starts {self.starts!r}: expected "formation" or "random"')
        low, high = self.count
        if not (isinstance(low, int) and isinstance(high, int) and 0 <= low <= high):
            raise ValueError(f"count {self.count!r}: expected two integers 0 <= low <= high")
        if not 0 < self.radius[0] <= self.radius[1]:
            raise ValueError(f"radius {self.radius!r}: expected 0 < smallest <= largest")

    def slots(self) -> np.ndarray:
        """The formation offsets ``h`` (leader 0 at the origin), shape (6, 2)."""
        table = FORMATIONS[self.team]
        size = table.get("size")
        return formation.offsets(table["shape"], N_AGENTS, size=size,
                                 spacing=table.get("spacing", 4.0),
                                 rotation=math.radians(table["rotation"]), leader=LEADER)


def _box_distance(points: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """Distance from each point to the axis-aligned box (0 inside)."""
    low, high = np.asarray(box[:2]), np.asarray(box[2:])
    return np.linalg.norm(np.maximum(np.maximum(low - points, points - high), 0.0), axis=-1)


def obstacles(seed: int, spec: FieldSpec = FieldSpec(), *, tries: int = 100_000) -> np.ndarray:
    """The obstacles of the field ``seed``: ``(M, 3)`` rows ``x, y, radius``.

    The number is drawn first, then each obstacle's radius and centre (uniform, the disc
    wholly inside ``spec.region``); a candidate is kept when it keeps its distances (see the
    module) to the obstacles kept before it, the start box, the goal's slots and the goal.

    Raises
    ------
    ValueError
        When ``tries`` candidates do not give the drawn number of obstacles.
    """
    rng = np.random.default_rng(seed)
    count = int(rng.integers(spec.count[0], spec.count[1] + 1))
    low, high = np.asarray(spec.region[:2]), np.asarray(spec.region[2:])
    goal = np.asarray(spec.goal)
    targets = goal + spec.slots()
    kept: list[tuple[float, float, float]] = []
    for _ in range(tries):
        if len(kept) == count:
            break
        r = float(rng.uniform(*spec.radius))
        c = rng.uniform(low + r, high - r)
        if _box_distance(c, spec.start_box) - r < spec.clearance:
            continue
        if np.min(np.linalg.norm(targets - c, axis=1)) - r - AGENT_RADIUS < spec.clearance:
            continue
        if np.linalg.norm(goal - c) <= r:
            continue
        if kept:
            others = np.asarray(kept)
            if (np.linalg.norm(others[:, :2] - c, axis=1) - others[:, 2] - r).min() < spec.gap:
                continue
        kept.append((float(c[0]), float(c[1]), r))
    if len(kept) < count:
        raise ValueError(f"field {seed}: placed {len(kept)} of {count} obstacles in {tries} "
                         "tries; ask for fewer or smaller obstacles, or a smaller gap")
    return np.asarray(kept, dtype=float).reshape(-1, 3)


def random_field(seed: int, spec: FieldSpec = FieldSpec(), *,
                 duration: float = 200.0) -> Scenario:
    """The scenario of the field drawn with ``seed`` (see the module).

    Parameters
    ----------
    seed : int
        The field's seed: the obstacles, and the random starts with ``starts = "random"``.
    spec : FieldSpec
        Count, sizes and spacing of the obstacles, the team, the start.
    duration : float
        Simulated seconds at most.

    Examples
    --------
    >>> sc = random_field(3)
    >>> sc.n_agents, 12 <= len(sc.obstacle_radii) <= 16
    (6, True)
    >>> bool((random_field(3).obstacle_centers == sc.obstacle_centers).all())   # seeded
    True
    """
    agents: dict[str, Any] = {"count": N_AGENTS, "radius": AGENT_RADIUS, "leader": LEADER,
                              "box": list(spec.start_box)}
    if spec.starts == "formation":                   # the formation centred in the box
        h, box = spec.slots(), np.asarray(spec.start_box)
        agents["positions"] = ((box[:2] + box[2:]) / 2 - h.mean(axis=0) + h).tolist()
    return Scenario.from_dict({
        "simulation": {"duration": duration, "seed": seed},
        "agents": agents,
        "graph": {"kind": "complete"},
        "formation": dict(FORMATIONS[spec.team]),
        "control": dict(spec.control),
        "goal": {"x": spec.goal[0], "y": spec.goal[1]},
        "obstacles": [{"x": x, "y": y, "radius": r}
                      for x, y, r in obstacles(seed, spec).tolist()],
    }, f"field {seed}")
