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
