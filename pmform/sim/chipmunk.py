"""Calls into pymunk's extension from compiled loops: Chipmunk stepped, and the bodies'
forces written and state read, through the C entry points pymunk's batch API calls.

``pymunk.batch.set_space_bodies`` and ``get_space_bodies`` each make one call,
``cpSpaceEachBody(space, iterator, data)``, with one of pymunk's batch iterators and a
``pmBatchedData`` naming the fields and the buffer, after a few CFFI steps in Python (a
new ``pmBatchedData``, its fields set, the cursor reset and put back): 5–10 µs a call,
beside a read of 1000 bodies' state that takes a few µs in C. Here the same calls are
made from compiled code with the same data, prepared once
(:class:`pmform.sim.world.DirectSteps`: addresses as integers, the buffers' headers as
NumPy views), so the bodies get the same forces and give the same state, bit for bit.
:class:`pmform.sim.world.BatchIO` writes and reads through :func:`write_forces` and
:func:`read_state`, and the compiled substeps (:mod:`pmform.sim.substeps`) step the space
with them and :func:`space_step`.

The function pointers are called from their addresses (two intrinsics), so a kernel taking
them stays cached on disk and its call costs no ctypes conversion (about 2 µs a function
pointer).

``handles`` is :attr:`pmform.sim.world.DirectSteps.handles`: the ``cpSpace``, pymunk's set
iterator and its data (the force buffer), its get iterator and its data (the state
buffer), the address of the state buffer's rows, ``cpSpaceStep`` and ``cpSpaceEachBody``.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from . import kernels


@intrinsic
def _space_step(typingctx: object, address: types.Integer, space: types.Integer,
                dt: types.Float) -> tuple:
    """``cpSpaceStep(space, dt)``, the function at ``address`` (compiled only)."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        function = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.DoubleType()])
        builder.call(builder.inttoptr(args[0], function.as_pointer()), [args[1], args[2]])
        return context.get_dummy_value()
    return types.void(types.uint64, types.uint64, types.float64), codegen


@intrinsic
def _each_body(typingctx: object, address: types.Integer, space: types.Integer,
               iterator: types.Integer, data: types.Integer) -> tuple:
    """``cpSpaceEachBody(space, iterator, data)``, the function at ``address`` (compiled
    only): pointers called from their addresses, so a kernel taking them stays cached on
    disk and its call costs no ctypes conversion (about 2 µs a function pointer)."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        word = ir.IntType(64)
        function = ir.FunctionType(ir.VoidType(), [word, word, word])
        builder.call(builder.inttoptr(args[0], function.as_pointer()), list(args[1:]))
        return context.get_dummy_value()
    return types.void(types.uint64, types.uint64, types.uint64, types.uint64), codegen


@njit(cache=True)
def write_forces(handles: np.ndarray, set_count: np.ndarray, force_count: int) -> None:
    """``pymunk.batch.set_space_bodies(space, FORCE, force buffer)``: every body's force
    from the force buffer, in Chipmunk's body order (its cursor ``set_count[0]`` from 0,
    then put back to ``force_count``)."""
    set_count[0] = 0
    _each_body(handles[7], handles[0], handles[1], handles[2])
    set_count[0] = force_count


@njit(cache=True)
def space_step(handles: np.ndarray, dt: float) -> None:
    """``cpSpaceStep(space, dt)``: what ``Space.step`` calls while nothing waits to be added
    or removed after it (:meth:`pmform.sim.world.World.direct_steps`)."""
    _space_step(handles[6], handles[0], dt)


@njit(cache=True)
def read_state(handles: np.ndarray, get_count: np.ndarray, get_buffer: np.ndarray,
               rows: np.ndarray, agent_rows: np.ndarray, x: np.ndarray,
               v: np.ndarray) -> None:
    """``pymunk.batch.get_space_bodies(space, POSITION | VELOCITY, state buffer)`` into a
    cleared buffer (``get_count[0] = 0``), then the agents' rows of it, ``rows[agent_rows]``,
    into ``x`` and ``v`` (:func:`pmform.sim.kernels.gather_state`). The rows must not have
    moved (``get_buffer[1]``, the buffer's address of them, equal to ``handles[5]``): a read
    of the same bodies never grows the buffer."""
    get_count[0] = 0
    _each_body(handles[7], handles[0], handles[3], handles[4])
    if get_buffer[1] != handles[5]:
        raise RuntimeError("pymunk moved its state buffer during a read")
    kernels.gather_state(rows, agent_rows, x, v)
