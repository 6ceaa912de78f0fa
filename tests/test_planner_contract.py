"""The planner contract (activehof.planning.checks), checked on every registered planner (a new
one is checked for free), and check_planner on a user's own planner, registered or not."""

from __future__ import annotations

import numpy as np
import pytest

from activehof.planning import REGISTRY, PlannerSpec
from activehof.planning.checks import (
    PlannerCheckError,
    check_contract,
    check_planner,
    contract_scene,
)
from activehof.planning.scene import PlanningScene


@pytest.fixture(scope="module")
def scene() -> PlanningScene:
    return contract_scene()


@pytest.mark.parametrize("name", tuple(REGISTRY))
def test_every_registered_planner_keeps_the_contract(scene, name):
    check_contract(REGISTRY[name], scene=scene)


class FarthestFromFirst:
    """A toy planner: the candidate farthest in angle from the first view."""

    name = "toy-farthest"

    def __init__(self, mutate: bool = False, forget_reset: bool = False):
        self.first: np.ndarray | None = None
        self.mutate, self.forget_reset, self.calls = mutate, forget_reset, 0

    def reset(self, observation) -> None:
        if self.first is None or not self.forget_reset:
            self.first = observation.camera_to_world[:3, 2].copy()
        self.calls = 0

    def update(self, observation) -> None:
        if self.forget_reset:
            self.first = observation.camera_to_world[:3, 2].copy()

    def next_view(self, candidates: np.ndarray) -> int:
        if self.first is None:
            raise RuntimeError("toy: call reset(first_observation) first")
        if self.mutate:
            candidates[0, 0, 3] += 1e-3
        return int(np.argmin(candidates[:, :3, 2] @ self.first))

    def predicted_coverage(self) -> float | None:
        return None


def toy(**kwargs) -> PlannerSpec:
    return PlannerSpec("toy-farthest", "Toy", "farthest from the first view",
                       lambda inputs: FarthestFromFirst(**kwargs))


def test_check_planner_passes_a_sound_planner_and_replays_its_record():
    episodes = check_planner(toy())
    assert len(episodes) == 4  # two meshes x two seeds, no predictor
    assert all(e["indices"][0] == -1 and len(e["indices"]) >= 2 for e in episodes.values())
    assert check_planner(toy(), golden=episodes) == episodes


def test_check_planner_names_the_broken_rule():
    with pytest.raises(PlannerCheckError, match="changed the candidate poses"):
        check_planner(toy(mutate=True))
    with pytest.raises(PlannerCheckError, match="second reset"):
        check_planner(toy(forget_reset=True))


def test_check_planner_reports_every_episode_that_left_its_record():
    episodes = check_planner(toy())
    changed = {key: {**e, "indices": [-1] + [0] * 5} for key, e in episodes.items()}
    with pytest.raises(PlannerCheckError, match=r"(?s)box/toy-farthest/-/s0: indices.*cup/"):
        check_planner(toy(), golden=changed)
