"""The maths of the method, pure NumPy and SciPy: graphs and Laplacians (§II.A), formation
offsets (§III.A), potentials and the heading planner (eq. 9, 19-21), obstacle motion, the
linear theory (§III.B), agent modes and contact episodes as data.

May import: NumPy, SciPy and :mod:`pmform.errors`; nothing else of pmform, and never pymunk,
Numba or Matplotlib.
"""
