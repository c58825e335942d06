"""Tests of pmform.graph against hand-computed values and brute-force oracles (report §II.A)."""

import doctest
import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from pmform import graph
from pmform.core.graph import (
    GRAPH_KINDS,
    adjacency_from_edges,
    as_adjacency,
    build,
    complete,
    cycle,
    knn,
    laplacian,
    laplacian_eigenvalues,
    paper,
    path,
    spanning_tree_roots,
    star,
    with_leader,
)

PAPER_LAPLACIAN = np.array(
    [
        [3, -1, -1, -1],
        [-1, 3, -1, -1],
        [-1, -1, 3, -1],
        [0, 0, 0, 0],
    ],
    dtype=float,
)


def brute_force_roots(A):
    """Roots by transitive closure: R[j, i] is True when i is reachable from j (edge j -> i)."""
    n = len(A)
    flow = (np.asarray(A) > 0).T | np.eye(n, dtype=bool)  # flow[j, i]: edge j -> i
    reach = flow.copy()
    for _ in range(n):
        reach = (reach.astype(int) @ flow.astype(int)) > 0
    return [j for j in range(n) if reach[j].all()]


def brute_force_knn(points, k):
    """k nearest others by (distance, index) from the full distance matrix, then symmetrised."""
    n = len(points)
    distance = np.linalg.norm(points[:, None] - points[None], axis=-1)
    A = np.zeros((n, n))
    for i in range(n):
        others = [j for j in range(n) if j != i]
        nearest = sorted(others, key=lambda j: (distance[i, j], j))[:k]
        A[i, nearest] = 1.0
    return np.maximum(A, A.T)


def test_docstring_examples():
    assert doctest.testmod(graph).failed == 0


# --- edges and matrices -------------------------------------------------------------------


def test_adjacency_from_edges_puts_weight_at_receiver_row():
    A = adjacency_from_edges([[1, 0], [2, 1, 0.5], (0, 2, 3)], 3)
    expected = np.array([[0, 0, 3], [1, 0, 0], [0, 0.5, 0]], dtype=float)
    np.testing.assert_array_equal(A, expected)
    assert A.dtype == float


def test_adjacency_from_edges_accepts_no_edges_and_integer_arrays():
    np.testing.assert_array_equal(adjacency_from_edges([], 2), np.zeros((2, 2)))
    A = adjacency_from_edges(np.array([[1, 0]]), 2)
    np.testing.assert_array_equal(A, [[0, 0], [1, 0]])


@pytest.mark.parametrize(
    ("edges", "match"),
    [
        ([[5, 1]], r"edge \[5, 1\] names node 5 but the graph has 4 nodes \(0\.\.3\)"),
        ([[0, -1]], r"edge \[0, -1\] names node -1 but the graph has 4 nodes"),
        (np.array([[5, 1]]), r"edge \[5, 1\] names node 5 "),
        ([["a", 1]], r"names node 'a'"),
        ([[0.0, 1]], r"names node 0\.0"),
        ([[2, 2]], r"edge \[2, 2\] is a self loop"),
        ([[0, 1, 0]], r"edge \[0, 1, 0\] has weight 0; weights must be finite and > 0"),
        ([[0, 1, -2.5]], r"weight -2\.5"),
        ([[0, 1, float("nan")]], r"weight nan"),
        ([[0, 1, "x"]], r"weight 'x'"),
        (
            [[0, 1], [1, 0], [0, 1, 2.0]],
            r"edge \[0, 1, 2\.0\] repeats node pair \(0, 1\) of entry 0",
        ),
        ([[0]], r"edge \[0\] \(entry 0\) must be \[i, j\] or \[i, j, w\]"),
        ([[0, 1, 1, 1]], r"\(entry 0\) must be \[i, j\] or \[i, j, w\]"),
        ([[1, 0], 7], r"edge 7 \(entry 1\) must be"),
        (["01"], r"edge '01' \(entry 0\) must be"),
        ([{"i": 0, "j": 1}], r"edge \{'i': 0, 'j': 1\} \(entry 0\) must be"),
    ],
)
def test_adjacency_from_edges_rejects_bad_edges(edges, match):
    with pytest.raises(ValueError, match=match):
        adjacency_from_edges(edges, 4)


