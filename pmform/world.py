"""The physical plant: a pymunk space holding the agents and obstacles.

This is the only module that imports pymunk. Agents are dynamic bodies with infinite moment
of inertia (point-mass double integrators, ``x'' = F / m``) carrying a circle shape; obstacles
are static circles. pymunk integrates the bodies and detects contacts; its collision callbacks
are the ground truth for "did avoidance avoid contact", recorded here as contact *episodes*.

State is read and forces are written for all agents at once through ``pymunk.batch`` (marked
experimental upstream), kept in :class:`BatchIO`; :class:`PerBodyIO` does the same one body at
a time and serves as the reference the batch adapter is tested against bit for bit.

Examples
--------
>>> import numpy as np
>>> w = World(np.array([[0.0, 0.0]]), radius=1.0, mass=2.0)
>>> w.apply_accelerations(np.array([[1.0, 0.0]]))
>>> w.step(0.5)
>>> x, v = w.state()
>>> float(v[0, 0])   # semi-implicit Euler: v += a * dt, then x moves on the next step
0.5
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch

AGENT = 1
"""Collision type of agent shapes."""
OBSTACLE = 2
"""Collision type of obstacle shapes."""

AGENT_OBSTACLE = "agent-obstacle"
AGENT_AGENT = "agent-agent"
CONTACT_KINDS = (AGENT_OBSTACLE, AGENT_AGENT)


@dataclass
class ContactEpisode:
    """One uninterrupted contact between an agent and an obstacle or another agent.

    Attributes
    ----------
    kind : str
        ``"agent-obstacle"`` or ``"agent-agent"``.
    a, b : int
        Agent index; obstacle index (agent-obstacle) or the other agent's index, with
        ``a < b`` (agent-agent).
    begin, end : float
        Simulation time of the step in which the shapes started and stopped touching; ``end``
        is ``nan`` when the run stopped during the contact.
    x, y : float
        First contact point (world coordinates, on the agent's surface).
    peak_impulse : float
        Largest ``|total_impulse|`` pymunk applied in one step of the episode (N·s).
    max_depth : float
        Deepest penetration seen during the episode (m, positive when overlapping).
    """

    kind: str
    a: int
    b: int
    begin: float
    end: float = float("nan")
    x: float = float("nan")
    y: float = float("nan")
    peak_impulse: float = 0.0
    max_depth: float = 0.0


class ContactRecorder:
    """Turns pymunk's begin / post_solve / separate callbacks into :class:`ContactEpisode`.

    ``begin`` and ``separate`` come in balanced pairs per touching shape pair, so one
    episode opens at ``begin`` and closes at ``separate``; impulse and depth are read in
    ``post_solve`` (the contact point set cannot be read in ``separate``).
    """

    def __init__(self, space: pymunk.Space, labels: dict[pymunk.Shape, tuple[int, int]]):
        self.episodes: list[ContactEpisode] = []
        self._open: dict[tuple[str, int, int], ContactEpisode] = {}
        self._labels = labels
        self.time = 0.0
        for type_b in (OBSTACLE, AGENT):
            space.on_collision(
                AGENT, type_b, begin=self._begin, post_solve=self._post_solve,
                separate=self._separate,
            )

    def _key(self, arbiter: pymunk.Arbiter) -> tuple[str, int, int]:
        shape_a, shape_b = arbiter.shapes
        type_a, a = self._labels[shape_a]
        type_b, b = self._labels[shape_b]
        if type_b == OBSTACLE:
            return AGENT_OBSTACLE, a, b
        if type_a == OBSTACLE:
            return AGENT_OBSTACLE, b, a
        return AGENT_AGENT, min(a, b), max(a, b)

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        key = self._key(arbiter)
        episode = ContactEpisode(key[0], key[1], key[2], begin=self.time)
        points = arbiter.contact_point_set.points
        if points:
            episode.x, episode.y = points[0].point_a
        self._open[key] = episode
        self.episodes.append(episode)

    def _post_solve(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        episode = self._open.get(self._key(arbiter))
        if episode is None:
            return
        episode.peak_impulse = max(episode.peak_impulse, abs(arbiter.total_impulse))
        for point in arbiter.contact_point_set.points:
            episode.max_depth = max(episode.max_depth, -point.distance)

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        episode = self._open.pop(self._key(arbiter), None)
        if episode is not None:
            episode.end = self.time


class PerBodyIO:
    """Reads state and writes forces one ``pymunk.Body`` at a time (the reference path)."""

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body]):
        self._bodies = bodies

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        x = np.array([tuple(b.position) for b in self._bodies], dtype=float).reshape(-1, 2)
        v = np.array([tuple(b.velocity) for b in self._bodies], dtype=float).reshape(-1, 2)
        return x, v

    def set_forces(self, forces: np.ndarray) -> None:
        for body, (fx, fy) in zip(self._bodies, forces.tolist(), strict=True):
            body.force = fx, fy


class BatchIO:
    """Reads state and writes forces for all bodies at once through ``pymunk.batch``.

    Batch rows come in Chipmunk's internal order (not ``space.bodies`` order) and include
    bodies that are not agents (``space.static_body`` once obstacle shapes hang on it), so
    the row of every agent is looked up once by ``BODY_ID``. Get and set use separate
    buffers; the force buffer is a NumPy array shared with pymunk, so writing forces is an
    in-place array assignment followed by one ``set_space_bodies`` call.
    """

    _STATE = pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY
    _FORCE = pymunk.batch.BodyFields.FORCE

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body]):
        self._space = space
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID, ids)
        row_of_id = {body_id: row for row, body_id in
                     enumerate(memoryview(ids.int_buf()).cast("P"))}
        self._rows = np.array([row_of_id[b.id] for b in bodies], dtype=np.intp)
        self._state_buffer = pymunk.batch.Buffer()
        self._force_rows = np.zeros((len(row_of_id), 2))
        self._force_buffer = pymunk.batch.Buffer()
        self._force_buffer.set_float_buf(self._force_rows)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        self._state_buffer.clear()
        pymunk.batch.get_space_bodies(self._space, self._STATE, self._state_buffer)
        rows = np.frombuffer(self._state_buffer.float_buf(), dtype=float).reshape(-1, 4)
        mine = np.take(rows, self._rows, axis=0)
        return mine[:, 0:2], mine[:, 2:4]

    def set_forces(self, forces: np.ndarray) -> None:
        self._force_rows[self._rows] = forces
        pymunk.batch.set_space_bodies(self._space, self._FORCE, self._force_buffer)


class World:
    """A pymunk space with N agents and M static circular obstacles.

    Parameters
    ----------
    positions : (N, 2) array
        Initial agent positions (m).
    velocities : (N, 2) array, optional
        Initial agent velocities (m/s); zero by default.
    radius, mass : float or (N,) array
        Agent radii (m) and masses (kg).
    obstacle_centers : (M, 2) array, optional
    obstacle_radii : (M,) array, optional
    elasticity, friction : float
        Contact material of every shape (pymunk multiplies the two shapes' values).
    batch : bool
        Use :class:`BatchIO` (default) or the per-body reference :class:`PerBodyIO`.
    """

    def __init__(self, positions, velocities=None, *, radius=1.0, mass=1.0,
                 obstacle_centers=None, obstacle_radii=None, elasticity=0.5, friction=0.0,
                 batch=True):
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        n = len(positions)
        velocities = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float)
        self.radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
        self.mass = np.broadcast_to(np.asarray(mass, dtype=float), (n,)).copy()
        self.space = pymunk.Space()
        self.space.gravity = 0.0, 0.0
        self.time = 0.0
        labels: dict[pymunk.Shape, tuple[int, int]] = {}

        self.bodies: list[pymunk.Body] = []
        for i in range(n):
            body = pymunk.Body(self.mass[i], float("inf"))
            body.position = tuple(positions[i])
            body.velocity = tuple(velocities[i])
            shape = pymunk.Circle(body, self.radius[i])
            shape.collision_type = AGENT
            shape.elasticity, shape.friction = elasticity, friction
            self.space.add(body, shape)
            self.bodies.append(body)
            labels[shape] = (AGENT, i)

        centers = np.zeros((0, 2)) if obstacle_centers is None else np.asarray(
            obstacle_centers, dtype=float).reshape(-1, 2)
        radii = np.zeros(0) if obstacle_radii is None else np.asarray(obstacle_radii, float)
        for j, (center, r) in enumerate(zip(centers, radii, strict=True)):
            shape = pymunk.Circle(self.space.static_body, float(r), offset=tuple(center))
            shape.collision_type = OBSTACLE
            shape.elasticity, shape.friction = elasticity, friction
            self.space.add(shape)
            labels[shape] = (OBSTACLE, j)

        self.contacts = ContactRecorder(self.space, labels)
        self._io = (BatchIO if batch else PerBodyIO)(self.space, self.bodies)
        self._forces = np.zeros((n, 2))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the agents, two (N, 2) arrays."""
        return self._io.state()

    def apply_accelerations(self, accelerations: np.ndarray) -> None:
        """Hold ``force = mass · u`` on every agent until the next call (zero-order hold).

        pymunk clears forces after each step; :meth:`step` writes the held forces again
        before every physics step.
        """
        np.multiply(accelerations, self.mass[:, None], out=self._forces)

    def step(self, dt: float) -> None:
        """Advance the physics by one step of ``dt`` seconds under the held forces."""
        self._io.set_forces(self._forces)
        self.time += dt
        self.contacts.time = self.time
        self.space.step(dt)
