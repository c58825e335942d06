"""Tests of pmform.formation against hand-computed offsets and errors (report §III.A, def. 2)."""

import doctest

import numpy as np
import pytest

from pmform import formation
from pmform.core.formation import FORMATION_SHAPES, formation_error, offsets, slots

S2 = np.sqrt(2.0)


def pairwise_distances(points):
    return np.linalg.norm(points[:, None] - points[None], axis=-1)


def test_docstring_examples():
    assert doctest.testmod(formation).failed == 0


def test_formation_shapes():
    assert FORMATION_SHAPES == ("rectangle", "line", "wedge", "polygon", "grid", "offsets")


# --- shapes -------------------------------------------------------------------------------


def test_rectangle_corners_centred():
    h = offsets("rectangle", 4, size=(2.0, 1.0))
    np.testing.assert_allclose(h, [[-1, -0.5], [1, -0.5], [1, 0.5], [-1, 0.5]])


def test_rectangle_corners_relative_to_leader():
    h = offsets("rectangle", 4, size=(2.0, 1.0), leader=2)
    # Corners (0,0), (2,0), (2,1), (0,1) minus corner 2 = (2, 1).
    np.testing.assert_allclose(h, [[-2, -1], [0, -1], [0, 0], [-2, 0]])


def test_rectangle_defaults_to_square_of_spacing():
    np.testing.assert_allclose(
        offsets("rectangle", 4, spacing=3.0, leader=0), [[0, 0], [3, 0], [3, 3], [0, 3]]
    )
    np.testing.assert_allclose(
        offsets("rectangle", 4, size=3.0), offsets("rectangle", 4, spacing=3)
    )


def test_rectangle_perimeter_for_other_counts():
    # Perimeter of 2 x 1 is 6; six agents 1 apart, counter-clockwise from (0, 0).
    h = offsets("rectangle", 6, size=(2, 1), leader=0)
    np.testing.assert_allclose(h, [[0, 0], [1, 0], [2, 0], [2, 1], [1, 1], [0, 1]], atol=1e-12)
    # Square of side 2, eight agents: corners and edge midpoints.
    h = offsets("rectangle", 8, size=2.0, leader=0)
    expected = [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1]]
    np.testing.assert_allclose(h, expected, atol=1e-12)


def test_line():
    np.testing.assert_allclose(offsets("line", 3, spacing=2.0), [[-2, 0], [0, 0], [2, 0]])


def test_wedge_by_hand():
    s = 2.0
    h = offsets("wedge", 5, spacing=s, leader=0)
    expected = np.array([[0, 0], [-1, 1], [-1, -1], [-2, 2], [-2, -2]]) * s / S2
    np.testing.assert_allclose(h, expected, atol=1e-12)
    # Consecutive agents on one arm are `spacing` apart.
    assert np.linalg.norm(h[3] - h[1]) == pytest.approx(s)
    assert np.linalg.norm(h[2] - h[0]) == pytest.approx(s)


