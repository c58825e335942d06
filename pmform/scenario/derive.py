"""From a resolved scenario table to the arrays a run uses: per-agent radii and masses,
start positions (given, or drawn at random), the adjacency (§II.A), formation offsets
(§III.A), obstacles, walls and potentials, with every cross-field check (sizes before
allocation, starts clear of obstacles, walls and one another, a reachable goal).
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import scipy.sparse as sp

from ..core import capsules, formation, graph
from ..core.motion import Paths
from ..core.potentials import PotentialParams, wall_distance
from ..core.unicycle import UnicycleParams
from ..errors import ScenarioError
from . import shapes
from .schema import MAX_DENSE_GRAPH, MAX_ITEMS, MAX_RECORDING_BYTES, MAX_STEPS


def _per_agent(values: float | list[float], n: int) -> np.ndarray:
    """One value or a list of N (its length checked with the raw table, see
    :func:`pmform.scenario.schema.resolve`) as an (N,) array."""
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()


def derive(data: dict, source: str) -> dict:
    """Compute the arrays the simulation needs and check the cross-field constraints."""
    sim, agents, ctl = data["simulation"], data["agents"], data["control"]
    n = agents["count"]
    _check_sizes(data, source)
    radius = _per_agent(agents["radius"], n)
    mass = _per_agent(agents["mass"], n)

    leader = None if agents["leader"] == "none" else agents["leader"]
    if leader is not None and leader >= n:
        raise ScenarioError(source, "agents.leader", leader,
                            f'an agent index 0..{n - 1} or "none"')

    circles, wall_pieces = _pieces(data, source)
    centers = np.array([[c.x, c.y] for c in circles], dtype=float).reshape(-1, 2)
    radii = np.array([c.radius for c in circles], dtype=float)
    moving, paths = _motion(circles)
    walls = _walls(wall_pieces)

    offsets = formation_offsets(data["formation"], n, leader, source)
    if agents["start"] == "formation":
        if agents["positions"] is not None:
            raise ScenarioError(source, "agents.start", "formation",
                                "no agents.positions beside it (they say where agents start)")
        x0, y0, x1, y1 = agents["box"]
        reference = offsets[leader] if leader is not None else offsets.mean(axis=0)
        positions = offsets - reference + [(x0 + x1) / 2, (y0 + y1) / 2]
    elif agents["positions"] is not None:
        positions = np.asarray(agents["positions"], dtype=float)
    else:
        _check_room(radius, agents["box"], source)
        positions = _random_positions(n, radius, agents["box"], centers, radii, walls,
                                      sim["seed"], source)
    _check_start(positions, radius, centers, radii, walls, source)
    offsets = offsets[_slots(data, positions, offsets, leader)]
    _check_goal(data, positions, radius, centers[~moving], radii[~moving], walls, source)

    velocities = np.zeros((n, 2))
    if agents["velocities"] is not None:
        velocities = np.asarray(agents["velocities"], dtype=float)

    ratio = sim["control_period"] / sim["dt"]
    substeps = round(ratio)
    if substeps < 1 or abs(ratio - substeps) > 1e-9 * ratio:
        raise ScenarioError(source, "simulation.control_period", sim["control_period"],
                            f"a positive whole multiple of simulation.dt = {sim['dt']}")
    check_control(ctl, source)
    robots, headings = _robots(data, n, source)

    return dict(
        positions=positions, velocities=velocities, radius=radius, mass=mass, leader=leader,
        adjacency=_adjacency(data["graph"], n, positions, leader, source),
        offsets=offsets,
        obstacle_centers=centers, obstacle_radii=radii,
        goal=np.array([data["goal"]["x"], data["goal"]["y"]]),
        potential=potential_params(data["potential"], source), substeps=substeps,
        obstacle_moving=moving, obstacle_paths=paths, wall_starts=walls[0], wall_ends=walls[1],
        wall_radii=walls[2], unicycle=robots, headings=headings,
    )


HEADING_STREAM = 1
"""The random headings are drawn from ``numpy.random.default_rng([seed, HEADING_STREAM])``,
a stream apart from the start positions' (``default_rng(seed)``), so choosing unicycles
leaves the random start positions as they are."""


def _robots(data: dict, n: int, source: str) -> tuple[UnicycleParams | None, np.ndarray | None]:
    """The unicycle robots' parameters and initial headings (given, or uniform in [-π, π)
    from ``simulation.seed``), or ``(None, None)`` for point masses."""
    agents, sim = data["agents"], data["simulation"]
    if agents["model"] != "unicycle":
        if agents["headings"] is not None:
            raise ScenarioError(source, "agents.headings", agents["headings"],
                                'no headings unless agents.model = "unicycle" (point masses '
                                "have none)")
        return None, None
    if not sim["batch"]:
        raise ScenarioError(source, "simulation.batch", False,
                            'true with agents.model = "unicycle" (robots are driven through '
                            "pymunk.batch)")
    if agents["velocities"] is not None:
        raise ScenarioError(source, "agents.velocities", agents["velocities"],
                            'no initial velocities with agents.model = "unicycle" (robots '
                            "start at rest)")
    if agents["headings"] is not None:
        headings = np.asarray(agents["headings"], dtype=float)
    else:
        headings = np.random.default_rng([sim["seed"], HEADING_STREAM]).uniform(
            -math.pi, math.pi, n)
    return UnicycleParams(agents["lookahead"], agents["wheelbase"],
                          agents["max_wheel_speed"]), headings


def check_control(ctl: dict, source: str, prefix: str = "control") -> None:
    """The cross-field constraint of a resolved ``[control]`` table."""
    if ctl["max_speed"] < ctl["cruise_speed"]:
        raise ScenarioError(source, f"{prefix}.max_speed", ctl["max_speed"],
                            f"at least control.cruise_speed = {ctl['cruise_speed']}")


def _pieces(data: dict, source: str) -> tuple[list[shapes.Circle], list[shapes.Wall]]:
    """The circles and walls of every shape section (:func:`pmform.scenario.shapes.pieces`),
    at most :data:`~pmform.scenario.schema.MAX_ITEMS` of each."""
    circles, walls = shapes.pieces(data, source)
    for what, items in (("circles", circles), ("walls", walls)):
        if len(items) > MAX_ITEMS:
            raise ScenarioError(source, ", ".join(f"[[{name}]]" for name in shapes.names()),
                                f"({len(items)} {what})", f"at most {MAX_ITEMS} {what} in all")
    return circles, walls


def _motion(circles: list[shapes.Circle]) -> tuple[np.ndarray, Paths | None]:
    """Which obstacles move, and their :class:`~pmform.motion.Paths` (None if none moves)."""
    moving = np.array([c.velocity is not None or c.path is not None for c in circles],
                      dtype=bool)
    if not moving.any():
        return moving, None
    chosen = [c for c, m in zip(circles, moving, strict=True) if m]
    return moving, Paths([[c.x, c.y] for c in chosen], [c.path or [] for c in chosen],
                         [c.velocity or [0.0, 0.0] for c in chosen])


def _walls(walls: list[shapes.Wall]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wall end points (W, 2) twice and half-thicknesses (W,)."""
    starts = np.array([w.a for w in walls], dtype=float).reshape(-1, 2)
    ends = np.array([w.b for w in walls], dtype=float).reshape(-1, 2)
    return starts, ends, np.array([w.radius for w in walls], dtype=float)


