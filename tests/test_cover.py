"""The replanned cover planners: exact partial covers, their fallbacks, tours, and episodes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from activehof.objects.mesh import sample_surface
from activehof.planning import (
    CoveragePlanner,
    EpisodeSettings,
    EpisodeViews,
    FixedCandidates,
    ResampledCandidates,
    TrueSurfaceBelief,
    UnreachableCoverageError,
    first_view,
    make_planner,
    run_episode,
)
from activehof.planning.choice import ChoiceContext
from activehof.planning.cover import (
    ReplannedCoverChoice,
    angle_costs,
    tour_length,
    tour_order,
)
from activehof.planning.options import CoverOptions
from activehof.planning.registry import planner_spec
from activehof.planning.scene import PlanningScene, plan
from activehof.planning.set_cover import (
    greedy_partial_cover,
    min_partial_cover,
    other_covers,
    required_count,
    solve_partial_cover,
)

# The textbook case where greedy is not optimal: S0 covers 4 of 6, S1 and S2 cover all 6.
SETS = np.array([[1, 1, 1, 1, 0, 0],
                 [1, 0, 1, 0, 1, 0],
                 [0, 1, 0, 1, 0, 1]], bool)


def test_exact_cover_beats_greedy_where_greedy_is_myopic():
    assert greedy_partial_cover(SETS, 6) == [0, 1, 2]
    solution = solve_partial_cover(SETS, 6)
    assert solution.views == [1, 2] and solution.optimal
    assert solve_partial_cover(SETS, 6, reduce=False).views == [1, 2]
    assert solve_partial_cover(SETS, 4).views == [0]
    assert solve_partial_cover(SETS, 6, required=[0]).views == [0, 1, 2]
    with pytest.raises(UnreachableCoverageError):
        solve_partial_cover(SETS[:1], 5)


def _context(sees: np.ndarray, candidates: np.ndarray | None = None) -> ChoiceContext:
    """All a choice rule reads, on a hand-made set system: candidates seeing ``sees`` (n, M),
    nothing covered yet, one view taken (at the identity) that sees nothing."""
    n, m = sees.shape
    candidates = np.zeros((n, 4, 4)) if candidates is None else candidates
    return ChoiceContext.build(candidates, sees.sum(1), sees, np.ones(m, bool),
                               np.zeros(m, bool), np.eye(4)[None], np.zeros((1, m), bool))


def test_the_cover_keeps_the_greedy_view_unless_it_costs_a_view():
    # Every pair of these three covers all six elements: view 0 (the greedy pick, gain 5)
    # belongs to a minimum cover, so the cover planner takes it, whichever cover HiGHS returns.
    ties = np.array([[1, 1, 1, 1, 1, 0],
                     [0, 0, 1, 1, 1, 1],
                     [1, 1, 0, 0, 0, 1]], bool)
    choice = ReplannedCoverChoice(1.0)
    assert choice.choose(_context(ties)) == 0
    assert choice.views_left() == 2
    # In the textbook case greedy's first view costs a view: the cover leaves it.
    picked = choice.choose(_context(SETS))
    assert picked in (1, 2) and choice.views_left() == 2


# Two minimum covers of four elements: {0, 1} and {2, 3}; view 4 sees one element.
TWO_COVERS = np.array([[1, 1, 0, 0],
                       [0, 0, 1, 1],
                       [1, 0, 1, 0],
                       [0, 1, 0, 1],
                       [1, 0, 0, 0]], bool)


def test_other_covers_enumerates_the_other_minimum_covers():
    first = solve_partial_cover(TWO_COVERS, 4).views
    others = other_covers(TWO_COVERS, 4, first, count=5)
    assert sorted([first, *others]) == [[0, 1], [2, 3]]
    assert other_covers(TWO_COVERS, 3, [0, 1], count=0) == []
    with pytest.raises(UnreachableCoverageError):
        other_covers(TWO_COVERS[:1], 4, [0], count=2)


def test_the_cover_plus_tour_objective_visits_the_cover_with_the_shortest_tour():
    # Node 0 is the camera. Views 0 and 1 are far from it and from each other, 2 and 3 near:
    # with alternatives the cover {2, 3} wins whichever cover HiGHS returns first.
    positions = np.array([0.0, 10.0, -10.0, 1.0, 2.0, 5.0])  # camera, views 0..4 on a line

    def line_costs(current, poses):
        nodes = [0, *(int(p[0, 3]) + 1 for p in poses)]
        return np.abs(positions[nodes][:, None] - positions[nodes][None, :])

    candidates = np.tile(np.eye(4), (5, 1, 1))
    candidates[:, 0, 3] = np.arange(5)  # each pose names its view, for line_costs
    for alternatives in (2, 5):
        choice = ReplannedCoverChoice(1.0, order="arm-tour", tour_costs=line_costs,
                                      alternatives=alternatives)
        assert choice.choose(_context(TWO_COVERS, candidates)) == 2
        assert choice.last is not None and choice.last.views == [2, 3]
    with pytest.raises(ValueError, match="needs a robot"):
        ReplannedCoverChoice(0.9, order="arm-tour")
    with pytest.raises(ValueError, match="alternatives"):
        ReplannedCoverChoice(0.9, order="tour", alternatives=0)
    with pytest.raises(ValueError, match="tour"):
        ReplannedCoverChoice(0.9, order="gain", alternatives=4)
    with pytest.raises(ValueError, match="tour"):
        CoverOptions(alternatives=4)


def test_tour_order_follows_the_costs_and_tour_length_adds_them_up():
    costs = np.array([[0, 5, 1, 9],
                      [5, 0, 2, 1],
                      [1, 2, 0, 6],
                      [9, 1, 6, 0]], float)
    order = tour_order(costs)
    assert order == [1, 0, 2]  # nodes 2, 1, 3: 1 + 2 + 1
    assert tour_length(costs, order) == pytest.approx(4.0)
    blocked = costs.copy()
    blocked[2, 1] = blocked[1, 2] = np.inf  # an unreachable move is taken last, if at all
    assert tour_length(blocked, tour_order(blocked)) < np.inf
    assert tour_order(costs[:2, :2]) == [0] and tour_order(costs[:1, :1]) == []


def test_a_time_limited_solve_still_returns_a_valid_cover():
    sees = np.random.default_rng(0).random((120, 1500)) < 0.04
    need = int(0.95 * sees.any(axis=0).sum())
    solution = solve_partial_cover(sees, need, time_limit=0.05)
    assert sees[solution.views].any(axis=0).sum() >= need
    assert len(solution.views) <= len(greedy_partial_cover(sees, need))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 9))
def test_the_tour_is_a_permutation_no_longer_than_nearest_neighbour(seed, n):
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    start = np.array([0.0, 0.0, 1.0])
    points = np.concatenate([start[None], dirs])
    order = tour_order(np.arccos(np.clip(points @ points.T, -1.0, 1.0)))
    assert sorted(order) == list(range(n))

    def length(path):
        pts = np.concatenate([start[None], dirs[path]])
        return np.arccos(np.clip((pts[:-1] * pts[1:]).sum(1), -1, 1)).sum()

    nn, left = [], list(range(n))
    here = start
    while left:
        j = min(left, key=lambda i: np.arccos(np.clip(here @ dirs[i], -1, 1)))
        nn.append(j)
        left.remove(j)
        here = dirs[j]
    assert length(order) <= length(nn) + 1e-9


def test_angle_costs_price_the_angles_between_the_optical_axes():
    from activehof.geometry.viewspace import ViewSpace

    vs = ViewSpace(center=(0.0, 0.0, 0.05), radius=0.3)
    poses = vs.poses(vs.fibonacci(5))
    costs = angle_costs(poses[0], poses[1:])
    axes = poses[:, :3, 2]
    expected = np.arccos(np.clip(axes @ axes.T, -1.0, 1.0))
    np.testing.assert_allclose(costs, expected, atol=1e-7)


def test_the_tour_walks_a_great_circle_in_order():
    angles = np.radians([40, 10, 30, 20])
    dirs = np.stack([np.cos(angles), np.sin(angles), np.zeros(4)], axis=1)
    points = np.concatenate([[[1.0, 0.0, 0.0]], dirs])
    assert tour_order(np.arccos(np.clip(points @ points.T, -1.0, 1.0))) == [1, 3, 2, 0]


def _scene(mesh: trimesh.Trimesh, size: int = 40) -> PlanningScene:
    return PlanningScene.from_mesh(mesh, size=size, gt_points=1500, gt_reference=96)


def cube() -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(0.08, 0.08, 0.08))
    return mesh.apply_translation([0, 0, 0.04])


def plate() -> trimesh.Trimesh:
    """A thin upright plate: each face is seen from its own side only."""
    mesh = trimesh.creation.box(extents=(0.10, 0.01, 0.08))
    return mesh.apply_translation([0, 0, 0.04])


@pytest.mark.parametrize("make_mesh", [cube, plate])
def test_cover_planner_on_the_true_surface_reaches_the_optimum(make_mesh):
    scene = _scene(make_mesh())
    candidates = FixedCandidates(ResampledCandidates(scene.viewspace, 24, seed=1)(1))
    first = first_view(scene.viewspace, 0)
    alpha = 0.9
    settings_ = EpisodeSettings(alpha=alpha, max_views=12)
    views = EpisodeViews(first, candidates)
    cover = CoveragePlanner("cover", TrueSurfaceBelief(scene.ground_truth),
                            ReplannedCoverChoice(alpha))
    record = run_episode(cover, scene.sensor, views, settings_)
    # The optimum on the same voxels, visibility and candidates, the first view given.
    cover.reset(scene.sensor.capture(first))
    state = cover.coverage()
    poses = np.concatenate([first[None], candidates.poses])
    sees = state.view_voxels(cover.belief.visibility()(cover.points, poses))[:, state.target]
    optimum = min_partial_cover(sees, alpha, required=[0])
    assert record.stopped_by == "own" and record.views == len(optimum)
    assert record.steps[1].views_left == len(optimum) - 1  # the first cover is the optimum
    greedy = make_planner("oracle", scene.viewspace, ground_truth=scene.ground_truth)
    assert run_episode(greedy, scene.sensor, views, settings_).views >= record.views


def test_cover_planners_run_on_a_prediction_and_estimate_the_views_left():
    mesh = cube()
    scene = _scene(mesh, size=96)  # depth fusion needs the pixels: at 40 px it carves too little

    class Surface:
        num_views = 0

        def reset(self, origin=None):
            self.num_views = 0

        def add(self, observation):
            self.num_views += 1

        def sample(self, n, seed=0):
            return sample_surface(mesh, n, seed=seed)[0]

    for name in ("active-hof-cover", "active-hof-depth-cover"):
        spec = planner_spec(name).configured(cover_order="tour")
        record, planner = plan(scene, spec, EpisodeSettings(alpha=0.9, candidates=40), Surface())
        left = [s.views_left for s in record.steps[1:]]
        assert record.steps[0].views_left is None and all(v is not None for v in left)
        assert record.stopped_by == "own" and record.coverage_pred[-1] >= 0.9 - 1e-9
        assert all(isinstance(v, int) and v >= 1 for v in left)
        assert required_count(0.9, planner.coverage().num_target) <= (
            planner.coverage().num_covered)
    with pytest.raises(ValueError, match="cover order"):
        ReplannedCoverChoice(0.9, order="random")
