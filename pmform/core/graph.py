"""Communication graphs of the team: adjacency, Laplacian, builders, spanning-tree roots, spectrum.

Reference: *Formation Control and Obstacle Avoidance in Second-Order Multi-agent Systems*,
§II.A. The team is a weighted digraph on the nodes ``0..n-1``:

- ``A[i, j] > 0`` when agent *i* receives information from agent *j*, with weight ``A[i, j]``;
  the information flows along the edge ``j -> i``;
- ``D = diag(row sums of A)`` and ``L = D - A``;
- a leader has an all-zero row: it listens to no one.

Consensus is reachable when the graph has a directed spanning tree, i.e. some node reaches
every other node along the information flow (:func:`spanning_tree_roots`); then ``L`` has a
simple eigenvalue 0 and all the others have a positive real part (:func:`laplacian_eigenvalues`).

Adjacencies are dense ``(n, n)`` float arrays, or ``scipy.sparse.csr_array`` for large teams
(:func:`knn`); every function here accepts both.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from numbers import Integral, Real

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

GRAPH_KINDS = ("complete", "cycle", "path", "star", "paper", "knn")

#: Largest ``n`` for which :func:`laplacian_eigenvalues` runs a dense O(n^3) eigensolver.
MAX_EIGEN_NODES = 2000


def _show(value: object) -> str:
    """``repr`` for messages, with numpy scalars shown as plain Python numbers."""
    return repr(value.item() if isinstance(value, np.generic) else value)


def _count(n: object, name: str = "n", minimum: int = 1) -> int:
    """Validate a node count: an integer ``n >= minimum``."""
    if isinstance(n, bool) or not isinstance(n, Integral) or n < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {_show(n)}")
    return int(n)


def _node(value: object, n: int, name: str) -> int:
    """Validate that ``value`` names one of the ``n`` nodes."""
    if isinstance(value, bool) or not isinstance(value, Integral) or not 0 <= value < n:
        raise ValueError(
            f"{name} {_show(value)} is not a node of the graph with {n} nodes (0..{n - 1})"
        )
    return int(value)


def _flag(value: object, name: str) -> bool:
    """Validate a yes/no option."""
    if value not in (True, False):
        raise ValueError(f"{name} must be True or False, got {_show(value)}")
    return bool(value)


def adjacency_from_edges(edges: Iterable[Sequence[float] | np.ndarray], n: int, *,
                         sparse: bool = False) -> np.ndarray | sp.csr_array:
    """Adjacency matrix of ``n`` nodes from a list of weighted edges (§II.A).

    Parameters
    ----------
    edges : sequence of ``[i, j]`` or ``[i, j, w]``
        Agent ``i`` receives from agent ``j`` with weight ``w > 0`` (1 when omitted), i.e.
        ``A[i, j] = w``. Self loops, unknown nodes and repeated ``(i, j)`` pairs are errors.
    n : int
        Number of nodes, ``n >= 1``.
    sparse : bool
        Return a ``scipy.sparse.csr_array`` (O(n + edges) memory) instead of a dense
        ``(n, n)`` array; the same entries either way.

    Returns
    -------
    numpy.ndarray or scipy.sparse.csr_array
        ``(n, n)`` float adjacency.

    Raises
    ------
    ValueError
        On a malformed edge, a node outside ``0..n-1``, a self loop, a weight that is not
        a finite positive number, or a duplicate edge.

    Examples
    --------
    >>> adjacency_from_edges([[1, 0], [2, 1, 0.5]], 3)
    array([[0. , 0. , 0. ],
           [1. , 0. , 0. ],
           [0. , 0.5, 0. ]])
    >>> adjacency_from_edges([[1, 0], [2, 1, 0.5]], 3, sparse=True).toarray()
    array([[0. , 0. , 0. ],
           [1. , 0. , 0. ],
           [0. , 0.5, 0. ]])
    """
    n = _count(n)
    sparse = _flag(sparse, "sparse")
    receivers: list[int] = []
    senders: list[int] = []
    weights: list[float] = []
    seen = {}
    for entry, edge in enumerate(edges):
        if not isinstance(edge, (list, tuple, np.ndarray)) or len(edge) not in (2, 3):
            raise ValueError(
                f"edge {edge!r} (entry {entry}) must be [i, j] or [i, j, w]: "
                "agent i receives from agent j with weight w > 0"
            )
        for node in edge[:2]:
            if isinstance(node, bool) or not isinstance(node, Integral) or not 0 <= node < n:
                raise ValueError(
                    f"edge {_edge_text(edge)} names node {_show(node)} but the graph has {n} "
                    f"nodes (0..{n - 1})"
                )
        i, j = int(edge[0]), int(edge[1])
        w = edge[2] if len(edge) == 3 else 1.0
        if isinstance(w, bool) or not isinstance(w, Real) or not np.isfinite(w) or w <= 0:
            raise ValueError(
                f"edge {_edge_text(edge)} has weight {_show(w)}; weights must be finite and > 0"
            )
        if i == j:
            raise ValueError(
                f"edge {_edge_text(edge)} is a self loop (node {i} receives from itself)"
            )
        if (i, j) in seen:
            raise ValueError(
                f"edge {_edge_text(edge)} repeats node pair ({i}, {j}) of entry {seen[i, j]}; "
                "give each edge once"
            )
        seen[i, j] = entry
        receivers.append(i)
        senders.append(j)
        weights.append(w)
    # each (i, j) once, so writing all the entries at once is writing them one by one
    values = np.array(weights, dtype=float)
    if sparse:
        A = sp.csr_array((values, (np.array(receivers, dtype=np.intp),
                                   np.array(senders, dtype=np.intp))), shape=(n, n))
        A.sort_indices()
        return A
    A = np.zeros((n, n))
    A[receivers, senders] = values
    return A


def _edge_text(edge: Sequence[float] | np.ndarray) -> str:
    """An edge as messages show it, ``[i, j]`` or ``[i, j, w]``."""
    return "[" + ", ".join(_show(x) for x in edge) + "]"


def as_adjacency(matrix: ArrayLike | sp.sparray | sp.spmatrix) -> np.ndarray | sp.csr_array:
    """Validate a user-given adjacency matrix (§II.A).

    Parameters
    ----------
    matrix : array_like or scipy.sparse array/matrix
        Square matrix with ``A[i, j] >= 0`` the weight with which agent ``i`` receives from
        agent ``j``.

    Returns
    -------
    numpy.ndarray or scipy.sparse.csr_array
        A float copy: dense for dense input, ``csr_array`` (explicit zeros dropped) for sparse.

    Raises
    ------
    ValueError
        If the matrix is not square, is empty, has a non-finite or negative entry, or a
        non-zero diagonal entry (a self loop).
    """
    if sp.issparse(matrix):
        A = sp.csr_array(matrix, dtype=float, copy=True)
        A.eliminate_zeros()
        coo = A.tocoo()
        rows, cols, values = coo.row, coo.col, coo.data
    else:
        try:
            A = np.array(matrix, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"adjacency must be a square matrix of numbers, got {str(matrix)[:80]}"
            ) from error
        rows = cols = values = None
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ValueError(
            f"adjacency must be a square (n, n) matrix with n >= 1, got shape {A.shape}"
        )
    problems = ("is not finite; entries must be finite numbers",
                "is negative; weights must be >= 0",
                "is on the diagonal (a self loop); the diagonal must be 0")
    if values is None:
        # the same checks on the whole matrix, without listing its non-zero entries (O(n²)
        # indices for a dense graph); the first bad entry in row-major order is named, as
        # it is among the non-zero entries
        _refuse_first(A, ~np.isfinite(A), problems[0])
        _refuse_first(A, A < 0, problems[1])
        loops = np.flatnonzero(A.diagonal())
        if loops.size:
            row = col = loops[0]
            raise ValueError(f"adjacency entry A[{row}, {col}] = {A[row, col]} {problems[2]}")
        return A
    checks = (~np.isfinite(values), values < 0, rows == cols)
    for bad, problem in zip(checks, problems, strict=True):
        if bad.any():
            k = np.flatnonzero(bad)[0]
            raise ValueError(f"adjacency entry A[{rows[k]}, {cols[k]}] = {values[k]} {problem}")
    return A


def _refuse_first(A: np.ndarray, bad: np.ndarray, problem: str) -> None:
    """Raise naming the first entry of dense ``A`` (row-major) where ``bad`` holds."""
    if bad.any():
        row, col = np.unravel_index(np.flatnonzero(bad)[0], A.shape)
        raise ValueError(f"adjacency entry A[{row}, {col}] = {A[row, col]} {problem}")


def laplacian(adjacency: ArrayLike | sp.sparray | sp.spmatrix) -> np.ndarray | sp.csr_array:
    """Graph Laplacian ``L = D - A`` with ``D = diag(row sums of A)`` (§II.A).

    Parameters
    ----------
    adjacency : array_like or scipy.sparse array/matrix
        Validated by :func:`as_adjacency`.

    Returns
    -------
    numpy.ndarray or scipy.sparse.csr_array
        Dense for dense input, ``csr_array`` for sparse input.

    Examples
    --------
    >>> laplacian([[0, 0], [2, 0]])
    array([[ 0.,  0.],
           [-2.,  2.]])
    """
    A = as_adjacency(adjacency)
    degree = A.sum(axis=1)
    if sp.issparse(A):
        return sp.csr_array(sp.diags_array(degree) - A)
    L = np.subtract(0.0, A, out=A)              # np.diag(degree) - A, in A's own memory
    L.flat[:: len(L) + 1] += degree
    return L


def complete(n: int) -> np.ndarray:
    """Complete graph: every agent receives from every other with weight 1."""
    n = _count(n)
    return np.ones((n, n)) - np.eye(n)


def cycle(n: int, directed: bool = True) -> np.ndarray:
    """Cycle on ``n >= 2`` nodes.

    Directed: agent ``i`` receives from ``i - 1 (mod n)``, so information flows
    ``0 -> 1 -> ... -> n-1 -> 0``. Undirected: ``i`` receives from both neighbours.
    """
    n = _count(n, minimum=2)
    i = np.arange(n)
    A = np.zeros((n, n))
    A[i, (i - 1) % n] = 1.0
    if not _flag(directed, "directed"):
        A[i, (i + 1) % n] = 1.0
    return A


def path(n: int, directed: bool = False) -> np.ndarray:
    """Path ``0 - 1 - ... - n-1``.

    Directed: agent ``i`` receives from ``i - 1``; node 0 is the root. Undirected: ``i``
    receives from both neighbours.
    """
    n = _count(n)
    i = np.arange(1, n)
    A = np.zeros((n, n))
    A[i, i - 1] = 1.0
    if not _flag(directed, "directed"):
        A[i - 1, i] = 1.0
    return A


def star(n: int, center: int = 0) -> np.ndarray:
    """Star: every agent receives from ``center``; ``center`` receives from no one."""
    n = _count(n)
    center = _node(center, n, "center")
    A = np.zeros((n, n))
    A[:, center] = 1.0
    A[center, center] = 0.0
    return A


def paper() -> np.ndarray:
    """The report's 4-agent leader graph (§II.A).

    Agents 0, 1, 2 each receive from the three others with weight 1; agent 3 is the leader
    and listens to no one, so

    ``L = [[3, -1, -1, -1], [-1, 3, -1, -1], [-1, -1, 3, -1], [0, 0, 0, 0]]``.
    """
    A = complete(4)
    A[3] = 0.0
    return A


def knn(positions: ArrayLike, k: int) -> sp.csr_array:
    """Undirected k-nearest-neighbour graph of points in the plane.

    Node ``i`` first receives from its ``k`` nearest other nodes by Euclidean distance, with
    ties broken by the lower node index; the graph is then made undirected,
    ``A = max(A, A.T)``, so every node has at least ``k`` neighbours. The result is often,
    but not always, connected (two far-apart clusters stay apart): check it with
    :func:`spanning_tree_roots`.

    Parameters
    ----------
    positions : array_like, shape (n, 2)
        Finite point coordinates, ``n >= 2``.
    k : int
        Neighbours per node, ``1 <= k <= n - 1``.

    Returns
    -------
    scipy.sparse.csr_array
        ``(n, n)`` symmetric 0/1 adjacency.

    Examples
    --------
    >>> knn([[0, 0], [1, 0], [3, 0]], 1).toarray()
    array([[0., 1., 0.],
           [1., 0., 1.],
           [0., 1., 0.]])
    """
    points = np.asarray(positions, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        raise ValueError(f"knn positions must have shape (n, 2) with n >= 2, got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("knn positions must be finite")
    n = len(points)
    if isinstance(k, bool) or not isinstance(k, Integral) or not 1 <= k <= n - 1:
        raise ValueError(f"k must be an integer in 1..{n - 1} for {n} positions, got {_show(k)}")

    tree = cKDTree(points)
    # Column k of the (k+1)-nearest query (self included) is the distance to the k-th nearest
    # other node. Every point within it (slightly widened for rounding) is a candidate; sorting
    # the candidates by (distance, index) makes the choice among equidistant nodes deterministic.
    kth = tree.query(points, k=k + 1)[0][:, k]
    radius = np.nextafter(kth * (1 + 1e-9), np.inf)
    candidates = tree.query_ball_point(points, radius)
    rows = np.repeat(np.arange(n), [len(c) for c in candidates])
    cols = np.concatenate(candidates).astype(int)
    others = rows != cols
    rows, cols = rows[others], cols[others]
    distance = np.hypot(*(points[rows] - points[cols]).T)
    order = np.lexsort((cols, distance, rows))
    rows, cols = rows[order], cols[order]
    rank = np.arange(len(rows)) - np.searchsorted(rows, rows)
    keep = rank < k

    A = sp.csr_array((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(n, n))
    return sp.csr_array(A.maximum(A.T))


def with_leader(adjacency: ArrayLike | sp.sparray | sp.spmatrix,
                leader: int) -> np.ndarray | sp.csr_array:
    """Copy of ``adjacency`` in which ``leader`` listens to no one (its row is zeroed, §II.A).

    Works for dense and sparse adjacencies; the result has the same kind as the input.
    """
    A = as_adjacency(adjacency)
    leader = _node(leader, A.shape[0], "leader")
    if sp.issparse(A):
        listens = np.ones(A.shape[0])
        listens[leader] = 0.0
        A = sp.csr_array(sp.diags_array(listens) @ A)
        A.eliminate_zeros()
        return A
    A[leader] = 0.0
    return A


def spanning_tree_roots(adjacency: ArrayLike | sp.sparray | sp.spmatrix) -> list[int]:
    """Nodes from which every node is reached along the information flow (§II.A).

    The flow has an edge ``j -> i`` whenever ``A[i, j] > 0``. The graph has a directed
    spanning tree exactly when this list is non-empty.

    The strongly connected components, contracted to single nodes, form an acyclic graph
    (the condensation) in which every component is reached from some source component (one
    with no incoming edge). So every node is reachable from a node ``r`` exactly when the
    condensation has a single source and ``r`` belongs to it. Cost O(n + edges).

    Parameters
    ----------
    adjacency : array_like or scipy.sparse array/matrix
        Validated by :func:`as_adjacency`.

    Returns
    -------
    list of int
        The roots in increasing order; ``[]`` when there is no directed spanning tree.

    Examples
    --------
    >>> spanning_tree_roots(paper())
    [3]
    >>> spanning_tree_roots(cycle(3))
    [0, 1, 2]
    """
    A = sp.csr_array(as_adjacency(adjacency))
    # Strong components are the same for a graph and its reverse, so A itself will do.
    count, component = connected_components(A, directed=True, connection="strong")
    receiver, sender = A.nonzero()
    crossing = component[receiver] != component[sender]
    has_input = np.zeros(count, dtype=bool)
    has_input[component[receiver[crossing]]] = True
    sources = np.flatnonzero(~has_input)
    if len(sources) != 1:
        return []
    return np.flatnonzero(component == sources[0]).tolist()


def laplacian_eigenvalues(laplacian: ArrayLike | sp.sparray | sp.spmatrix) -> np.ndarray:
    """All eigenvalues of a Laplacian, sorted by (real part, imaginary part) ascending.

    With a directed spanning tree, 0 is a simple eigenvalue and every other eigenvalue has a
    positive real part (§II.A). A dense eigensolver is used, so the size is limited to
    ``n <= MAX_EIGEN_NODES`` (2000) for dense and sparse input alike; for larger graphs use
    ``scipy.sparse.linalg.eigs(L, k, which="SR")`` for a few eigenvalues of smallest real part.

    Parameters
    ----------
    laplacian : array_like or scipy.sparse array/matrix
        Square, finite ``(n, n)`` matrix.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` complex eigenvalues.

    Raises
    ------
    ValueError
        If the matrix is not square and finite, or ``n > MAX_EIGEN_NODES``.

    Examples
    --------
    >>> laplacian_eigenvalues(laplacian(path(2))).real
    array([0., 2.])
    """
    shape = laplacian.shape if sp.issparse(laplacian) else np.shape(laplacian)
    if len(shape) != 2 or shape[0] != shape[1] or shape[0] == 0:
        raise ValueError(f"laplacian must be a square (n, n) matrix with n >= 1, got shape {shape}")
    if shape[0] > MAX_EIGEN_NODES:
        raise ValueError(
            f"laplacian has n = {shape[0]} nodes, too large for the dense eigensolver "
            f"(n <= {MAX_EIGEN_NODES}); use scipy.sparse.linalg.eigs(L, k, which='SR') "
            "for a few eigenvalues of smallest real part"
        )
    L = laplacian.toarray() if sp.issparse(laplacian) else np.asarray(laplacian, dtype=float)
    if not np.isfinite(L).all():
        raise ValueError("laplacian entries must be finite")
    eigenvalues = np.linalg.eigvals(L).astype(complex)
    return eigenvalues[np.lexsort((eigenvalues.imag, eigenvalues.real))]


def build(kind: str, n: int, *, positions: ArrayLike | None = None, k: int | None = None,
          directed: bool | None = None, leader: int | None = None,
          center: int = 0) -> np.ndarray | sp.csr_array:
    """Build the adjacency of a named graph kind; used by the scenario loader.

    Parameters
    ----------
    kind : {"complete", "cycle", "path", "star", "paper", "knn"}
        Builder to call (see :data:`GRAPH_KINDS`).
    n : int
        Number of agents.
    positions : array_like, shape (n, 2), optional
        Agent positions; used by ``"knn"`` (required there) and ignored by the other kinds.
    k : int, optional
        Neighbours per node; ``"knn"`` only (required there).
    directed : bool, optional
        ``"cycle"`` (default True) and ``"path"`` (default False) only.
    leader : int, optional
        When given, the leader's row is zeroed (:func:`with_leader`). For ``"paper"`` it must
        be 3 (the report's leader) or None, and ``n`` must be 4.
    center : int
        Centre of the ``"star"``; ignored by the other kinds.

    Returns
    -------
    numpy.ndarray or scipy.sparse.csr_array
        Dense, except sparse for ``"knn"``.
    """
    if not isinstance(kind, str) or kind not in GRAPH_KINDS:
        raise ValueError(f"unknown graph kind {kind!r}; expected one of {', '.join(GRAPH_KINDS)}")
    if directed is not None and kind not in ("cycle", "path"):
        raise ValueError(
            f"directed applies to graph kinds 'cycle' and 'path' only, "
            f"got directed={_show(directed)} with kind {kind!r}"
        )
    if k is not None and kind != "knn":
        raise ValueError(f"k applies to graph kind 'knn' only, got k={_show(k)} with kind {kind!r}")
    n = _count(n)

    if kind == "paper":
        if n != 4:
            raise ValueError(
                f"graph kind 'paper' is the report's 4-agent graph: n must be 4, got {n}"
            )
        if leader is not None and _node(leader, n, "leader") != 3:
            raise ValueError(
                f"graph kind 'paper' has its leader at agent 3: leader must be 3 or None, "
                f"got {leader}"
            )
        return paper()
    if kind == "complete":
        A = complete(n)
    elif kind == "cycle":
        A = cycle(n, directed=True if directed is None else directed)
    elif kind == "path":
        A = path(n, directed=False if directed is None else directed)
    elif kind == "star":
        A = star(n, center=center)
    else:
        if positions is None or k is None:
            raise ValueError("graph kind 'knn' needs both positions (n, 2) and k")
        if len(positions) != n:
            raise ValueError(f"graph kind 'knn' got {len(positions)} positions for n = {n} agents")
        A = knn(positions, k)
    return A if leader is None else with_leader(A, leader)