@pytest.mark.parametrize("n", [0, -1, 2.0, "3", True])
def test_adjacency_from_edges_rejects_bad_node_count(n):
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        adjacency_from_edges([], n)


def test_as_adjacency_returns_float_copy():
    given = [[0, 1], [2, 0]]
    A = as_adjacency(given)
    np.testing.assert_array_equal(A, [[0.0, 1.0], [2.0, 0.0]])
    array = np.array(given, dtype=float)
    assert as_adjacency(array) is not array


def test_as_adjacency_keeps_sparse_and_drops_explicit_zeros():
    M = sp.csr_matrix((np.array([1.0, 0.0]), (np.array([0, 1]), np.array([1, 0]))), shape=(2, 2))
    A = as_adjacency(M)
    assert isinstance(A, sp.csr_array)
    assert A.nnz == 1


@pytest.mark.parametrize(
    ("matrix", "match"),
    [
        ([[0, 1, 2]], r"square \(n, n\) matrix with n >= 1, got shape \(1, 3\)"),
        ([], r"got shape \(0,\)"),
        ([[0, 1], [1]], r"square matrix of numbers"),
        ([[0, "a"], [1, 0]], r"square matrix of numbers"),
        ([[0, -1], [1, 0]], r"entry A\[0, 1\] = -1\.0 is negative; weights must be >= 0"),
        ([[0, 1], [np.inf, 0]], r"entry A\[1, 0\] = inf is not finite"),
        ([[0, 1], [0, 2]], r"entry A\[1, 1\] = 2\.0 is on the diagonal \(a self loop\)"),
        (sp.csr_array(np.array([[0, 0], [-3.0, 0]])), r"entry A\[1, 0\] = -3\.0 is negative"),
        (sp.csr_array(np.eye(2)), r"A\[0, 0\] = 1\.0 is on the diagonal"),
    ],
)
def test_as_adjacency_rejects_bad_matrices(matrix, match):
    with pytest.raises(ValueError, match=match):
        as_adjacency(matrix)


# --- Laplacian ----------------------------------------------------------------------------


def test_paper_laplacian_is_the_report_matrix():
    np.testing.assert_array_equal(laplacian(paper()), PAPER_LAPLACIAN)


def test_laplacian_of_weighted_edges_by_hand():
    # 1 receives from 0 (w 2) and from 2 (w 3): row 1 of L is [-2, 5, -3].
    L = laplacian(adjacency_from_edges([[1, 0, 2], [1, 2, 3]], 3))
    np.testing.assert_array_equal(L, [[0, 0, 0], [-2, 5, -3], [0, 0, 0]])


def test_sparse_laplacian_equals_dense():
    rng = np.random.default_rng(1)
    A = rng.random((30, 30)) * (rng.random((30, 30)) < 0.2)
    np.fill_diagonal(A, 0.0)
    for given in (sp.csr_array(A), sp.coo_matrix(A), sp.csr_matrix(A)):
        L = laplacian(given)
        assert isinstance(L, sp.csr_array)
        np.testing.assert_allclose(L.toarray(), laplacian(A), rtol=0, atol=1e-15)
    assert isinstance(laplacian(A), np.ndarray)
    np.testing.assert_allclose(laplacian(A).sum(axis=1), 0.0, atol=1e-12)


# --- builders -----------------------------------------------------------------------------


def test_complete():
    np.testing.assert_array_equal(complete(3), [[0, 1, 1], [1, 0, 1], [1, 1, 0]])
    np.testing.assert_array_equal(complete(1), [[0]])


def test_directed_cycle_flows_forward():
    # i receives from i - 1 (mod 3): 0 <- 2, 1 <- 0, 2 <- 1.
    np.testing.assert_array_equal(cycle(3), [[0, 0, 1], [1, 0, 0], [0, 1, 0]])


def test_undirected_cycle():
    A = cycle(4, directed=False)
    np.testing.assert_array_equal(A, [[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]])
    np.testing.assert_array_equal(cycle(2, directed=False), [[0, 1], [1, 0]])