def _adjacency(spec: dict, n: int, positions: np.ndarray, leader: int | None,
               source: str) -> np.ndarray | sp.csr_array:
    kind = spec["kind"]
    if kind == "star" and spec["center"] >= n:
        raise ScenarioError(source, "graph.center", spec["center"], f"an agent index 0..{n - 1}")
    if kind == "knn" and spec["k"] >= n:
        raise ScenarioError(source, "graph.k", spec["k"], f"an integer in [1, {n - 1}] "
                            f"(agents.count - 1)")
    try:
        if kind == "adjacency":
            if spec["adjacency"] is None:
                raise ValueError("graph.kind = 'adjacency' needs graph.adjacency")
            matrix = graph.as_adjacency(spec["adjacency"])
            if matrix.shape != (n, n):
                raise ValueError(f"an {n} x {n} matrix (agents.count)")
            return matrix if leader is None else graph.with_leader(matrix, leader)
        if kind == "edges":
            if spec["edges"] is None:
                raise ValueError("graph.kind = 'edges' needs graph.edges")
            # dense as for the other kinds up to MAX_DENSE_GRAPH agents, sparse beyond
            matrix = graph.adjacency_from_edges(spec["edges"], n, sparse=n > MAX_DENSE_GRAPH)
            return matrix if leader is None else graph.with_leader(matrix, leader)
        return graph.build(kind, n, positions=positions, k=spec["k"] if kind == "knn" else None,
                           directed=spec["directed"], leader=leader, center=spec["center"])
    except ValueError as exc:
        field_name = kind if kind in ("adjacency", "edges") else "kind"
        raise ScenarioError(source, f"graph.{field_name}", spec[field_name], str(exc)) from None


