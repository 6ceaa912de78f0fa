"""The planner contract, checked on every registered planner (a new one is checked for free).

Each planner must: refuse ``next_view`` before ``reset``; give indices into the candidates it was
offered, without changing them; replay exactly after a second ``reset`` with the same first
observation; and run the same episode twice from the same seed.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import ShrunkSurface

from activehof.planning import (
    REGISTRY,
    EpisodeSettings,
    FixedCandidates,
    ResampledCandidates,
    first_view,
    make_planner,
)
from activehof.planning.scene import PlanningScene, plan

STEPS = 3


@pytest.fixture(scope="module")
def scene() -> PlanningScene:
    mesh = trimesh.creation.box(extents=(0.10, 0.07, 0.05))
    mesh.apply_translation([0, 0, 0.025])
    return PlanningScene.from_mesh(mesh, size=40, gt_points=1000, gt_reference=64)


def build(scene: PlanningScene, name: str, seed: int = 0):
    return make_planner(name, scene.viewspace, EpisodeSettings(alpha=0.9, seed=seed),
                        ShrunkSurface(scene.mesh), scene.ground_truth)


def candidate_source(scene: PlanningScene, name: str):
    source = ResampledCandidates(scene.viewspace, 12, seed=3)
    return FixedCandidates(source(1)) if REGISTRY[name].fixed_candidates else source


def drive(scene: PlanningScene, planner, name: str) -> list[int]:
    """reset + STEPS x (next_view, update), checking every index and the candidates."""
    source = candidate_source(scene, name)
    planner.reset(scene.sensor.capture(first_view(scene.viewspace, 0)))
    chosen = []
    for k in range(1, STEPS + 1):
        candidates = source(k)
        offered = candidates.copy()
        index = planner.next_view(candidates)
        assert isinstance(index, int) and 0 <= index < len(candidates), (name, index)
        np.testing.assert_array_equal(candidates, offered)  # not mutated
        planner.update(scene.sensor.capture(candidates[index]))
        chosen.append(index)
    return chosen


@pytest.mark.parametrize("name", tuple(REGISTRY))
def test_next_view_before_reset_raises(scene, name):
    with pytest.raises(RuntimeError, match="reset"):
        build(scene, name).next_view(candidate_source(scene, name)(1))


@pytest.mark.parametrize("name", tuple(REGISTRY))
def test_a_second_reset_replays_the_first(scene, name):
    planner = build(scene, name)
    first = drive(scene, planner, name)
    assert drive(scene, planner, name) == first
    coverage = planner.predicted_coverage()
    assert coverage is None or 0.0 <= coverage <= 1.0


@pytest.mark.parametrize("name", tuple(REGISTRY))
def test_same_seed_same_episode(scene, name):
    settings = EpisodeSettings(alpha=0.9, max_views=STEPS + 1, seed=2, candidates=12)
    runs = [plan(scene, name, settings, ShrunkSurface(scene.mesh))[0] for _ in range(2)]
    assert [s.index for s in runs[0].steps] == [s.index for s in runs[1].steps]
    np.testing.assert_array_equal(runs[0].poses, runs[1].poses)
    assert runs[0].coverage_true == runs[1].coverage_true