def test_path():
    np.testing.assert_array_equal(path(3), [[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(path(3, directed=True), [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(path(1), [[0]])


def test_star():
    np.testing.assert_array_equal(star(3, center=1), [[0, 1, 0], [0, 0, 0], [0, 1, 0]])


def test_paper_leader_row_is_zero():
    A = paper()
    np.testing.assert_array_equal(A[3], 0)
    np.testing.assert_array_equal(A[:3], [[0, 1, 1, 1], [1, 0, 1, 1], [1, 1, 0, 1]])


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: cycle(1), r"n must be an integer >= 2, got 1"),
        (lambda: cycle(3, directed="yes"), r"directed must be True or False, got 'yes'"),
        (lambda: path(0), r"n must be an integer >= 1, got 0"),
        (lambda: star(3, center=3), r"center 3 is not a node of the graph with 3 nodes \(0\.\.2\)"),
        (lambda: complete(2.5), r"n must be an integer >= 1, got 2\.5"),
    ],
)
def test_builders_reject_bad_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_with_leader_dense_and_sparse():
    A = complete(3)
    L = with_leader(A, 1)
    np.testing.assert_array_equal(L, [[0, 1, 1], [0, 0, 0], [1, 1, 0]])
    np.testing.assert_array_equal(A, complete(3))  # input untouched
    S = with_leader(sp.csr_array(A), np.int64(1))
    assert isinstance(S, sp.csr_array)
    assert S.nnz == 4
    np.testing.assert_array_equal(S.toarray(), L)


@pytest.mark.parametrize("leader", [3, -1, 1.0, None])
def test_with_leader_rejects_bad_leader(leader):
    with pytest.raises(ValueError, match=r"leader .* is not a node of the graph with 3 nodes"):
        with_leader(complete(3), leader)


# --- k nearest neighbours -----------------------------------------------------------------


def test_knn_on_a_line_by_hand():
    points = np.array([[0.0, 0], [1, 0], [3, 0], [6, 0], [10, 0]])
    # k = 1: nearest of x = 0, 1, 3, 6, 10 is 1, 0, 1, 3, 6 -> the path 0-1-2-3-4.
    np.testing.assert_array_equal(knn(points, 1).toarray(), path(5))
    # k = 2: {1, 2}, {0, 2}, {1, 3}, {2, 4}, {3, 2}, then symmetrised.
    expected = np.zeros((5, 5))
    for i, j in [(0, 1), (0, 2), (1, 2), (2, 3), (2, 4), (3, 4)]:
        expected[i, j] = expected[j, i] = 1.0
    np.testing.assert_array_equal(knn(points, 2).toarray(), expected)


def test_knn_breaks_ties_by_lower_index():
    # Node 0 is equidistant from 1 and 2; each of 1, 2 has a nearer partner (3, 4).
    points = np.array([[0.0, 0], [1, 0], [-1, 0], [1.5, 0], [-1.5, 0]])
    A = knn(points, 1).toarray()
    assert A[0, 1] == 1.0
    assert A[0, 2] == 0.0
    # Reversing the input order must still pick the lower index among the tied nodes.
    reversed_points = points[[0, 2, 1, 4, 3]]
    B = knn(reversed_points, 1).toarray()
    assert B[0, 1] == 1.0
    assert B[0, 2] == 0.0


@pytest.mark.parametrize("k", [1, 2, 3, 7])
def test_knn_matches_brute_force(k):
    rng = np.random.default_rng(k)
    points = rng.random((30, 2))
    np.testing.assert_array_equal(knn(points, k).toarray(), brute_force_knn(points, k))
    lattice = np.array(list(itertools.product(range(4), range(5))), dtype=float)  # many ties
    np.testing.assert_array_equal(knn(lattice, k).toarray(), brute_force_knn(lattice, k))


def test_knn_with_duplicate_points():
    points = np.array([[0.0, 0], [0, 0], [0, 0], [5, 5]])
    np.testing.assert_array_equal(knn(points, 2).toarray(), brute_force_knn(points, 2))


def test_knn_large_is_sparse_and_has_roots():
    n, k = 10_000, 6
    points = np.random.default_rng(0).random((n, 2))
    A = knn(points, k)
    assert isinstance(A, sp.csr_array)
    assert A.shape == (n, n)
    assert (A != A.T).nnz == 0
    degree = np.diff(A.indptr)
    assert degree.min() >= k
    assert A.nnz <= 2 * n * k
    roots = spanning_tree_roots(A)
    # Undirected: every node is a root when connected, none otherwise.
    components = connected_components(A, directed=False)[0]
    assert roots == (list(range(n)) if components == 1 else [])
    assert isinstance(laplacian(A), sp.csr_array)


@pytest.mark.parametrize(
    ("positions", "k", "match"),
    [
        ([[0, 0], [1, 0]], 2, r"k must be an integer in 1\.\.1 for 2 positions, got 2"),
        ([[0, 0], [1, 0], [2, 0]], 0, r"k must be an integer in 1\.\.2 for 3 positions, got 0"),
        ([[0, 0], [1, 0]], 1.0, r"k must be an integer"),
        ([[0, 0]], 1, r"shape \(n, 2\) with n >= 2, got \(1, 2\)"),
        ([[0, 0, 0], [1, 0, 0]], 1, r"shape \(n, 2\) with n >= 2, got \(2, 3\)"),
        ([[0, 0], [np.nan, 0]], 1, r"positions must be finite"),
    ],
)
def test_knn_rejects_bad_arguments(positions, k, match):
    with pytest.raises(ValueError, match=match):
        knn(positions, k)


# --- spanning-tree roots ------------------------------------------------------------------


def test_roots_of_named_graphs():
    assert spanning_tree_roots(paper()) == [3]
    assert spanning_tree_roots(cycle(5)) == [0, 1, 2, 3, 4]
    assert spanning_tree_roots(path(5, directed=True)) == [0]
    assert spanning_tree_roots(path(4)) == [0, 1, 2, 3]
    assert spanning_tree_roots(star(5, center=2)) == [2]
    assert spanning_tree_roots(complete(1)) == [0]


def test_roots_of_disconnected_graph_is_empty():
    two_components = sp.block_diag([path(3), path(2)], format="csr")
    assert spanning_tree_roots(two_components) == []
    assert spanning_tree_roots(np.zeros((2, 2))) == []


def test_roots_with_two_competing_sources_is_empty():
    # 1 receives from 0 and from 2: both 0 and 2 are sources, neither reaches the other.
    assert spanning_tree_roots(adjacency_from_edges([[1, 0], [1, 2]], 3)) == []


def test_roots_form_a_strong_component():
    # 0 and 1 listen to each other, 2 listens to 1, 3 listens to 2.
    A = adjacency_from_edges([[0, 1], [1, 0], [2, 1], [3, 2]], 4)
    assert spanning_tree_roots(A) == [0, 1]


def test_roots_match_transitive_closure_on_random_digraphs():
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 7))
        A = (rng.random((n, n)) < rng.uniform(0.1, 0.6)).astype(float)
        np.fill_diagonal(A, 0.0)
        assert spanning_tree_roots(A) == brute_force_roots(A)
        assert spanning_tree_roots(sp.csr_array(A)) == brute_force_roots(A)