def formation_offsets(spec: dict, n: int, leader: int | None, source: str,
                      prefix: str = "formation") -> np.ndarray:
    """Offsets h of a resolved ``[formation]`` table; errors name ``prefix.<key>``."""
    if spec["shape"] == "offsets" and spec["offsets"] is None:
        raise ScenarioError(source, f"{prefix}.offsets", None,
                            f'{n} [x, y] pairs when {prefix}.shape = "offsets"')
    if spec["offsets"] is not None and len(spec["offsets"]) != n:
        raise ScenarioError(source, f"{prefix}.offsets", spec["offsets"],
                            f"{n} [x, y] pairs (agents.count)")
    size = spec["size"]
    try:
        return formation.offsets(
            spec["shape"], n, size=tuple(size) if isinstance(size, list) else size,
            spacing=spec["spacing"], rotation=math.radians(spec["rotation"]), leader=leader,
            points=spec["offsets"])
    except ValueError as exc:
        raise ScenarioError(source, f"{prefix}.shape", spec["shape"], str(exc)) from None


def _slots(data: dict, positions: np.ndarray, offsets: np.ndarray,
           leader: int | None) -> np.ndarray:
    """Each agent's slot index by ``formation.assign`` (see
    :func:`pmform.core.formation.assign`); the leader keeps its own."""
    n, choice = len(positions), data["formation"]["assign"]
    if choice == "auto":
        random_start = data["agents"]["positions"] is None and data["agents"]["start"] == "box"
        choice = "nearest" if random_start and data["control"]["team_avoidance"] else "index"
    if choice == "index":
        return np.arange(n)
    return formation.assign(positions, offsets, fixed=leader)


def potential_params(spec: dict, source: str, prefix: str = "potential") -> PotentialParams:
    """The :class:`~pmform.potentials.PotentialParams` of a resolved ``[potential]`` table."""
    names = {f.name for f in fields(PotentialParams)} - {"options"}
    try:
        return PotentialParams(**{k: v for k, v in spec.items() if k in names},
                               options={k: v for k, v in spec.items() if k not in names})
    except ValueError as exc:
        raise ScenarioError(source, prefix, spec, str(exc)) from None


