import numpy as np
import pytest

from activehof.planning.motion import MotionAwarePlanner


class FakeGreedy:
    """Gains fixed per candidate index; chooses the largest, like the coverage planner."""

    name = "fake"

    def __init__(self, gains):
        self.gains = np.asarray(gains, float)
        self.last_gains = None

    def next_view(self, candidates):
        self.last_gains = self.gains[: len(candidates)]
        return int(np.argmax(self.last_gains))

    def gain_fractions(self):
        return self.last_gains / 10  # |X| = 10 voxels


class FakeSensor:
    def __init__(self, costs):
        self.costs = np.asarray(costs, float)

    def candidate_costs(self, poses):
        return self.costs[: len(poses)]


CANDIDATES = np.tile(np.eye(4), (3, 1, 1))


def test_weight_zero_keeps_the_planners_choice():
    planner = MotionAwarePlanner(FakeGreedy([5, 4, 1]), FakeSensor([9.0, 0.1, 0.1]), 0.0)
    assert planner.next_view(CANDIDATES) == 0


def test_motion_weight_trades_gain_for_a_shorter_move():
    # gains 0.5 / 0.4 of |X|; moves 3 rad / 0.2 rad: with w = 0.1, 0.5 - 0.3 < 0.4 - 0.02
    planner = MotionAwarePlanner(FakeGreedy([5, 4, 1]), FakeSensor([3.0, 0.2, 0.1]), 0.1)
    assert planner.next_view(CANDIDATES) == 1
    assert np.allclose(planner.last_utility, [0.5 - 0.3, 0.4 - 0.02, 0.1 - 0.01])


def test_unreachable_candidates_are_never_taken():
    planner = MotionAwarePlanner(FakeGreedy([5, 4, 1]), FakeSensor([0.0, np.inf, 1.0]), 10.0)
    assert planner.next_view(CANDIDATES) == 0
    with pytest.raises(ValueError, match=">= 0"):
        MotionAwarePlanner(FakeGreedy([1]), FakeSensor([1]), -1.0)


def test_planners_that_do_not_score_coverage_are_refused():
    from activehof.planning.baselines import RandomPlanner

    with pytest.raises(TypeError, match="CoverageGains"):
        MotionAwarePlanner(RandomPlanner(), FakeSensor([1]), 0.1)


class Mover:
    """Prices a move by the distance from the first candidate's position (a stand-in arm)."""

    def candidate_costs(self, poses):
        return np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1)


def test_a_wrapped_planner_keeps_its_snapshots_gains_belief_and_reconstruction(tmp_path):
    """The wrapper passes on what the records, pages and reconstructions read of the planner
    it wraps: a motion-aware hull planner writes its reconstruction and carved belief."""
    import trimesh

    from activehof.cli.plan_cmd import write_episode
    from activehof.planning import (
        EpisodeSettings,
        EpisodeViews,
        ResampledCandidates,
        first_view,
        make_planner,
        run_episode,
    )
    from activehof.planning.base import CoverageGains, EstimatesViewsLeft, ReportsEvidence
    from activehof.planning.belief import HoldsBelief
    from activehof.planning.checks import ShrunkSurface
    from activehof.planning.field_metrics import final_reconstruction
    from activehof.planning.scene import PlanningScene

    mesh = trimesh.creation.box(extents=(0.12, 0.08, 0.06))
    mesh.apply_translation([0, 0, 0.03])
    scene = PlanningScene.from_mesh(mesh, size=32, gt_points=600, gt_reference=48)
    settings = EpisodeSettings(alpha=1.0, max_views=3, stop="true", snapshots=True)
    inner = make_planner("active-hof-hull", scene.viewspace, settings, ShrunkSurface(mesh))
    wrapped = MotionAwarePlanner(inner, Mover(), 0.5)
    for capability in (CoverageGains, HoldsBelief, ReportsEvidence, EstimatesViewsLeft):
        assert isinstance(wrapped, capability)
    views = EpisodeViews(first_view(scene.viewspace, 0), ResampledCandidates(scene.viewspace, 6))
    record = run_episode(wrapped, scene.sensor, views, settings, scene.ground_truth)
    assert record.views == 3 and record.reconstruction is not None
    assert all(s.snapshot is not None for s in record.steps)
    np.testing.assert_array_equal(record.steps[-1].snapshot.gains, inner.last_gains)
    assert wrapped.belief is inner.belief and wrapped.views_left() == inner.views_left()
    assert wrapped.evidence() == inner.evidence()
    np.testing.assert_array_equal(final_reconstruction(wrapped), final_reconstruction(inner))
    written = write_episode(record, wrapped, tmp_path, recon_points=200)
    assert written is not None and len(written.points) == 200
    assert (tmp_path / "belief.ply").is_file()  # the carved shape it planned on
