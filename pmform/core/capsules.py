"""The capsule, the one obstacle primitive: a segment grown by a radius.

A wall is a capsule (a pymunk ``Segment`` of the wall's half-thickness); a circular
obstacle is the zero-length case, both ends at its centre. Measuring everything as
capsules gives one path for every distance pmform takes to obstacles and walls: the
scenario's start and goal checks, the simulation's neighbour list and gap kernel
(:mod:`pmform.sim.proximity`, :func:`pmform.sim.kernels.listed_gaps`) and the safety
filter's barriers. The potentials treat a capsule as a circle of its radius centred at
its nearest point (:func:`pmform.core.potentials.wall_potential`), which for a circle is
its centre.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .potentials import segment_offsets


def as_capsules(centers: ArrayLike, radii: ArrayLike,
                walls: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Circles and walls as one set of capsules: ``(starts, ends, radii)``, the circles'
    rows first (both ends at the centre), then the walls' in their order.

    Examples
    --------
    >>> starts, ends, radii = as_capsules([[1.0, 2.0]], [0.5], ([[0.0, 0.0]], [[4.0, 0.0]],
    ...                                                          [0.1]))
    >>> starts.tolist(), ends.tolist(), radii.tolist()
    ([[1.0, 2.0], [0.0, 0.0]], [[1.0, 2.0], [4.0, 0.0]], [0.5, 0.1])
    """
    centers = np.asarray(centers, dtype=float).reshape(-1, 2)
    starts, ends, thickness = ((np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
                               if walls is None else walls)
    return (np.concatenate([centers, np.asarray(starts, dtype=float).reshape(-1, 2)]),
            np.concatenate([centers, np.asarray(ends, dtype=float).reshape(-1, 2)]),
            np.concatenate([np.asarray(radii, dtype=float).reshape(-1),
                            np.asarray(thickness, dtype=float).reshape(-1)]))


def pair_gaps(p: np.ndarray, agent_radius: np.ndarray, starts: np.ndarray, ends: np.ndarray,
              radii: np.ndarray) -> np.ndarray:
    """Surface distance of each point ``p[k]`` (radius ``agent_radius[k]``) from capsule
    ``k``: ``|p - q| - R - r`` with ``q`` the nearest point of the segment
    (:func:`pmform.core.potentials.segment_offsets`), negative on overlap.

    All arrays are aligned pair by pair (``(K, 2)`` or ``(K,)``).

    Examples
    --------
    >>> pair_gaps(np.array([[1.0, 3.0], [3.0, 0.0]]), np.array([1.0, 0.5]),
    ...           np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[4.0, 0.0], [0.0, 0.0]]),
    ...           np.array([0.5, 1.0])).tolist()
    [1.5, 1.5]
    """
    dx, dy = segment_offsets(p[:, 0] - starts[:, 0], p[:, 1] - starts[:, 1],
                             ends[:, 0] - starts[:, 0], ends[:, 1] - starts[:, 1])
    return np.sqrt(dx * dx + dy * dy) - agent_radius - radii


def capsule_points(starts: np.ndarray, ends: np.ndarray,
                   spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points strung along each capsule's segment, no farther than ``spacing / 2`` from any
    point of it: the midpoints of ``k = max(1, ceil(length / spacing))`` equal pieces (one
    point, the centre, for a circle). A k-d tree of them finds every capsule within a
    distance ``D`` of a point among the strung points within ``D + spacing / 2``.

    Returns
    -------
    points : (P, 2) array
    owner : (P,) int array
        The capsule row of each point.

    Examples
    --------
    >>> points, owner = capsule_points(np.array([[0.0, 0.0], [5.0, 5.0]]),
    ...                                np.array([[4.0, 0.0], [5.0, 5.0]]), 2.0)
    >>> points.tolist(), owner.tolist()
    ([[1.0, 0.0], [3.0, 0.0], [5.0, 5.0]], [0, 0, 1])
    """
    length = np.hypot(*(ends - starts).T)
    pieces = np.maximum(1, np.ceil(length / spacing)).astype(np.intp)
    owner = np.repeat(np.arange(len(starts)), pieces)
    first = np.cumsum(pieces) - pieces
    t = (np.arange(len(owner)) - first[owner] + 0.5) / pieces[owner]
    return starts[owner] + t[:, None] * (ends[owner] - starts[owner]), owner


def close_pairs(p: np.ndarray, agent_radius: np.ndarray, starts: np.ndarray,
                ends: np.ndarray, radii: np.ndarray,
                within: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (point, capsule) pair whose surfaces are closer than ``within``, in
    O((N + P) log) time and memory of the pairs found: a k-d tree of the points strung along
    the capsules (:func:`capsule_points`) proposes the pairs, :func:`pair_gaps` measures
    them exactly.

    Returns
    -------
    point, capsule : (K,) int arrays
        Sorted by point, then by capsule.
    gap : (K,) array
    """
    from scipy.spatial import cKDTree

    empty = np.zeros(0, dtype=np.intp)
    if not len(radii) or not len(p):
        return empty, empty, np.zeros(0)
    spacing = max(float(within), 1.0)
    strung, owner = capsule_points(starts, ends, spacing)
    reach = (within + 0.5 * spacing + float(agent_radius.max(initial=0.0))
             + float(radii.max(initial=0.0)))
    found = cKDTree(strung).sparse_distance_matrix(cKDTree(p), reach, output_type="ndarray")
    key = np.unique(found["j"].astype(np.int64) * len(radii) + owner[found["i"]])
    point, capsule = (k.astype(np.intp) for k in np.divmod(key, len(radii)))
    gap = pair_gaps(p[point], agent_radius[point], starts[capsule], ends[capsule],
                    radii[capsule])
    keep = gap < within
    return point[keep], capsule[keep], gap[keep]