@pytest.mark.parametrize("n", [3, 5, 8])
def test_polygon_vertices_on_circle(n):
    radius = 3.0
    h = offsets("polygon", n, size=radius)
    np.testing.assert_allclose(h.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), radius)
    np.testing.assert_allclose(h[0], [radius, 0.0], atol=1e-12)
    side = np.linalg.norm(np.diff(np.vstack([h, h[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(side, 2 * radius * np.sin(np.pi / n))


def test_polygon_radius_defaults_to_spacing():
    np.testing.assert_allclose(np.linalg.norm(offsets("polygon", 6, spacing=1.5), axis=1), 1.5)


def test_grid():
    # n = 5 -> ceil(sqrt(5)) = 3 columns, filled row by row.
    h = offsets("grid", 5, spacing=2.0, leader=0)
    np.testing.assert_allclose(h, [[0, 0], [2, 0], [4, 0], [0, 2], [2, 2]])
    square = offsets("grid", 9, spacing=0.5)
    distances = pairwise_distances(square)
    np.fill_diagonal(distances, np.inf)
    np.testing.assert_allclose(distances.min(axis=1), 0.5)


def test_explicit_offsets_are_centred_or_leader_relative():
    points = [[0, 0], [4, 0], [2, 3]]
    np.testing.assert_allclose(offsets("offsets", 3, points=points), [[-2, -1], [2, -1], [0, 2]])
    np.testing.assert_allclose(
        offsets("offsets", 3, points=points, leader=1), [[-4, 0], [0, 0], [-2, 3]]
    )


def test_single_agent():
    for shape in ("rectangle", "line", "wedge", "polygon", "grid"):
        np.testing.assert_allclose(offsets(shape, 1), [[0, 0]], atol=1e-12)


def test_rotation_by_quarter_turn_maps_x_to_y():
    h = offsets("offsets", 2, points=[[0, 0], [1, 0]], leader=0, rotation=np.pi / 2)
    np.testing.assert_allclose(h, [[0, 0], [0, 1]], atol=1e-12)
    h = offsets("line", 2, leader=0, rotation=np.pi / 2)
    np.testing.assert_allclose(h, [[0, 0], [0, 1]], atol=1e-12)


@pytest.mark.parametrize("shape", ["rectangle", "wedge", "polygon", "grid"])
def test_rotation_is_a_rotation(shape):
    h0 = offsets(shape, 7)
    h = offsets(shape, 7, rotation=0.7)
    np.testing.assert_allclose(pairwise_distances(h), pairwise_distances(h0), atol=1e-12)
    cross = h0[:, 0] * h[:, 1] - h0[:, 1] * h[:, 0]
    dot = np.sum(h0 * h, axis=1)
    moved = np.linalg.norm(h0, axis=1) > 1e-9
    np.testing.assert_allclose(np.arctan2(cross, dot)[moved], 0.7)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("circle", 3), {}, r"unknown formation shape 'circle'; expected one of rectangle, line"),
        (("line", 0), {}, r"n must be an integer >= 1, got 0"),
        (("line", 2.0), {}, r"n must be an integer >= 1, got 2\.0"),
        (("line", 3), {"spacing": 0}, r"spacing must be a finite number > 0, got 0"),
        (("line", 3), {"spacing": -1.0}, r"spacing must be a finite number > 0, got -1\.0"),
        (("line", 3), {"spacing": float("nan")}, r"spacing must be a finite number > 0"),
        (("line", 3), {"rotation": "90"}, r"rotation must be a finite angle in radians"),
        (("rectangle", 4), {"size": (1, -2)}, r"rectangle height must be a finite number > 0"),
        (("rectangle", 4), {"size": (1, 2, 3)}, r"size must be \(width, height\) or one number"),
        (("polygon", 4), {"size": 0}, r"polygon size \(circumradius\) must be a finite number > 0"),
        (("line", 3), {"size": 2}, r"size applies to shapes 'rectangle' and 'polygon' only"),
        (("grid", 3), {"points": [[0, 0]]}, r"points applies to shape 'offsets' only"),
        (("offsets", 3), {}, r"shape 'offsets' needs points"),
        (("offsets", 3), {"points": [[0, 0], [1, 1]]}, r"shape \(3, 2\) for n = 3 agents, got"),
        (("offsets", 2), {"points": [[0, 0], [1, np.inf]]}, r"points must be finite"),
        (("offsets", 2), {"points": [[0, 0], [1]]}, r"points must be a \(2, 2\) array of numbers"),
        (
            ("line", 3),
            {"leader": 3},
            r"leader 3 is not an agent of the 3-agent formation \(0\.\.2\)",
        ),
        (("line", 3), {"leader": np.int64(-1)}, r"leader -1 is not an agent"),
    ],
)
def test_offsets_reject_bad_arguments(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        offsets(*args, **kwargs)


# --- formation error and slots ------------------------------------------------------------


@pytest.mark.parametrize("leader", [None, 0, 3])
def test_error_is_zero_in_formation(leader):
    h = offsets("rectangle", 4, size=(2, 1))
    error = formation_error(h + [3.0, -2.0], h, leader=leader)
    assert isinstance(error, float)
    assert error == pytest.approx(0.0, abs=1e-12)


def test_error_by_hand():
    h = np.array([[-0.5, 0.0], [0.5, 0.0]])
    x = np.array([[0.0, 0.0], [2.0, 0.0]])
    # e = x - h = (0.5, 0), (1.5, 0).
    # No leader: c = (1, 0), both agents 0.5 from their slots -> RMS 0.5.
    assert formation_error(x, h) == pytest.approx(0.5)
    # Leader 0: c = (0.5, 0), distances 0 and 1 -> RMS sqrt(1/2).
    assert formation_error(x, h, leader=0) == pytest.approx(np.sqrt(0.5))


def test_error_one_agent_displaced():
    h = offsets("rectangle", 4)
    x = h + [10.0, 10.0]
    x[3] += [0.0, 1.0]
    # No leader: c moves by (0, 1/4); distances 1/4, 1/4, 1/4, 3/4 -> sqrt(12/64) = sqrt(3)/4.
    assert formation_error(x, h) == pytest.approx(np.sqrt(3) / 4)
    # Leader 0: distances 0, 0, 0, 1 -> sqrt(1/4) = 1/2; the leader counts in N.
    assert formation_error(x, h, leader=0) == pytest.approx(0.5)


def test_error_vectorized_over_time():
    h = offsets("rectangle", 4)
    frames = np.stack([h + [1.0, 1.0], h + [10.0, 10.0], h + [5.0, 0.0]])
    frames[1, 3] += [0.0, 1.0]
    frames[2, 0] += [2.0, 0.0]
    for leader in (None, 1):
        error = formation_error(frames, h, leader=leader)
        assert error.shape == (3,)
        expected = [formation_error(frame, h, leader=leader) for frame in frames]
        np.testing.assert_allclose(error, expected)
    np.testing.assert_allclose(formation_error(frames, h)[:2], [0.0, np.sqrt(3) / 4], atol=1e-12)
    batch = np.stack([frames, frames[::-1]])
    assert formation_error(batch, h).shape == (2, 3)


def test_slots_by_hand():
    h = np.array([[-0.5, 0.0], [0.5, 0.0]])
    x = np.array([[0.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(slots(x, h), [[0.5, 0.0], [1.5, 0.0]])
    np.testing.assert_allclose(slots(x, h, leader=0), [[0.0, 0.0], [1.0, 0.0]])


def test_slots_in_formation_are_the_positions():
    h = offsets("wedge", 5, spacing=2.0)
    x = h + [4.0, -1.0]
    np.testing.assert_allclose(slots(x, h), x)
    np.testing.assert_allclose(slots(x, h, leader=2), x)
    rms_to_slots = np.sqrt(np.mean(np.sum((x - slots(x, h)) ** 2, axis=-1)))
    assert rms_to_slots == pytest.approx(formation_error(x, h), abs=1e-12)


def test_error_and_slots_reject_bad_arguments():
    h = offsets("line", 3)
    with pytest.raises(ValueError, match=r"positions must have shape \(\.\.\., 3, 2\) to match h"):
        formation_error(np.zeros((4, 2)), h)
    with pytest.raises(ValueError, match=r"offsets h must have shape \(N, 2\), got \(3,\)"):
        slots(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match=r"leader 3 is not an agent of the 3-agent formation"):
        formation_error(np.zeros((3, 2)), h, leader=3)


def brute_assignment_cost(x, h, fixed):
    """The least summed squared start-to-slot distance over every permutation of the free
    agents' slots (the fixed agent on its own)."""
    import itertools

    free = [i for i in range(len(x)) if i != fixed]
    best = np.inf
    for perm in itertools.permutations(free):
        slot = np.arange(len(x))
        slot[free] = perm
        best = min(best, float(((x - h[slot]) ** 2).sum()))
    return best


@pytest.mark.parametrize("seed", range(8))
def test_assign_finds_the_least_summed_squared_distance_of_all_permutations(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    x, h = rng.uniform(-10, 10, (n, 2)), offsets("polygon", n, spacing=4.0)
    fixed = None if seed % 2 else int(rng.integers(0, n))
    slot = formation.assign(x, h, fixed=fixed)
    assert sorted(slot.tolist()) == list(range(n))
    if fixed is not None:
        assert slot[fixed] == fixed
    cost = float(((x - h[slot]) ** 2).sum())
    assert cost == pytest.approx(brute_assignment_cost(x, h, fixed), rel=1e-12)
    # where the formation stands, and its scale, do not change the assignment
    np.testing.assert_array_equal(formation.assign(x, 3.0 * h + [50.0, -7.0], fixed), slot)


def test_assign_in_parts_comes_within_a_percent_of_the_exact_optimum():
    """1000 agents from a random box to a grid, in parts of at most 128 (the default) and
    of 1000 (one exact piece): the parts' summed squared distance within 1 % of it."""
    rng = np.random.default_rng(5)
    x, h = rng.uniform(0, 150, (1000, 2)), offsets("grid", 1000, spacing=3.0, leader=0)
    exact = formation.assign(x, h, fixed=0, block=1000)
    parts = formation.assign(x, h, fixed=0)
    assert sorted(parts.tolist()) == list(range(1000)) and parts[0] == 0
    optimum = float(((x - h[exact]) ** 2).sum())
    assert optimum <= float(((x - h[parts]) ** 2).sum()) < 1.01 * optimum
    with pytest.raises(ValueError, match="block"):
        formation.assign(x, h, block=0)


def test_assign_by_hand_two_agents_started_on_each_others_slots():
    """Each keeps still on the slot it starts on, unless it is the fixed leader."""
    x = np.array([[10.0, 0.0], [0.0, 0.0]])
    h = np.array([[0.0, 0.0], [10.0, 0.0]])
    np.testing.assert_array_equal(formation.assign(x, h), [1, 0])  # each goes nowhere
    np.testing.assert_array_equal(formation.assign(x, h, fixed=0), [0, 1])
