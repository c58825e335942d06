"""The physical plant: a pymunk space holding the agents and obstacles.

This is the only module that imports pymunk. Agents are dynamic bodies with infinite moment
of inertia (point-mass double integrators, ``x'' = F / m``) carrying a circle shape, or
differential-drive robots with a heading (:class:`UnicycleIO`, :mod:`pmform.sim.unicycle`);
obstacles are static circles, or circles on kinematic bodies when they move (a kinematic body
follows the velocity it is given and pushes agents with infinite mass); walls are static
segments.
pymunk integrates the bodies and detects contacts, the ground truth for "did avoidance avoid
contact", recorded here as contact *episodes*: by default from one ``pymunk.batch`` read of
all arbiters after each step (:class:`BatchContactRecorder`), or from Python collision
callbacks per contact (:class:`ContactRecorder`, the reference it is tested against).

State is read and forces are written for all agents at once with the calls of
``pymunk.batch`` (marked experimental upstream), made from compiled code
(:func:`pmform.sim.kernels.read_state`, :func:`~pmform.sim.kernels.write_forces`), kept in
:class:`BatchIO`; :class:`PerBodyIO` does the same one body at a time and serves as the
reference the batch adapter is tested against bit for bit.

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

import contextlib
import functools
import gc
import operator
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np
import pymunk
import pymunk.batch
from numpy.typing import ArrayLike
from pymunk._chipmunk import ffi, lib

from ..core.contacts import AGENT_AGENT, AGENT_OBSTACLE, AGENT_WALL, ContactEpisode
from ..core.unicycle import UnicycleParams
from . import kernels, unicycle
from .arbiters import OpenPairs, obstacle_code, wall_code

AGENT = 1
"""Collision type of agent shapes."""
OBSTACLE = 2
"""Collision type of obstacle shapes (standing or moving)."""
WALL = 3
"""Collision type of wall segments."""

_KIND_OF = {OBSTACLE: AGENT_OBSTACLE, WALL: AGENT_WALL}

CONTACT_RECORDERS = ("batch", "callbacks")
"""How :class:`World` records contact episodes: :class:`BatchContactRecorder` (the default)
or :class:`ContactRecorder` (Python callbacks per contact, the reference)."""


class ContactRecorder:
    """Turns pymunk's begin / post_solve / separate callbacks into :class:`ContactEpisode`.

    ``begin`` and ``separate`` come in balanced pairs per touching shape pair, so one
    episode opens at ``begin`` and closes at ``separate``; impulse and depth are read in
    ``post_solve`` (the contact point set cannot be read in ``separate``). Removing a shape
    from the space calls ``separate`` for its contacts, so an obstacle removed while touching
    closes its episodes at that moment.
    """

    def __init__(self, space: pymunk.Space,
                 labels: dict[pymunk.Shape, tuple[int, int]]) -> None:
        self.episodes: list[ContactEpisode] = []
        self._open: dict[tuple[str, int, int], ContactEpisode] = {}
        self.labels = labels
        self.time = 0.0
        for type_b in (OBSTACLE, AGENT, WALL):
            space.on_collision(
                AGENT, type_b, begin=self._begin, post_solve=self._post_solve,
                separate=self._separate,
            )

    def _key(self, arbiter: pymunk.Arbiter) -> tuple[str, int, int]:
        shape_a, shape_b = arbiter.shapes
        (type_a, a), (type_b, b) = self.labels[shape_a], self.labels[shape_b]
        if type_a != AGENT:
            (type_a, a), (type_b, b) = (type_b, b), (type_a, a)
        if type_b == AGENT:
            return AGENT_AGENT, min(a, b), max(a, b)
        return _KIND_OF[type_b], a, b

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        key = self._key(arbiter)
        episode = ContactEpisode(key[0], key[1], key[2], begin=self.time)
        points = arbiter.contact_point_set.points
        if points:
            episode.x, episode.y = points[0].point_a
        self._open[key] = episode
        self.episodes.append(episode)

    def _post_solve(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        episode = self._open.get(self._key(arbiter))
        if episode is None:
            return
        episode.peak_impulse = max(episode.peak_impulse, abs(arbiter.total_impulse))
        for point in arbiter.contact_point_set.points:
            episode.max_depth = max(episode.max_depth, -point.distance)

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        episode = self._open.pop(self._key(arbiter), None)
        if episode is not None:
            episode.end = self.time

    def bind(self, agents: Sequence[pymunk.Body],
             others: Iterable[tuple[pymunk.Body, int, int]]) -> None:
        """Nothing to do: callbacks name shapes through ``labels``."""

    def record(self) -> None:
        """Nothing to do after a step: the callbacks ran inside it."""

    def remove(self, kind: int, index: int) -> None:
        """Nothing to do: removing the shape calls ``separate`` for its contacts."""


class BatchContactRecorder:
    """Contact episodes from one ``pymunk.batch.get_space_arbiters`` read after each step.

    Gives the episodes of :class:`ContactRecorder`, field for field, bit for bit and in the
    same list order, without a Python call per touching pair and step:

    * after each step the rows of all arbiters (body ids, contact count, total impulse,
      normal, contact points) are compared with the pairs touching after the previous step
      in one compiled pass (:func:`pmform.sim.arbiters.diff_arbiters`): a pair touching now
      (contact count > 0) and not before has begun; a pair touching before and not now ends
      at this step's time, where ``separate`` closes it; every touching pair updates
      ``max_depth`` and ``peak_impulse`` as ``post_solve`` does (``max(-distance)`` over its
      contact points with ``distance = (point_b - point_a) · normal``, and
      ``max |total_impulse|`` with the norm of ``Vec2d.length``), written into the episode
      when they grow, so the episodes are up to date after every step;
    * a ``begin`` callback still opens each episode (kind, indices, ``begin`` = this step's
      time), once per episode: the arbiter rows come in the order of Chipmunk's arbiter hash
      set, hashed from shape addresses and so different from run to run, while the episode
      list is in the order in which pymunk detects new contacts, which only ``begin`` sees.
      The first contact point ``x, y`` (on the agent's surface) comes from the rows;
    * removing an obstacle (:meth:`remove`) ends its open episodes at that moment, as
      ``separate`` does when a shape leaves the space;
    * a step after which nothing touched and in which nothing began reads nothing.

    Bodies are told apart by ``Body.id``, so every obstacle and wall has a body of its own
    (:class:`World` gives them one). The rows give contact points in Chipmunk's order of the
    two shapes, and body ids in the order the arbiter's ``swapped`` flag makes; no handler
    is registered with a non-agent collision type first, so an agent's arbiter is never
    swapped and the two orders agree.
    """

    _FIELD_ORDER = (pymunk.batch.ArbiterFields.BODY_A_ID, pymunk.batch.ArbiterFields.BODY_B_ID,
                    pymunk.batch.ArbiterFields.CONTACT_COUNT,
                    pymunk.batch.ArbiterFields.TOTAL_IMPULSE,
                    pymunk.batch.ArbiterFields.NORMAL, pymunk.batch.ArbiterFields.POINT_A_1,
                    pymunk.batch.ArbiterFields.POINT_B_1, pymunk.batch.ArbiterFields.POINT_A_2,
                    pymunk.batch.ArbiterFields.POINT_B_2)
    """The fields read, in the column order :func:`pmform.sim.arbiters.diff_arbiters`
    takes their offsets."""
    _FIELDS = functools.reduce(operator.or_, _FIELD_ORDER)

    def __init__(self, space: pymunk.Space,
                 labels: dict[pymunk.Shape, tuple[int, int]]) -> None:
        self.episodes: list[ContactEpisode] = []
        self.labels = labels
        self.time = 0.0
        self._space = space
        self._buffer = pymunk.batch.Buffer()
        layout = pymunk.batch.get_arbiter_layout(self._FIELDS)
        self._strides = layout.int_stride, layout.float_stride
        self._cols = np.array([layout[f][0] for f in self._FIELD_ORDER], dtype=np.int64)
        self._pairs: OpenPairs | None = None
        self._agent_ids = np.zeros(0, dtype=np.int64)
        self._begun: dict[tuple[int, int], ContactEpisode] = {}
        self._slot_episode: list[ContactEpisode | None] = []
        self._touching = 0
        self.begun_count = np.zeros(1, dtype=np.int64)
        """Episodes opened so far: the compiled substeps, which step the space themselves
        (:mod:`pmform.sim.substeps`), see a contact begin by this count."""
        for type_b in (OBSTACLE, AGENT, WALL):
            space.on_collision(AGENT, type_b, begin=self._begin)

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        """Open the episode of a pair that started touching in this step (its point, depth
        and impulse come from the rows read after the step)."""
        shape_a, shape_b = arbiter.shapes
        (type_a, a), (type_b, b) = self.labels[shape_a], self.labels[shape_b]
        if type_a != AGENT:
            (type_a, a), (type_b, b) = (type_b, b), (type_a, a)
        if type_b == AGENT:
            a, b = min(a, b), max(a, b)
            kind, other = AGENT_AGENT, b
        elif type_b == OBSTACLE:
            kind, other = AGENT_OBSTACLE, obstacle_code(len(self._agent_ids), b)
        else:
            kind, other = AGENT_WALL, wall_code(len(self._agent_ids), b)
        episode = ContactEpisode(kind, a, b, begin=self.time)
        self.episodes.append(episode)
        self._begun[a, other] = episode
        self.begun_count[0] += 1

    @property
    def quiet(self) -> bool:
        """Whether nothing touches and nothing has begun since the last :meth:`record`: then
        :meth:`record` has nothing to read until a ``begin`` callback runs."""
        return not self._touching and not self._begun

    def begun_at(self, time: float) -> None:
        """The episodes begun since the last :meth:`record` began at ``time``, and so does
        anything recorded from now on: for steps taken by the compiled substeps
        (:mod:`pmform.sim.substeps`), during which ``time`` was not kept here."""
        self.time = time
        for episode in self._begun.values():
            episode.begin = time

    def bind(self, agents: Sequence[pymunk.Body],
             others: Iterable[tuple[pymunk.Body, int, int]]) -> None:
        """Know bodies by id from now on: ``agents[i]`` is agent ``i`` (read at the first
        call), each ``(body, kind, index)`` of ``others`` obstacle or wall ``index``."""
        if self._pairs is None:
            self._agent_ids = np.array([body.id for body in agents], dtype=np.int64)
            self._pairs = OpenPairs(len(self._agent_ids), self._cols)
        n = len(self._agent_ids)
        others = list(others)
        ids = np.array([body.id for body, _, _ in others], dtype=np.int64)
        codes = np.array([obstacle_code(n, j) if kind == OBSTACLE else wall_code(n, j)
                          for _, kind, j in others], dtype=np.int64)
        self._pairs.bind(np.concatenate([self._agent_ids, ids]),
                         np.concatenate([np.arange(n), codes]))

    def record(self) -> None:
        """Read all arbiters of the step just taken and bring the episodes up to date."""
        if not self._touching and not self._begun:
            return
        buffer = self._buffer
        buffer.clear()
        pymunk.batch.get_space_arbiters(self._space, self._FIELDS, buffer)
        int_stride, float_stride = self._strides
        ints = np.frombuffer(buffer.int_buf(), dtype=np.int64).reshape(-1, int_stride)
        floats = np.frombuffer(buffer.float_buf(), dtype=float).reshape(-1, float_stride)
        pairs = self._pairs
        new, new_xy, changed, values, closed = pairs.update(ints, floats)
        episodes = self._slot_episode
        if len(episodes) < pairs.size:
            episodes.extend([None] * (pairs.size - len(episodes)))
        begun = self._begun
        if len(new):
            for (slot, a, other), (x, y) in zip(new.tolist(), new_xy.tolist(), strict=True):
                episode = begun.pop((a, other), None)     # None: begin was not ours
                if episode is not None:
                    episode.x, episode.y = x, y
                episodes[slot] = episode
        if begun:
            raise RuntimeError(f"pymunk began contacts {sorted(begun)} that its arbiters do "
                               "not show as touching")
        if len(changed):
            for slot, (peak, depth) in zip(changed[:, 0].tolist(), values.tolist(),
                                           strict=True):
                episode = episodes[slot]
                if episode is not None:
                    episode.peak_impulse, episode.max_depth = peak, depth
        if len(closed):
            self._close(closed)
        self._touching = pairs.size - int(pairs.counters[0])

    def _close(self, slots: np.ndarray) -> None:
        """End the episodes of ``slots`` now."""
        episodes = self._slot_episode
        for slot in slots.tolist():
            episode = episodes[slot]
            if episode is not None:
                episode.end = self.time
                episodes[slot] = None

    def remove(self, kind: int, index: int) -> None:
        """Obstacle ``index`` leaves the space: its open episodes end now."""
        pairs = self._pairs
        self._close(pairs.close(obstacle_code(len(self._agent_ids), index)))
        self._touching = pairs.size - int(pairs.counters[0])


class PerBodyIO:
    """Reads state and writes forces one ``pymunk.Body`` at a time (the reference path)."""

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body]) -> None:
        self._bodies = bodies

    def state(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x[:] = np.array([tuple(b.position) for b in self._bodies], dtype=float).reshape(-1, 2)
        v[:] = np.array([tuple(b.velocity) for b in self._bodies], dtype=float).reshape(-1, 2)
        return x, v

    def hold_forces(self, forces: np.ndarray) -> None:
        self._held = forces.tolist()

    def push_forces(self) -> None:
        for body, (fx, fy) in zip(self._bodies, self._held, strict=True):
            body.force = fx, fy


def _address(cdata: Any) -> int:
    """The address of a CFFI pointer or function, as an integer."""
    return int(ffi.cast("uintptr_t", cdata))


class DirectSteps:
    """What compiled code needs to write a space's forces, read its state and step it:
    Chipmunk's entry points and the batch buffers of a :class:`BatchIO` as integers and
    NumPy views (:func:`pmform.sim.kernels.write_forces`, :func:`~pmform.sim.kernels.read_state`
    and :func:`~pmform.sim.kernels.space_step`).

    ``pymunk.batch.set_space_bodies`` is one call of ``cpSpaceEachBody`` with pymunk's set
    iterator over the force buffer, whose ``num`` is its cursor (reset to 0 and put back
    around the call); ``get_space_bodies`` the same with the get iterator, which appends to
    the state buffer from ``num = 0``; ``Space.step`` calls ``cpSpaceStep`` (and, after it,
    what waits to be added or removed: :meth:`World.direct_steps`). Compiled code makes the
    same calls with the same data through these, so the bodies get the same forces and give
    the same state, bit for bit.

    Attributes
    ----------
    handles : (8,) uint64 array
        Addresses: the ``cpSpace``; pymunk's set iterator and its ``pmBatchedData`` (the
        force buffer); its get iterator and its data (the state buffer); the state buffer's
        rows now (they move only if the buffer grows, which a read of the same bodies never
        makes it do); the functions ``cpSpaceStep(space, dt)`` and
        ``cpSpaceEachBody(space, iterator, data)``.
    set_count, get_count : (2,) int32 arrays
        Views of the force and state buffers' ``(num, max)``.
    force_count : int
        The force buffer's ``num`` to put back after a write.
    get_buffer : (2,) uint64 array
        A view of the state buffer's header; entry 1 is the address of its rows.
    rows : (B, 4) array
        The state buffer's rows ``(x, y, vx, vy)``, one per body of the space.
    agent_rows : (N,) intp array
        The row of each agent.
    """

    def __init__(self, space: pymunk.Space, io: BatchIO) -> None:
        sized = io._state_buffer                        # a first read sizes the rows
        pymunk.batch.get_space_bodies(space, io._STATE, sized)
        self._keep = []                     # CFFI objects that must outlive the integers
        self.set_count = self._view(io._force_buffer._float_arr, np.int32)[:2]
        self.get_count = self._view(io._state_buffer._float_arr, np.int32)[:2]
        self.force_count = int(self.set_count[0])
        self.get_buffer = self._view(io._state_buffer._float_arr, np.uint64)
        self.handles = np.array([
            _address(space._space),
            _address(ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")),
            self._batched_data(io._FORCE, io._force_buffer),
            _address(ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")),
            self._batched_data(io._STATE, io._state_buffer), self.get_buffer[1],
            _address(ffi.addressof(lib, "cpSpaceStep")),
            _address(ffi.addressof(lib, "cpSpaceEachBody"))], dtype=np.uint64)
        float_arr = io._state_buffer._float_arr
        self.rows = np.frombuffer(ffi.buffer(float_arr.arr, 8 * float_arr.num),
                                  dtype=float).reshape(-1, 4)
        self.agent_rows = io._rows

    def _batched_data(self, fields: pymunk.batch.BodyFields,
                      buffer: pymunk.batch.Buffer) -> int:
        data = ffi.new("pmBatchedData *")
        data.fields = fields.value
        data.floatArray = buffer._float_arr
        data.intArray = buffer._int_arr
        self._keep.append((data, buffer))
        return _address(data)

    @staticmethod
    def _view(array: Any, dtype: type) -> np.ndarray:
        """A writable view of a pymunk batch array's header ``{int num, max; double *arr}``."""
        return np.frombuffer(ffi.buffer(array, ffi.sizeof("pmFloatArray")), dtype=dtype)


