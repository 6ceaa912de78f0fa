"""Planning core: voxel coverage, set cover, log-odds maps, ground truth on a cube."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from activehof.capture.camera_sim import SimulatedCamera
from activehof.geometry.camera import Intrinsics
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.viewspace import ViewSpace, fit_radius
from activehof.geometry.visibility import PointSet, judges_each_point, make_visibility
from activehof.geometry.voxels import VoxelGrid, majority_visible
from activehof.objects.mesh import bounding_radius, object_center, sample_surface
from activehof.planning.base import UnreachableCoverageError, check_alpha
from activehof.planning.coverage import REFERENCE_CHUNK, CoverageState
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.info_gain import LogOddsConfig, LogOddsGrid, logit, march
from activehof.planning.set_cover import greedy_order, min_partial_cover, required_count

SIZE = 48
K = Intrinsics.square(SIZE)


def cube_mesh(side: float = 0.1) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(side, side, side))
    mesh.apply_translation([0, 0, side / 2])
    return mesh


def cube_viewspace(mesh: trimesh.Trimesh) -> ViewSpace:
    c = object_center(mesh)
    return ViewSpace(tuple(c), fit_radius(bounding_radius(mesh, c), K))


def view_at(vs: ViewSpace, az_deg: float, el_deg: float) -> np.ndarray:
    return vs.poses(vs.points_from_angles(np.radians([az_deg]), np.radians([el_deg])))


@pytest.fixture(scope="module")
def cube_truth():
    mesh = cube_mesh()
    vs = cube_viewspace(mesh)
    return GroundTruth(mesh, vs, K, n_points=3000, n_reference=128)


# ---------------------------------------------------------------- voxel coverage


def test_gains_count_only_new_voxels():
    points = np.array([[0.1, 0.1, 0.1], [0.9, 0.1, 0.1], [0.1, 0.9, 0.1], [0.9, 0.9, 0.9]])
    grid = VoxelGrid((0.0, 0.0, 0.0), 0.5, (2, 2, 2))
    state = CoverageState.build(points, grid, past_visibility=np.array([[1, 1, 0, 0]], bool))
    assert state.num_target == 4 and state.num_covered == 2 and state.fraction == 0.5
    cands = np.array([[1, 1, 0, 0], [0, 1, 1, 0], [0, 0, 1, 1]], bool)
    np.testing.assert_array_equal(state.gains(cands), [0, 1, 2])
    state.add(cands[2])
    assert state.fraction == 1.0


def test_reference_views_limit_target():
    points = np.array([[0.1, 0.1, 0.1], [0.9, 0.9, 0.9]])
    grid = VoxelGrid((0.0, 0.0, 0.0), 0.5, (2, 2, 2))
    state = CoverageState.build(points, grid, np.array([[1, 0]], bool))
    state.limit_to_seen(lambda p, poses: np.array([[1, 0], [1, 0]], bool), PointSet(points),
                        np.stack([np.eye(4)] * 2))
    assert state.num_target == 1 and state.fraction == 1.0


class CountingRaycaster(MeshRaycaster):
    """A ray caster that counts the rays it is asked to cast."""

    rays = 0

    def first_hit_distance(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        self.rays += len(origins)
        return super().first_hit_distance(origins, directions)


CUBE = cube_mesh()
CUBE_VS = cube_viewspace(CUBE)
CUBE_PTS = sample_surface(CUBE, 1500, seed=3)[0]
CUBE_RC = CountingRaycaster(CUBE)


@settings(max_examples=10, deadline=None)
@given(n_views=st.integers(1, 30), resolution=st.integers(3, 12), seed=st.integers(0, 50))
def test_limit_to_seen_keeps_the_voxels_of_one_call_with_fewer_rays(n_views, resolution,
                                                                     seed):
    """Reference views asked in chunks, only for the points of voxels no earlier chunk saw,
    keep exactly the voxels that one call on every point and view keeps (ray casting and the
    z-buffer alike); ray casting asks fewer rays once a chunk has seen something."""
    poses = CUBE_VS.poses(CUBE_VS.sample_uniform(n_views, seed))
    grid = VoxelGrid.bounding_cube(CUBE_PTS, resolution)
    for visibility in (make_visibility("exact", K, CUBE_RC), make_visibility("fast", K)):
        state = CoverageState.build(CUBE_PTS, grid)
        expected = majority_visible(visibility(CUBE_PTS, poses), state.inverse,
                                    len(state.voxels)).any(axis=0)
        CUBE_RC.rays = 0
        state.limit_to_seen(visibility, PointSet(CUBE_PTS), poses)
        np.testing.assert_array_equal(state.target, expected)
        if judges_each_point(visibility) and n_views > REFERENCE_CHUNK:
            assert CUBE_RC.rays < n_views * len(CUBE_PTS)


@settings(max_examples=10, deadline=None)
@given(n_taken=st.integers(1, 4), seed=st.integers(0, 50))
def test_open_view_voxels_give_the_gains_of_every_point(n_taken, seed):
    """Candidates scored on the points of the open voxels alone have the gains, and the
    voxels on X − X_V^{1:k}, of candidates scored on every point."""
    rng = np.random.default_rng(seed)
    taken = CUBE_VS.poses(CUBE_VS.sample_uniform(n_taken, rng))
    candidates = CUBE_VS.poses(CUBE_VS.sample_uniform(20, rng))
    grid = VoxelGrid.bounding_cube(CUBE_PTS, 10)
    for visibility in (make_visibility("exact", K, CUBE_RC), make_visibility("fast", K)):
        state = CoverageState.build(CUBE_PTS, grid, visibility(CUBE_PTS, taken))
        full = state.view_voxels(visibility(CUBE_PTS, candidates))
        CUBE_RC.rays = 0
        scored = state.open_view_voxels(visibility, PointSet(CUBE_PTS), candidates)
        np.testing.assert_array_equal(state.gains_of(scored), state.gains_of(full))
        np.testing.assert_array_equal(scored, full & state.open_voxels)
        if judges_each_point(visibility):
            open_points = (state.open_voxels[state.inverse] & (state.inverse >= 0)).sum()
            assert CUBE_RC.rays == len(candidates) * open_points


# ---------------------------------------------------------------- set cover


def brute_force_min(sees: np.ndarray, alpha: float, required: tuple[int, ...]) -> int:
    n, m = sees.shape
    need = required_count(alpha, m)
    others = [j for j in range(n) if j not in required]
    for size in range(0, len(others) + 1):
        for extra in itertools.combinations(others, size):
            if sees[list(required) + list(extra)].any(axis=0).sum() >= need:
                return len(required) + size
    raise AssertionError("infeasible")


def greedy_count(sees: np.ndarray, alpha: float, required: tuple[int, ...]) -> int:
    need = required_count(alpha, sees.shape[1])
    covered = sees[list(required)].any(axis=0)
    count = len(required)
    while covered.sum() < need:
        covered |= sees[int(np.argmax((sees & ~covered).sum(axis=1)))]
        count += 1
    return count


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 100_000), st.sampled_from([0.5, 0.7, 0.9, 1.0]))
def test_set_cover_is_exact_and_below_greedy(seed, alpha):
    rng = np.random.default_rng(seed)
    sees = rng.random((7, 12)) < 0.3
    sees[0] |= rng.random(12) < 0.2
    sees[:, ~sees.any(axis=0)] = True  # keep every case feasible
    chosen = min_partial_cover(sees, alpha, required=[0])
    assert 0 in chosen
    assert sees[chosen].any(axis=0).sum() >= required_count(alpha, 12)
    assert len(chosen) == brute_force_min(sees, alpha, (0,))
    assert len(chosen) <= greedy_count(sees, alpha, (0,))


# derandomized: HiGHS's choice among equally small covers is what is compared, on fixed cases
@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), alpha=st.sampled_from([0.7, 0.8, 0.9]))
def test_set_cover_from_a_first_view_needs_the_candidates_open_voxels_only(seed, alpha):
    """The candidates' voxels that the first (required) view already covers change neither the
    cover nor its playback order (what SetCoverChoice gets: the open voxels only)."""
    rng = np.random.default_rng(seed)
    sees = rng.random((9, 40)) < 0.3
    sees[rng.integers(1, 9, 40), np.arange(40)] = True  # every voxel seen: alpha reachable
    open_only = sees.copy()
    open_only[1:, sees[0]] = False
    full = min_partial_cover(sees, alpha, required=[0])
    assert min_partial_cover(open_only, alpha, required=[0]) == full
    assert greedy_order(open_only, full, start=[0]) == greedy_order(sees, full, start=[0])


def test_set_cover_unreachable_alpha():
    sees = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], bool)
    with pytest.raises(UnreachableCoverageError, match="unreachable"):
        min_partial_cover(sees, 0.75)
    assert min_partial_cover(sees, 0.5) == [0, 1]
    assert min_partial_cover(sees, 0.25) in ([0], [1])


def test_greedy_order_puts_biggest_gain_first():
    sees = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1]], bool)
    assert greedy_order(sees, [0, 1, 2], start=[0]) == [2, 1]


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.01, float("nan")])
def test_check_alpha_rejects(alpha):
    with pytest.raises(UnreachableCoverageError):
        check_alpha(alpha)


# ---------------------------------------------------------------- log-odds map


def test_log_odds_update_and_clamp():
    grid = VoxelGrid((0.0, 0.0, 0.0), 1.0, (4, 1, 1))
    cfg = LogOddsConfig()
    m = LogOddsGrid(grid, cfg)
    assert np.allclose(m.probability, 0.5) and not m.observed.any()
    m.update(np.array([0]), np.array([0, 1, -1]))  # the hit takes precedence over the miss
    assert m.logodds[0] == pytest.approx(logit(cfg.p_hit))
    assert m.logodds[1] == pytest.approx(logit(cfg.p_miss))
    assert m.observed.tolist() == [True, True, False, False]
    for _ in range(50):
        m.update(np.array([0]), np.array([1]))
    assert m.probability[0] == pytest.approx(cfg.p_max)
    assert m.probability[1] == pytest.approx(cfg.p_min)
    # Two hits after the clamp: p moves back at the normal rate.
    m.update(np.array([1]), np.array([], dtype=np.int64))
    assert m.logodds[1] == pytest.approx(logit(cfg.p_min) + logit(cfg.p_hit))


def test_march_lists_each_voxel_once_in_order():
    grid = VoxelGrid((0.0, 0.0, 0.0), 1.0, (4, 1, 1))
    ids = march(grid, np.array([[-1.0, 0.5, 0.5]]), np.array([[1.0, 0.0, 0.0]]),
                np.array([np.inf]))
    assert ids[ids >= 0].tolist() == [0, 1, 2, 3]
    ids = march(grid, np.array([[-1.0, 0.5, 0.5]]), np.array([[1.0, 0.0, 0.0]]),
                np.array([2.5]))
    assert ids[ids >= 0].tolist() == [0, 1]


def test_integrate_depth_and_rear_side_gain():
    mesh = cube_mesh()
    vs = cube_viewspace(mesh)
    grid = VoxelGrid.cube(object_center(mesh), 0.16, 16)
    m = LogOddsGrid(grid)
    front = view_at(vs, 0, 30)[0]
    m.integrate(SimulatedCamera(mesh, K).capture(front))
    p = m.probability
    # The +x face, which the camera sees, lies on the boundary x = 0.05 between two voxels:
    # its hits fall into one of them (which one, the last float bit of the hit decides).
    face = np.array([[0.0499, 0.0, 0.05], [0.0501, 0.0, 0.05]])
    gap = np.array([[0.075, 0.0, 0.05]])  # between the camera and that face
    inside = np.array([[-0.02, 0.0, 0.05]])  # behind the face
    assert p[grid.flat_index(face)].max() > 0.5
    assert p[grid.flat_index(gap)[0]] < 0.5
    assert not m.observed[grid.flat_index(inside)[0]]
    coarse = K.resized(16, 16)
    back = view_at(vs, 180, 30)[0]
    assert m.gain(front, coarse, "rear-side-voxel") < m.gain(back, coarse, "rear-side-voxel")
    assert (m.gain(front, coarse, "unobserved-voxel")
            < m.gain(back, coarse, "unobserved-voxel"))
    with pytest.raises(ValueError, match="unknown information metric"):
        m.gain(front, coarse, "entropy")


# ---------------------------------------------------------------- ground truth on a cube


def test_cube_ground_truth_known_fractions(cube_truth):
    gt = cube_truth
    # The base rests on the table: one face of six is never visible from W.
    assert gt.external_fraction == pytest.approx(5 / 6, abs=0.03)
    vs = gt.viewspace
    # From a diagonal view: the top and two sides, 3 of the 5 visible faces.
    assert gt.coverage(view_at(vs, 45, 30)) == pytest.approx(0.6, abs=0.03)
    # Two opposite diagonal views see all five.
    both = np.concatenate([view_at(vs, 45, 30), view_at(vs, 225, 30)])
    assert gt.coverage(both) > 0.99
    curve = gt.coverage_curve(both)
    assert curve[0] == pytest.approx(0.6, abs=0.03) and curve[1] > 0.99


# ---------------------------------------------------------------- greedy tie-breaking


def _greedy_with_gains(gains: np.ndarray, taken: np.ndarray, tolerance: float,
                       explore_after: float = 0.0, spread_weight: float = 0.0):
    """The greedy rule, choosing for candidates that see exactly gains[c] of 20 open voxels
    with one view ``taken`` (a ChoiceContext made by hand: all a choice rule reads)."""
    from activehof.planning.choice import ChoiceContext, GreedyChoice

    rule = GreedyChoice(tie_tolerance=tolerance, explore_after=explore_after,
                        spread_weight=spread_weight)
    n_voxels = 20

    def choose(candidates: np.ndarray) -> int:
        sees = np.arange(n_voxels)[None, :] < np.asarray(gains)[:len(candidates), None]
        return rule.choose(ChoiceContext.build(
            candidates, sees.sum(axis=1), sees, np.ones(n_voxels, bool),
            np.zeros(n_voxels, bool), taken[None], np.zeros((1, n_voxels), bool)))
    return choose


def _near_far_other() -> tuple[np.ndarray, np.ndarray]:
    """A view taken at azimuth 0 and three candidates: 20 degrees from it, opposite, 90."""
    vs = ViewSpace(radius=0.5, min_elevation_deg=0)
    taken = view_at(vs, 0, 10)[0]
    near, far, other = view_at(vs, 20, 10)[0], view_at(vs, 180, 10)[0], view_at(vs, 90, 10)[0]
    return taken, np.stack([near, far, other])


def test_ties_go_to_the_candidate_farthest_from_the_taken_views():
    taken, candidates = _near_far_other()
    # exact ties between 0 and 1: the far one wins; a smaller gain never does
    assert _greedy_with_gains(np.array([5, 5, 4]), taken, 0.0)(candidates) == 1
    assert _greedy_with_gains(np.array([6, 5, 4]), taken, 0.0)(candidates) == 0
    # within 5 % of |X| = 20 voxels (one voxel): 6 and 5 tie, and the far view is taken
    assert _greedy_with_gains(np.array([6, 5, 4]), taken, 0.05)(candidates) == 1
    # ... but only once the own estimate reached explore_after (Algorithm 1 until then)
    before = _greedy_with_gains(np.array([6, 5, 4]), taken, 0.05, explore_after=0.5)
    assert before(candidates) == 0
    with pytest.raises(ValueError, match="tie_tolerance"):
        _greedy_with_gains(np.array([1]), taken, 1.5)


def test_the_spread_weight_trades_a_little_gain_for_a_view_far_from_the_taken_ones():
    taken, candidates = _near_far_other()
    # 6 / 20 beside the taken view against 5 / 20 opposite it: 0.30 + 0.15 x 20 / 180 < 0.25 +
    # 0.15 x 1, so the weight takes the far view; without it, the larger gain
    assert _greedy_with_gains(np.array([6, 5, 4]), taken, 0.0)(candidates) == 0
    assert _greedy_with_gains(np.array([6, 5, 4]), taken, 0.0, spread_weight=0.15)(
        candidates) == 1
    # ... but a much larger gain still wins (0.60 + 0.02 > 0.25 + 0.15), from the first choice on
    assert _greedy_with_gains(np.array([12, 5, 4]), taken, 0.0, spread_weight=0.15)(
        candidates) == 0
    with pytest.raises(ValueError, match="spread_weight"):
        _greedy_with_gains(np.array([1]), taken, 0.0, spread_weight=-0.1)
