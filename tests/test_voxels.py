"""Voxel grids: indexing, the majority rule, occupancy IoU, voting and entropy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from activehof.geometry.voxels import (
    VoxelGrid,
    binary_entropy,
    majority_visible,
    occupancy,
    occupancy_iou,
    voting_probability,
    voxel_keys,
    voxel_membership,
    voxelize_labels,
)

UNIT = VoxelGrid(origin=(0.0, 0.0, 0.0), voxel_size=1.0, dims=(2, 2, 2))

coords = st.floats(-5, 5, allow_nan=False, width=32)
point_arrays = arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=coords)


def test_cube_and_flat_index():
    grid = VoxelGrid.cube([0.0, 0.0, 0.0], side=2.0, resolution=4)
    assert grid.voxel_size == 0.5 and grid.dims == (4, 4, 4) and grid.origin == (-1, -1, -1)
    pts = np.array([[-0.9, -0.9, -0.9], [0.9, 0.9, 0.9], [0.1, -0.6, 0.6], [1.5, 0, 0]])
    assert grid.flat_index(pts).tolist() == [0, 63, 2 * 16 + 0 * 4 + 3, -1]
    np.testing.assert_allclose(grid.centers([0]), [[-0.75, -0.75, -0.75]])


def test_bounding_cube_holds_points_with_pad():
    pts = np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 0.05]])
    grid = VoxelGrid.bounding_cube(pts, resolution=10, pad=0.05)
    np.testing.assert_allclose(grid.side, [0.22] * 3)
    assert np.all(grid.flat_index(pts) >= 0)
    with pytest.raises(ValueError, match="zero extent"):
        VoxelGrid.bounding_cube(np.ones((3, 3)), resolution=4)


def test_bad_grid_and_points_are_refused():
    with pytest.raises(ValueError, match="voxel_size"):
        VoxelGrid((0, 0, 0), 0.0, (2, 2, 2))
    with pytest.raises(ValueError, match="dims"):
        VoxelGrid((0, 0, 0), 1.0, (2, 0, 2))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        UNIT.flat_index(np.zeros((4, 2)))


def test_majority_rule_and_tie():
    pts = np.array([
        [0.5, 0.5, 0.5], [0.4, 0.5, 0.5], [0.6, 0.5, 0.5],   # voxel 0: 2 visible of 3 -> True
        [1.5, 0.5, 0.5], [1.4, 0.5, 0.5], [1.6, 0.5, 0.5],   # voxel 4: 1 visible of 3 -> False
        [0.5, 1.5, 0.5], [0.5, 1.6, 0.5],                    # voxel 2: 1 of 2 (tie) -> True
        [1.5, 1.5, 1.5],                                     # voxel 7: 0 of 1 -> False
        [5.0, 5.0, 5.0],                                     # outside: ignored
    ])
    labels = np.array([1, 1, 0, 1, 0, 0, 1, 0, 0, 1], dtype=bool)
    ids, majority = voxelize_labels(pts, labels, UNIT)
    assert ids.tolist() == [0, 2, 4, 7]
    assert majority.tolist() == [True, True, False, False]
    with pytest.raises(ValueError, match="labels"):
        voxelize_labels(pts, labels[:3], UNIT)


@settings(max_examples=40, deadline=None)
@given(points=point_arrays, seed=st.integers(0, 2**32 - 1), views=st.integers(1, 4),
       resolution=st.integers(1, 6))
def test_majority_rule_counts_each_voxels_points(points, seed, views, resolution):
    """The one majority rule: a voxel is seen when at least half of its points are (a tie
    counts as seen), counted point by point here; voxelize_labels is the same rule."""
    rng = np.random.default_rng(seed)
    labels = rng.random((views, len(points))) < rng.random()
    grid = VoxelGrid.cube(np.zeros(3), 8.0, resolution)
    voxels, inverse = voxel_membership(points, grid)
    seen = majority_visible(labels, inverse, len(voxels))
    assert seen.shape == (views, len(voxels)) and seen.dtype == bool
    flat = grid.flat_index(points)
    np.testing.assert_array_equal(voxels, np.unique(flat[flat >= 0]))
    for v in range(views):
        for m, voxel in enumerate(voxels):
            mine = labels[v, flat == voxel]
            assert seen[v, m] == (mine.sum() >= len(mine) - mine.sum())
        ids, label = voxelize_labels(points, labels[v], grid)
        np.testing.assert_array_equal(ids, voxels)
        np.testing.assert_array_equal(label, seen[v])


def test_occupancy_grid():
    occ = occupancy(np.array([[0.5, 0.5, 0.5], [1.5, 0.2, 1.9], [9.0, 0, 0]]), UNIT)
    assert occ.shape == (2, 2, 2) and occ.sum() == 2 and occ[0, 0, 0] and occ[1, 0, 1]


def test_iou_hand_computed():
    true = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    # bounding cube: side 1.1, origin -0.05, voxel 0.55 -> true occupies (0,0,0) and (1,1,1)
    assert occupancy_iou(true, true, resolution=2) == 1.0
    assert occupancy_iou(true + 3.0, true, resolution=2) == 0.0
    half = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # (0,0,0) shared, (0,1,0) extra
    assert occupancy_iou(half, true, resolution=2) == pytest.approx(1 / 3)
    # a far-away predicted point is a false voxel, not clipped away
    scattered = np.vstack([true, [[10.0, 10.0, 10.0]]])
    assert occupancy_iou(scattered, true, resolution=2) == pytest.approx(2 / 3)
    assert occupancy_iou(np.zeros((0, 3)), true) == 0.0


def test_voting_and_entropy():
    a = np.array([[0.5, 0.5, 0.5]])
    b = np.array([[0.5, 0.5, 0.5], [1.5, 1.5, 1.5]])
    prob = voting_probability([a, b], UNIT)
    assert prob[0, 0, 0] == 1.0 and prob[1, 1, 1] == 0.5 and prob.sum() == 1.5
    h = binary_entropy(prob)
    assert h[0, 0, 0] == 0.0 and h[1, 1, 1] == pytest.approx(1.0) and h[0, 1, 0] == 0.0
    assert binary_entropy(0.25) == pytest.approx(0.8112781245)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        binary_entropy([1.5])
    with pytest.raises(ValueError, match="at least one"):
        voting_probability([], UNIT)


@settings(max_examples=60, deadline=None)
@given(point_arrays, st.floats(0.05, 2.0))
def test_keys_agree_with_flat_index(points, size):
    """Two points share an unbounded key exactly when they share a voxel of a grid holding both."""
    origin = np.array([-6.0, -6.0, -6.0])
    grid = VoxelGrid(tuple(origin), size, (int(np.ceil(12 / size)),) * 3)
    flat = grid.flat_index(points)
    keys = voxel_keys(points, size, origin)
    assert np.all(flat >= 0)
    same_flat = flat[:, None] == flat[None, :]
    same_key = keys[:, None] == keys[None, :]
    assert np.array_equal(same_flat, same_key)


@settings(max_examples=60, deadline=None)
@given(point_arrays, point_arrays)
def test_iou_is_a_similarity(a, b):
    if np.ptp(b, axis=0).max() <= 0:
        return  # a true set must span a bounding cube
    iou = occupancy_iou(a, b, resolution=8)
    assert 0.0 <= iou <= 1.0
    assert occupancy_iou(b, b, resolution=8) == 1.0