class BatchIO:
    """Reads state and writes forces for all bodies at once through ``pymunk.batch``.

    Batch rows come in Chipmunk's internal order (not ``space.bodies`` order) and include
    bodies that are not agents (the static and kinematic bodies of obstacles and walls), so
    the row of every agent is looked up once by ``BODY_ID``. Get and set use separate
    buffers; the force buffer is a NumPy array shared with pymunk: new forces are an in-place
    assignment to its rows once per control period (:meth:`hold_forces`), and each step
    writes them with one ``set_space_bodies`` (:meth:`push_forces`). Both calls are made
    from compiled code through :attr:`direct` (:func:`pmform.sim.kernels.read_state`,
    :func:`~pmform.sim.kernels.write_forces`), the same calls with the same buffers, without
    pymunk's few microseconds of Python around each.
    """

    _STATE = pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY
    _FORCE = pymunk.batch.BodyFields.FORCE

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body]) -> None:
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID, ids)
        row_of_id = {body_id: row for row, body_id in
                     enumerate(memoryview(ids.int_buf()).cast("P"))}
        self._rows = np.array([row_of_id[b.id] for b in bodies], dtype=np.intp)
        first = int(self._rows[0]) if len(self._rows) else 0
        self._held_rows: slice | np.ndarray = (   # the agents' rows as a block, where they are
            slice(first, first + len(self._rows))
            if np.array_equal(self._rows, np.arange(first, first + len(self._rows)))
            else self._rows)
        self._state_buffer = pymunk.batch.Buffer()
        self._force_rows = np.zeros((len(row_of_id), 2))
        self._force_buffer = pymunk.batch.Buffer()
        self._force_buffer.set_float_buf(self._force_rows)
        self.direct = direct = DirectSteps(space, self)
        self._read = (direct.handles, direct.get_count, direct.get_buffer, direct.rows,
                      direct.agent_rows)
        self._write = direct.handles, direct.set_count, direct.force_count

    def state(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kernels.read_state(*self._read, x, v)
        return x, v

    def hold_forces(self, forces: np.ndarray) -> None:
        """Forces to write before every step from now on (into the shared buffer's rows: a
        copy into one block where the agents' rows follow one another, as when they were
        added first, else a scatter)."""
        self._force_rows[self._held_rows] = forces

    def push_forces(self) -> None:
        """Write the held forces to pymunk (which clears them after each step)."""
        kernels.write_forces(*self._write)


class UnicycleIO:
    """State and drive of unicycle robots for all bodies at once through ``pymunk.batch``.

    After each step one read of every body's angle, position, velocity and turn rate gives
    the robots' state (:func:`pmform.sim.unicycle.read_state`): the velocity along the
    heading only, and within the wheel-speed limit. Before each step one write sets the
    robots' forces and torques (:func:`pmform.sim.unicycle.drive`) for the held
    accelerations of their points ahead; each force leaves the body's velocity along the
    heading it has then, so a body carries no sideways velocity into its next move (wheels
    that do not slip). When a contact has left some (more than
    :data:`pmform.sim.unicycle.SLIP_TOLERANCE`), or pushed a robot beyond its wheels' limit,
    the read writes every body's velocity back at once (the robots' corrected: the impulse
    ``-m (v·n) n`` of the wheels; the others' as they are). The buffers written are NumPy
    arrays shared with pymunk, as :class:`BatchIO`'s.

    Parameters
    ----------
    space : pymunk.Space
    bodies : list of pymunk.Body
        The robots, in agent order.
    params : pmform.core.unicycle.UnicycleParams
    dt : float
        The physics step, for the velocity of the points ahead (eq. U2).
    """

    _STATE = (pymunk.batch.BodyFields.ANGLE | pymunk.batch.BodyFields.POSITION
              | pymunk.batch.BodyFields.VELOCITY | pymunk.batch.BodyFields.ANGULAR_VELOCITY)
    _VELOCITY = pymunk.batch.BodyFields.VELOCITY | pymunk.batch.BodyFields.ANGULAR_VELOCITY
    _DRIVE = pymunk.batch.BodyFields.FORCE | pymunk.batch.BodyFields.TORQUE

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body], params: UnicycleParams,
                 dt: float) -> None:
        self._space, self.params, self.dt = space, params, dt
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID, ids)
        row_of_id = {body_id: row for row, body_id in
                     enumerate(memoryview(ids.int_buf()).cast("P"))}
        self._rows = np.array([row_of_id[b.id] for b in bodies], dtype=np.intp)
        n = len(bodies)
        self.mass = np.array([b.mass for b in bodies], dtype=float)
        self.inertia = np.array([b.moment for b in bodies], dtype=float)
        self.points, self.point_velocities = np.zeros((n, 2)), np.zeros((n, 2))
        self.motion = np.zeros((n, 11))
        """Per robot: heading, forward speed, turn rate; cos and sin of the heading now and
        after the next step; the body's velocity and turn rate; the heading after the next
        step (nan: none foreseen yet) (:func:`pmform.sim.unicycle.read_state`)."""
        self.motion[:, 10] = np.nan
        self.heading, self.speed, self.turn_rate = (self.motion[:, k] for k in range(3))
        self.wheel_speeds = np.zeros((n, 2))
        self.corrections = 0
        """Steps after which a velocity was written back (contacts)."""
        self._state_buffer = pymunk.batch.Buffer()
        self._velocity_rows = np.zeros((len(row_of_id), 3))
        self._velocity_buffer = pymunk.batch.Buffer()
        self._velocity_buffer.set_float_buf(self._velocity_rows)
        self._drive_rows = np.zeros((len(row_of_id), 3))
        self._drive_buffer = pymunk.batch.Buffer()
        self._drive_buffer.set_float_buf(self._drive_rows)
        self.state(np.empty((n, 2)), np.empty((n, 2)))   # the points ahead are known at once

    def state(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        buffer = self._state_buffer
        buffer.clear()
        pymunk.batch.get_space_bodies(self._space, self._STATE, buffer)
        rows = np.frombuffer(buffer.float_buf(), dtype=float).reshape(-1, 6)
        p = self.params
        if unicycle.read_state(rows, self._rows, p.lookahead, p.wheelbase, p.max_wheel_speed,
                               self.dt, x, v, self.points, self.point_velocities,
                               self.motion, self.wheel_speeds):
            unicycle.velocity_rows(rows, self._rows, v, self.motion, self._velocity_rows)
            pymunk.batch.set_space_bodies(self._space, self._VELOCITY, self._velocity_buffer)
            self.corrections += 1
        self._read = True
        return x, v

    def hold_forces(self, accelerations: np.ndarray) -> None:
        """Accelerations (N, 2) of the points ahead to drive the robots by from now on (the
        array is read at every step)."""
        self._held = accelerations

    def push_forces(self) -> None:
        """Drive the robots for one step so that their points ahead accelerate by the held
        accelerations, as far as the wheels allow."""
        if not self._read:                   # a step without a state read since the last
            self.state(np.empty_like(self.points), np.empty_like(self.points))
        p = self.params
        unicycle.drive(self._held, self._rows, self.mass, self.inertia, self.motion,
                       self.point_velocities, p.lookahead, p.wheelbase, p.max_wheel_speed,
                       self.dt, self._drive_rows)
        pymunk.batch.set_space_bodies(self._space, self._DRIVE, self._drive_buffer)
        self._read = False

    def control_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The points ahead and their velocities (eq. U1, U2) of the last state read, as new
        arrays (neighbour lists know a state by its array)."""
        return self.points.copy(), self.point_velocities.copy()


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector (if it runs) for the block."""
    running = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if running:
            gc.enable()


def _write_start(space: pymunk.Space, bodies: list[pymunk.Body], positions: np.ndarray,
                 velocities: np.ndarray) -> None:
    """Set the position and velocity of ``bodies`` (already in ``space``) to the rows of
    ``positions`` and ``velocities`` in one ``pymunk.batch`` call; any other body of the space
    is written back as it is."""
    fields = BatchIO._STATE
    ids = pymunk.batch.Buffer()
    pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID, ids)
    row_of_id = {body_id: row for row, body_id in enumerate(memoryview(ids.int_buf()).cast("P"))}
    rows = np.array([row_of_id[b.id] for b in bodies], dtype=np.intp)
    current = pymunk.batch.Buffer()
    pymunk.batch.get_space_bodies(space, fields, current)
    state = np.frombuffer(current.float_buf(), dtype=float).reshape(-1, 4).copy()
    state[rows, :2] = positions
    state[rows, 2:] = velocities
    buffer = pymunk.batch.Buffer()
    buffer.set_float_buf(state)
    pymunk.batch.set_space_bodies(space, fields, buffer)