# --- spectrum -----------------------------------------------------------------------------


def test_paper_eigenvalues_by_hand():
    # Row 3 of L is zero, so det(L - λI) = -λ · det(M - λI) with M the top-left 3x3 block,
    # M = 4I - J (J the all-ones 3x3). J has eigenvalues 3, 0, 0, so M has 1, 4, 4.
    # Hence the spectrum of L is {0, 1, 4, 4}.
    eigenvalues = laplacian_eigenvalues(PAPER_LAPLACIAN)
    assert eigenvalues.dtype == complex
    np.testing.assert_allclose(eigenvalues, [0, 1, 4, 4], atol=1e-12)


@pytest.mark.parametrize("n", [2, 3, 5, 6, 9])
def test_directed_cycle_eigenvalues_closed_form(n):
    # L = I - P with P the cyclic shift, whose eigenvalues are the n-th roots of unity.
    expected = 1 - np.exp(2j * np.pi * np.arange(n) / n)
    eigenvalues = laplacian_eigenvalues(laplacian(cycle(n)))
    assert len(eigenvalues) == n
    distance = np.abs(eigenvalues[:, None] - expected[None, :])
    assert np.all(distance.min(axis=0) < 1e-9)  # each expected value is found
    assert np.all(distance.min(axis=1) < 1e-9)  # and nothing else
    ordered = sorted(eigenvalues, key=lambda z: (round(z.real, 9), round(z.imag, 9)))
    np.testing.assert_allclose(eigenvalues, ordered, atol=1e-9)