def _check_sizes(data: dict, source: str) -> None:
    """What the team size and the duration would cost, checked before anything is
    allocated: the step count, the recording, dense graphs (the per-agent lists' lengths are
    checked with the raw table)."""
    sim, agents = data["simulation"], data["agents"]
    n = agents["count"]
    steps = math.ceil(sim["duration"] / sim["dt"] - 1e-9)
    if steps > MAX_STEPS:
        raise ScenarioError(source, "simulation.duration", sim["duration"],
                            f"at most {MAX_STEPS:.0e} physics steps of simulation.dt = "
                            f"{sim['dt']} s (that is {MAX_STEPS * sim['dt']:.3g} s)")
    # 41 bytes per agent and sample; unicycles add a heading and two wheel speeds (24)
    per_agent = 41 + (24 if agents["model"] == "unicycle" else 0)
    recording = (steps // sim["record_every"] + 2) * n * per_agent
    if recording > MAX_RECORDING_BYTES:
        raise ScenarioError(source, "simulation.record_every", sim["record_every"],
                            f"a recording of at most {MAX_RECORDING_BYTES / 2**30:.0f} GiB "
                            f"(this one: {recording / 2**30:.3g} GiB for {n} agents over "
                            f"{steps} steps); record less often or shorten the duration")
    kind = data["graph"]["kind"]
    if kind in ("complete", "cycle", "path", "star") and n > MAX_DENSE_GRAPH:
        raise ScenarioError(source, "graph.kind", kind,
                            f'"knn" or "edges" for more than {MAX_DENSE_GRAPH} agents (a {kind} '
                            f"graph of {n} agents is a dense matrix of {8 * n * n / 2**30:.3g} "
                            "GiB)")


def _check_room(radius: np.ndarray, box: list, source: str) -> None:
    """Random starts need room: discs dropped at random jam near 55 % coverage, so more than
    half the box covered by agents is refused at once."""
    covered = math.pi * float(np.sum(radius ** 2))
    area = (box[2] - box[0]) * (box[3] - box[1])
    if covered > 0.5 * area:
        raise ScenarioError(source, "agents.box", box,
                            f"room for {len(radius)} non-overlapping agents: they cover "
                            f"{covered:.4g} m^2, more than half of the box's {area:.4g} m^2")


def _check_goal(data: dict, positions: np.ndarray, radius: np.ndarray, centers: np.ndarray,
                radii: np.ndarray, walls: tuple[np.ndarray, np.ndarray, np.ndarray],
                source: str) -> None:
    """The target lies outside every standing obstacle and wall, and within
    ``simulation.runaway_distance`` of every start (else the run would end as diverged at
    once)."""
    goal = np.array([data["goal"]["x"], data["goal"]["y"]])
    starts, ends, capsule_radii = capsules.as_capsules(centers, radii, walls)
    gap = capsules.pair_gaps(np.tile(goal, (len(capsule_radii), 1)),
                             np.zeros(len(capsule_radii)), starts, ends, capsule_radii)
    if gap.size and gap.min() < 0:
        j = int(np.argmin(gap))
        expected = (f"a target outside the obstacles (it lies inside one at "
                    f"{centers[j].tolist()}, radius {radii[j]})" if j < len(radii) else
                    f"a target outside the walls (it lies inside wall {j - len(radii)})")
        raise ScenarioError(source, "goal", goal.tolist(), expected)
    far = np.linalg.norm(positions - goal, axis=1)
    runaway = data["simulation"]["runaway_distance"]
    if far.max() >= runaway:
        i = int(np.argmax(far))
        raise ScenarioError(source, "goal", goal.tolist(),
                            f"a target within simulation.runaway_distance = {runaway} m of "
                            f"every start (agent {i} starts {far[i]:.4g} m away)")


def _check_start(positions: np.ndarray, radius: np.ndarray, centers: np.ndarray,
                 radii: np.ndarray, walls: tuple[np.ndarray, np.ndarray, np.ndarray],
                 source: str) -> None:
    """No agent starts inside an obstacle, a wall or another agent; O((N + C) log) through
    k-d trees of the starts and of the capsules' points (:func:`pmform.core.capsules.close_pairs`),
    in memory proportional to the pairs that overlap."""
    from scipy.spatial import cKDTree

    starts, ends, capsule_radii = capsules.as_capsules(centers, radii, walls)
    agent, capsule, gap = capsules.close_pairs(positions, radius, starts, ends, capsule_radii,
                                               0.0)
    if len(gap):
        worst = int(np.argmin(gap))                 # the deepest overlap
        i, j = int(agent[worst]), int(capsule[worst])
        if j < len(radii):
            what = (f"a start outside obstacle {j} (centre {centers[j].tolist()}, "
                    f"radius {radii[j]})")
        else:
            w = j - len(radii)
            what = (f"a start clear of wall {w} (from {walls[0][w].tolist()} to "
                    f"{walls[1][w].tolist()}, radius {walls[2][w]})")
        raise ScenarioError(source, f"agents.positions.{i}", positions[i].tolist(),
                            f"{what} for an agent of radius {radius[i]}")
    tree = cKDTree(positions)
    reach = float(radius.max())
    pairs = tree.query_pairs(2 * reach, output_type="ndarray")
    if len(pairs):
        i, k = pairs[:, 0], pairs[:, 1]
        gap = np.linalg.norm(positions[i] - positions[k], axis=1) - radius[i] - radius[k]
        if gap.min() < 0:
            worst = int(np.argmin(gap))
            a, b = sorted((int(i[worst]), int(k[worst])))
            raise ScenarioError(source, f"agents.positions.{a}", positions[a].tolist(),
                                f"a start that does not overlap agent {b} at "
                                f"{positions[b].tolist()}")


#: Candidates drawn, and screened against the obstacles and walls, per block in
#: :func:`_random_positions` (fewer when there are many obstacles and walls, so that a
#: block's candidate x obstacle table stays near a million entries).
_BLOCK = 4096

def _random_positions(n: int, radius: np.ndarray, box: list, centers: np.ndarray,
                      radii: np.ndarray, walls: tuple[np.ndarray, np.ndarray, np.ndarray],
                      seed: int, source: str) -> np.ndarray:
    """Seeded uniform positions inside ``box`` that overlap no obstacle, no wall and no other
    agent.

    The candidates are one stream of uniform draws: agent ``i`` takes the next candidate
    until one is clear of the obstacles, the walls and the agents ``0..i-1`` (at most 1000
    tries each). Each test is the exact comparison of the plain statement (a centre
    distance greater than the sum of the radii, a positive wall gap), made only where it can
    fail, so the positions are bit for bit those of testing every candidate against
    everything placed; the cost is O(N) for a box not crowded by much larger agents.

    - The draws come in blocks (:data:`_BLOCK`): one call for ``m`` points yields the same
      numbers, in the same order, as ``m`` calls for one.
    - A block is screened at once against every obstacle and wall with the largest agent
      radius: a candidate clear at that radius is clear at any smaller one (a rounded sum or
      difference is monotone in each term); only the others are tested with the agent's
      own radius.
    - Placed agents are kept in a uniform grid of cells wider than twice the largest
      radius (:class:`_Grid`); a candidate is compared with the agents of its cell and the
      eight around it, the only ones close enough to overlap it.
    """
    rng = np.random.default_rng(seed)
    low, high = np.array(box[:2]), np.array(box[2:])
    placed = np.empty((n, 2))
    reach = float(radius.max())
    grid = _Grid(reach, low, high)
    capsule_rows = capsules.as_capsules(centers, radii, walls)
    screens = len(capsule_rows[2])
    block = max(1, min(_BLOCK, _BLOCK * 256 // max(screens, 1)))
    points: list[list[float]] = []
    clear: list[bool] = []
    at = 0                                   # the next candidate of the block
    radius_of = radius.tolist()
    for i in range(n):
        r = radius_of[i]
        for _ in range(1000):
            if at == len(points):
                drawn = rng.uniform(low, high, size=(min(block, 16 + 2 * (n - i)), 2))
                points, clear, at = drawn.tolist(), _screen(drawn, capsule_rows, reach), 0
            x, y = points[at]
            surely_clear = clear[at]
            at += 1
            if not surely_clear and not _screen(np.array([[x, y]]), capsule_rows, r)[0]:
                continue
            if grid.clear(x, y, r):
                placed[i] = x, y
                grid.add(x, y, r)
                break
        else:
            raise ScenarioError(source, "agents.box", box,
                                f"room for {n} non-overlapping agents clear of the obstacles "
                                "and walls")
    return placed


def _screen(points: np.ndarray, capsule_rows: tuple[np.ndarray, np.ndarray, np.ndarray],
            reach: float) -> list[bool]:
    """Which of the candidate ``points`` (m, 2) are clear of every obstacle and wall (the
    capsules ``(starts, ends, radii)``) for an agent of radius ``reach``, computed element by
    element as for a single point."""
    starts, ends, radii = capsule_rows
    if not len(radii):
        return [True] * len(points)
    return np.all(wall_distance(points, starts, ends, radii, reach) > 0, axis=1).tolist()


class _Grid:
    """The placed agents in a uniform grid of square cells, for :func:`_random_positions`.

    A cell is a little wider than ``2 · reach`` (the largest sum of two radii): with the
    margin, two points whose cells are not neighbours are farther apart than that even as
    computed in floating point, so they cannot overlap.
    """

    def __init__(self, reach: float, low: np.ndarray, high: np.ndarray) -> None:
        self.x0, self.y0 = float(low[0]), float(low[1])
        self.cell = 2.0 * reach * (1.0 + 1e-9) + 1e-12 * float(np.max(high - low))
        self.cells: dict[tuple[int, int], list[tuple[float, float, float]]] = {}

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        return math.floor((x - self.x0) / self.cell), math.floor((y - self.y0) / self.cell)

    def clear(self, x: float, y: float, r: float) -> bool:
        """Whether a disc of radius ``r`` at ``(x, y)`` overlaps no placed agent: every
        centre distance is greater than the sum of the radii (computed as
        ``numpy.linalg.norm`` of the difference does)."""
        cx, cy = self._cell(x, y)
        cells = self.cells
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for qx, qy, qr in cells.get((gx, gy), ()):
                    dx, dy = qx - x, qy - y
                    if not math.sqrt(dx * dx + dy * dy) > qr + r:
                        return False
        return True

    def add(self, x: float, y: float, r: float) -> None:
        """Place a disc of radius ``r`` at ``(x, y)``."""
        self.cells.setdefault(self._cell(x, y), []).append((x, y, r))