class World:
    """A pymunk space with N agents, M circular obstacles and W walls.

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
    obstacle_moving : (M,) bool array, optional
        Obstacles on kinematic bodies, moved by :meth:`set_obstacle_velocities`; the others
        are static circles.
    walls : tuple of (starts, ends, radii), optional
        Static segments from ``starts[w]`` to ``ends[w]`` (each (W, 2)) of radius
        ``radii[w]`` (half-thickness).
    elasticity, friction : float
        Contact material of every shape (pymunk multiplies the two shapes' values).
    batch : bool
        Use :class:`BatchIO` (default) or the per-body reference :class:`PerBodyIO`.
    contacts : {"batch", "callbacks"}
        Record contact episodes with :class:`BatchContactRecorder` (default) or with the
        per-contact callbacks of :class:`ContactRecorder`; both give the same episodes.
    unicycle : pmform.core.unicycle.UnicycleParams, optional
        Make the agents differential-drive robots (:class:`UnicycleIO`, batch only): bodies
        with the moment of inertia of a uniform disc, ``m R² / 2``, starting at
        ``headings`` (radians, zero by default), whose accelerations given to
        :meth:`apply_accelerations` are those of their points ahead; ``dt`` is the physics
        step they are driven for. None: point masses.

    Notes
    -----
    Every static obstacle and every wall hangs on a static body of its own at the origin
    (the shape placed by its offset or end points, as it would be on ``space.static_body``),
    so that contacts read by body id tell them apart; Chipmunk's collision and solver only
    see the shape, whose geometry is the same, and static bodies neither move nor take
    impulses.
    """

    def __init__(self, positions: ArrayLike, velocities: ArrayLike | None = None, *,
                 radius: ArrayLike = 1.0, mass: ArrayLike = 1.0,
                 obstacle_centers: ArrayLike | None = None,
                 obstacle_radii: ArrayLike | None = None,
                 obstacle_moving: np.ndarray | None = None,
                 walls: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
                 elasticity: float = 0.5, friction: float = 0.0, batch: bool = True,
                 contacts: str = "batch", unicycle: UnicycleParams | None = None,
                 headings: ArrayLike | None = None, dt: float = 0.01) -> None:
        if contacts not in CONTACT_RECORDERS:
            raise ValueError(f"contacts={contacts!r}: expected one of {CONTACT_RECORDERS}")
        if unicycle is not None and not batch:
            raise ValueError("unicycle robots are driven through pymunk.batch: batch=True")
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        n = len(positions)
        velocities = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float)
        self.radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
        self.mass = np.broadcast_to(np.asarray(mass, dtype=float), (n,)).copy()
        self.space = pymunk.Space()
        self.space.gravity = 0.0, 0.0
        self.time = 0.0
        self._material = elasticity, friction
        self._batch = batch
        self.unicycle, self._dt = unicycle, dt
        self._headings = np.zeros(n) if headings is None else np.asarray(headings, float)
        labels: dict[pymunk.Shape, tuple[int, int]] = {}
        recorder = BatchContactRecorder if contacts == "batch" else ContactRecorder
        self.contacts: BatchContactRecorder | ContactRecorder = recorder(self.space, labels)

        self.bodies: list[pymunk.Body] = self._add_agents(positions, velocities)
        self.present = np.arange(n)
        """The agents in the space, in number order: all, until :meth:`remove_agents`."""
        self._stepped, self._mass_column = self.bodies, self.mass[:, None]

        centers = np.zeros((0, 2)) if obstacle_centers is None else np.asarray(
            obstacle_centers, dtype=float).reshape(-1, 2)
        radii = np.zeros(0) if obstacle_radii is None else np.asarray(obstacle_radii, float)
        moving = np.zeros(len(radii), dtype=bool) if obstacle_moving is None else obstacle_moving
        self._obstacles: dict[int, pymunk.Shape] = {}
        self._moving: dict[int, pymunk.Body] = {}
        self._walls: dict[int, pymunk.Shape] = {}
        starts, ends, thickness = walls if walls is not None else ((), (), ())
        with _collector_paused():      # thousands of pymunk objects, each a reference cycle
            for j, (center, r, moves) in enumerate(zip(centers, radii, moving, strict=True)):
                self._add_obstacle(j, center, r, moves)
            for w, (a, b, r) in enumerate(zip(starts, ends, thickness, strict=True)):
                body = pymunk.Body(body_type=pymunk.Body.STATIC)
                self._walls[w] = pymunk.Segment(body, tuple(map(float, a)),
                                                tuple(map(float, b)), float(r))
                self._add(self._walls[w], WALL, w, body)

        self._forces = np.zeros((n, 2))
        self._changed()

    def _add_agents(self, positions: np.ndarray, velocities: np.ndarray) -> list[pymunk.Body]:
        """The agents' bodies and circles, added to the space in O(N).

        All bodies go in with one ``Space.add``, then all circles with another: the order in
        which pymunk's ``Space.add`` puts any mix it is given (bodies first), and for
        Chipmunk the same space as adding agent by agent (bodies keep their order, shapes
        theirs). With :class:`BatchIO`, the start positions and velocities are written in one
        ``pymunk.batch`` call between the two (``cpBodySetPosition`` and
        ``cpBodySetVelocity`` per body, as the ``Body`` setters call them), before any shape
        is placed by its body's position; with :class:`PerBodyIO` through the setters. The
        cyclic garbage collector is paused meanwhile: every object made is kept, so its
        passes would only walk them again (a third of the time at 100 000 agents).
        """
        inf = float("inf")
        elasticity, friction = self._material
        with _collector_paused():
            if self.unicycle is None:
                bodies = [pymunk.Body(m, inf) for m in self.mass.tolist()]
            else:
                bodies = [pymunk.Body(m, pymunk.moment_for_circle(m, 0.0, r))
                          for m, r in zip(self.mass.tolist(), self.radius.tolist(),
                                          strict=True)]
                for body, angle in zip(bodies, self._headings.tolist(), strict=True):
                    body.angle = angle
            if self._batch:
                self.space.add(*bodies)
                _write_start(self.space, bodies, positions, velocities)
            else:
                for body, p, v in zip(bodies, positions.tolist(), velocities.tolist(),
                                      strict=True):
                    body.position, body.velocity = p, v
                self.space.add(*bodies)
            shapes = [pymunk.Circle(body, r) for body, r in zip(bodies, self.radius.tolist(),
                                                                 strict=True)]
            for shape in shapes:
                shape.collision_type = AGENT
                shape.elasticity, shape.friction = elasticity, friction
            self.space.add(*shapes)
            self.contacts.labels.update(zip(shapes, [(AGENT, i) for i in range(len(shapes))],
                                            strict=True))
        return bodies

    def _add(self, shape: pymunk.Shape, kind: int, index: int,
             body: pymunk.Body | None = None) -> None:
        shape.collision_type = kind
        shape.elasticity, shape.friction = self._material
        self.space.add(*([body] if body is not None else []), shape)
        self.contacts.labels[shape] = (kind, index)

    def _add_obstacle(self, index: int, center: Sequence[float] | np.ndarray, radius: float,
                      moving: bool) -> None:
        if moving:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(center)
            shape = pymunk.Circle(body, float(radius))
            self._moving[index] = body
        else:
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            shape = pymunk.Circle(body, float(radius), offset=tuple(center))
        self._add(shape, OBSTACLE, index, body)
        self._obstacles[index] = shape

    def _changed(self) -> None:
        """Bodies or static shapes came or went: batch rows and body ids must be mapped
        again."""
        if self.unicycle is not None:
            self._io = UnicycleIO(self.space, self._stepped, self.unicycle, self._dt)
        else:
            self._io = (BatchIO if self._batch else PerBodyIO)(self.space, self._stepped)
        self._io.hold_forces(self._forces)
        self.contacts.bind(self.bodies, [(shape.body, kind, j) for kind, shapes in (
            (OBSTACLE, self._obstacles), (WALL, self._walls)) for j, shape in shapes.items()])

    def remove_agents(self, indices: ArrayLike) -> None:
        """Take agents ``indices`` out of the space for good: they are no longer stepped,
        and :meth:`state` and :meth:`apply_accelerations` cover the agents left
        (:attr:`present`, in number order), which keep their numbers in contacts. A pack of
        runs takes out the agents of a run that ended (:mod:`pmform.sim.packed`)."""
        gone = np.zeros(len(self.bodies), dtype=bool)
        gone[np.asarray(indices, dtype=np.intp)] = True
        for i in np.flatnonzero(gone[self.present]).tolist():
            body = self._stepped[i]
            self.space.remove(body, *body.shapes)
        self.present = self.present[~gone[self.present]]
        self._stepped = [self.bodies[i] for i in self.present.tolist()]
        self._mass_column = self.mass[self.present, None]
        self._forces = np.zeros((len(self.present), 2))
        self._changed()

    def add_obstacle(self, index: int, center: Sequence[float] | np.ndarray,
                     radius: float) -> None:
        """Add a static circular obstacle that contacts will report as ``index``."""
        self._add_obstacle(index, center, radius, moving=False)
        self._changed()

    def remove_obstacle(self, index: int) -> None:
        """Take obstacle ``index`` (standing or moving) out of the space; its open contact
        episodes end now."""
        shape = self._obstacles.pop(index)
        self._moving.pop(index, None)
        self.contacts.remove(OBSTACLE, index)
        self.space.remove(shape.body, shape)
        self._changed()

    def move_obstacle(self, index: int, center: Sequence[float] | np.ndarray) -> None:
        """Put static obstacle ``index`` at ``center`` at once (a jump, not a motion)."""
        radius = self._obstacles[index].radius
        self.remove_obstacle(index)
        self.add_obstacle(index, center, radius)

    def set_obstacle_velocities(self, indices: Iterable[int], velocities: np.ndarray) -> None:
        """Velocities of moving obstacles ``indices`` from now on (kinematic bodies keep the
        velocity they are given). Called only when a velocity changes."""
        for j, (vx, vy) in zip(indices, np.asarray(velocities).tolist(), strict=True):
            self._moving[j].velocity = vx, vy

    def state(self, x: np.ndarray | None = None,
              v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the agents (those :attr:`present`), two (N, 2)
        arrays: new ones, or ``x`` and ``v`` filled in place (contiguous float arrays, such
        as the rows of a recording)."""
        n = len(self._stepped)
        return self._io.state(np.empty((n, 2)) if x is None else x,
                              np.empty((n, 2)) if v is None else v)

    def apply_accelerations(self, accelerations: np.ndarray) -> None:
        """Hold ``force = mass · u`` on every agent until the next call (zero-order hold).

        pymunk clears forces after each step; :meth:`step` writes the held forces again
        before every physics step. For unicycle robots ``u`` is held as the acceleration of
        their points ahead, and :meth:`step` computes each step's forward force and torque
        from it (:class:`UnicycleIO`).
        """
        if self.unicycle is None:
            np.multiply(accelerations, self._mass_column, out=self._forces)
        else:
            self._forces[:] = accelerations
        self._io.hold_forces(self._forces)

    @property
    def wheel_speeds(self) -> np.ndarray:
        """The robots' (right, left) wheel speeds (N, 2) at the last state read (unicycles
        only)."""
        return self._io.wheel_speeds

    @property
    def points_ahead(self) -> np.ndarray:
        """The robots' points ahead (N, 2), eq. U1, at the last state read (unicycles only):
        the array itself, updated in place by every read."""
        return self._io.points

    @property
    def robot_headings(self) -> np.ndarray:
        """The robots' headings (N,) in radians at the last state read (unicycles only)."""
        return self._io.heading

    def control_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The robots' points ahead and their velocities (eq. U1, U2), two (N, 2) arrays, at
        the last state read (unicycles only)."""
        return self._io.control_points()

    def direct_steps(self) -> DirectSteps | None:
        """The entry points for a compiled loop to take the next steps itself
        (:class:`DirectSteps`), or None while it cannot: unicycle robots, the per-body or
        per-contact reference paths, a threaded space, something pymunk's ``Space.step``
        would do besides ``cpSpaceStep`` (bodies to check or objects to add or remove after
        the step, post-step callbacks), or a contact open or begun (the recorder reads the
        arbiters after each such step: :meth:`BatchContactRecorder.quiet`)."""
        space = self.space
        if (self.unicycle is not None or not isinstance(self._io, BatchIO)
                or not isinstance(self.contacts, BatchContactRecorder) or space.threaded
                or space._bodies_to_check or space._add_later or space._remove_later
                or space._post_step_callbacks or not self.contacts.quiet):
            return None
        return self._io.direct

    def stepped_directly(self, time: float) -> None:
        """Steps were taken through :meth:`direct_steps` up to ``time``: keep it, and record
        the contacts of the last of them (which began at ``time``, the only step of a
        direct call in which a contact may begin)."""
        self.time = time
        self.contacts.begun_at(time)
        self.contacts.record()

    def step(self, dt: float) -> None:
        """Advance the physics by one step of ``dt`` seconds under the held forces."""
        self._io.push_forces()
        self.time += dt
        self.contacts.time = self.time
        self.space.step(dt)
        self.contacts.record()