def test_undirected_cycle_eigenvalues_closed_form():
    n = 7
    expected = np.sort(2 - 2 * np.cos(2 * np.pi * np.arange(n) / n))
    eigenvalues = laplacian_eigenvalues(sp.csr_array(laplacian(cycle(n, directed=False))))
    np.testing.assert_allclose(eigenvalues, expected, atol=1e-9)


def test_eigenvalues_reject_large_and_bad_input():
    big = laplacian(sp.csr_array(cycle(2001)))
    with pytest.raises(
        ValueError, match=r"n = 2001 nodes, too large .* scipy\.sparse\.linalg\.eigs"
    ):
        laplacian_eigenvalues(big)
    with pytest.raises(ValueError, match=r"square \(n, n\) matrix with n >= 1, got shape \(2, 3\)"):
        laplacian_eigenvalues(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="laplacian entries must be finite"):
        laplacian_eigenvalues([[np.nan, 0], [0, 0]])


# --- dispatcher ---------------------------------------------------------------------------


def test_graph_kinds():
    assert GRAPH_KINDS == ("complete", "cycle", "path", "star", "paper", "knn")


def test_build_dispatches():
    np.testing.assert_array_equal(build("complete", 3), complete(3))
    np.testing.assert_array_equal(build("cycle", 4), cycle(4))
    np.testing.assert_array_equal(build("cycle", 4, directed=False), cycle(4, directed=False))
    np.testing.assert_array_equal(build("path", 4), path(4))
    np.testing.assert_array_equal(build("path", 4, directed=True), path(4, directed=True))
    np.testing.assert_array_equal(build("star", 4, center=2), star(4, center=2))
    np.testing.assert_array_equal(build("paper", 4), paper())
    np.testing.assert_array_equal(build("paper", 4, leader=3), paper())
    points = [[0, 0], [1, 0], [3, 0]]
    knn_graph = build("knn", 3, positions=points, k=1)
    assert isinstance(knn_graph, sp.csr_array)
    np.testing.assert_array_equal(knn_graph.toarray(), path(3))


def test_build_applies_leader():
    np.testing.assert_array_equal(build("complete", 3, leader=0), with_leader(complete(3), 0))
    A = build("knn", 3, positions=[[0, 0], [1, 0], [3, 0]], k=1, leader=1)
    np.testing.assert_array_equal(A.toarray(), [[0, 1, 0], [0, 0, 0], [0, 1, 0]])
    assert spanning_tree_roots(A) == [1]


def test_build_ignores_positions_for_other_kinds():
    np.testing.assert_array_equal(build("complete", 2, positions=[[0, 0], [1, 1]]), complete(2))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"kind": "tree", "n": 3},
            r"unknown graph kind 'tree'; expected one of complete, cycle, path",
        ),
        ({"kind": "paper", "n": 5}, r"'paper' is the report's 4-agent graph: n must be 4, got 5"),
        ({"kind": "paper", "n": 4, "leader": 0}, r"leader must be 3 or None, got 0"),
        (
            {"kind": "paper", "n": 4, "leader": 4},
            r"leader 4 is not a node of the graph with 4 nodes",
        ),
        (
            {"kind": "complete", "n": 3, "directed": True},
            r"directed applies to graph kinds 'cycle'",
        ),
        ({"kind": "star", "n": 3, "k": 2}, r"k applies to graph kind 'knn' only, got k=2"),
        ({"kind": "knn", "n": 3, "k": 1}, r"'knn' needs both positions \(n, 2\) and k"),
        (
            {"kind": "knn", "n": 3, "positions": [[0, 0], [1, 0]], "k": 1},
            r"got 2 positions for n = 3",
        ),
        (
            {"kind": "cycle", "n": 4, "leader": 9},
            r"leader 9 is not a node of the graph with 4 nodes",
        ),
        ({"kind": "star", "n": 4, "center": -1}, r"center -1 is not a node"),
        ({"kind": "complete", "n": 0}, r"n must be an integer >= 1, got 0"),
    ],
)
def test_build_rejects_bad_arguments(kwargs, match):
    kind = kwargs.pop("kind")
    n = kwargs.pop("n")
    with pytest.raises(ValueError, match=match):
        build(kind, n, **kwargs)
