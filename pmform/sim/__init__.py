"""The simulation: the pymunk world (:mod:`~pmform.sim.world`, the only pymunk importer), the
compiled per-step kernels, the neighbour lists, the controllers, events and scripts, and the
loop (:func:`~pmform.sim.loop.simulate`) that turns a Scenario into a Result.

May import: :mod:`pmform.core`, :mod:`pmform.scenario`, :mod:`pmform.output` (the Result it
fills), :mod:`pmform.errors`, pymunk and Numba.
"""
