"""Episode state in one place: choice rules see the planner only through a ChoiceContext
(planning/choice.py), and step observers of run_episode see every step (planning/episode.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from activehof.planning import (
    ChoiceContext,
    CoveragePlanner,
    CoverageSettings,
    EpisodeSettings,
    EpisodeViews,
    GreedyChoice,
    ResampledCandidates,
    TrueSurfaceBelief,
    first_view,
    run_episode,
)
from activehof.planning.episode import EpisodeRecord, EpisodeStep, StepObserver
from activehof.planning.scene import PlanningScene, episode_views, plan, planner_spec


@pytest.fixture(scope="module")
def scene() -> PlanningScene:
    mesh = trimesh.creation.box(extents=(0.12, 0.08, 0.06))
    mesh.apply_translation([0, 0, 0.03])
    return PlanningScene.from_mesh(mesh, size=32, gt_points=600, gt_reference=48)


class FewestNewVoxels:
    """A toy rule: the candidate with the smallest gain. It keeps what it was called with."""

    def __init__(self) -> None:
        self.calls: list[tuple[tuple, dict]] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def choose(self, *args, **kwargs) -> int:
        self.calls.append((args, kwargs))
        return int(np.argmin(args[0].gains))


def test_a_choice_rule_gets_the_context_and_nothing_else(scene):
    rule = FewestNewVoxels()
    planner = CoveragePlanner("toy", TrueSurfaceBelief(scene.ground_truth), rule,
                              CoverageSettings(12))
    candidates = ResampledCandidates(scene.viewspace, 8, seed=3)
    record = run_episode(planner, scene.sensor,
                         EpisodeViews(first_view(scene.viewspace, 3), candidates),
                         EpisodeSettings(alpha=1.0, max_views=4))
    assert rule.resets == 1 and len(rule.calls) == record.views - 1 == 3
    for k, (args, kwargs) in enumerate(rule.calls, start=1):
        assert kwargs == {} and len(args) == 1
        context = args[0]
        assert isinstance(context, ChoiceContext)
        # The toy rule's pick is the planner's: the rule alone chooses.
        assert record.steps[k].index == int(np.argmin(context.gains))
        np.testing.assert_array_equal(context.candidates, candidates(k))
        np.testing.assert_array_equal(context.taken, record.poses[:k])
        # Gains are the view voxels' newly covered targets; covered is the union of the taken.
        np.testing.assert_array_equal(
            context.gains, (context.view_voxels & context.open_voxels).sum(axis=1))
        np.testing.assert_array_equal(context.covered, context.taken_voxels.any(axis=0))
        assert 0.0 <= context.fraction <= 1.0
        # A snapshot: read-only, and the planner's later steps do not change it.
        with pytest.raises(ValueError, match="read-only"):
            context.covered[:] = True
    first, last = rule.calls[0][0][0], rule.calls[-1][0][0]
    assert first.num_covered <= last.num_covered
    assert first.num_covered < planner.coverage().num_covered or first.fraction == 1.0


def test_greedy_breaks_ties_by_spread_on_a_hand_made_context():
    sees = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 0, 0, 0]], bool)
    axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    candidates = np.tile(np.eye(4), (3, 1, 1))
    candidates[:, :3, 2] = axes
    taken = np.eye(4)[None]  # looking along +z, like candidate 0
    context = ChoiceContext.build(candidates, sees.sum(1), sees, np.ones(4, bool),
                                  np.zeros(4, bool), taken, np.zeros((1, 4), bool))
    assert context.fraction == 0.0 and context.current.shape == (4, 4)
    # Candidates 0 and 1 tie at gain 2: the one farther from the taken view's axis wins.
    assert GreedyChoice().choose(context) == 1


# --- step observers ------------------------------------------------------------------------

class Watcher:
    """Keeps all it is told."""

    def __init__(self) -> None:
        self.events: list[str] = []
        self.steps: list[EpisodeStep] = []
        self.planner = self.record = None

    def on_start(self, planner) -> None:
        self.events.append("start")
        self.planner = planner

    def on_step(self, step: EpisodeStep) -> None:
        self.events.append("step")
        self.steps.append(step)

    def on_end(self, record: EpisodeRecord) -> None:
        self.events.append("end")
        self.record = record


def test_an_observer_sees_every_step_with_its_image_and_candidates(scene):
    watcher = Watcher()
    assert isinstance(watcher, StepObserver)
    planner = CoveragePlanner("oracle", TrueSurfaceBelief(scene.ground_truth),
                              settings=CoverageSettings(12))
    candidates = ResampledCandidates(scene.viewspace, 6, seed=1)
    views = EpisodeViews(first_view(scene.viewspace, 1), candidates, observers=(watcher,))
    record = run_episode(planner, scene.sensor, views,
                         EpisodeSettings(alpha=1.0, max_views=4, stop="true", snapshots=True),
                         scene.ground_truth)
    assert watcher.events == ["start", *["step"] * record.views, "end"]
    assert watcher.planner is planner and watcher.record is record
    assert record.views >= 2 and len(watcher.steps) == record.views
    assert all(a is b for a, b in zip(watcher.steps, record.steps, strict=True))
    assert all(s.observation is o for s, o in zip(watcher.steps, record.observations,
                                                  strict=True))
    assert watcher.steps[0].candidates is None
    for k, step in enumerate(watcher.steps[1:], start=1):
        np.testing.assert_array_equal(step.candidates, candidates(k))
        np.testing.assert_array_equal(step.pose, step.candidates[step.index])
        # The snapshot taker ran before the observer: the belief of the step is there.
        assert step.snapshot is not None and len(step.snapshot.candidates) == 6
    # Observations stay out of the serialised record.
    assert "observation" not in record.to_dict()["steps"][0]


def test_plan_passes_the_views_observers_on(scene):
    watcher = Watcher()
    settings = EpisodeSettings(alpha=1.0, max_views=3, candidates=6, stop="true")
    views = episode_views(scene, planner_spec("uniform"), settings)
    record, _ = plan(scene, "uniform", settings, None, replace(views, observers=(watcher,)))
    assert len(watcher.steps) == record.views == 3 and watcher.record is record
    assert all(a is b for a, b in zip(watcher.steps, record.steps, strict=True))
    assert all(s.snapshot is None for s in record.steps)  # snapshots only when asked for


def test_records_name_the_planner_as_the_registry_does(scene):
    """Whatever its options (here the info-gain metric), a planner's records carry its
    registered name, the one ``--planner`` takes."""
    spec = planner_spec("info-gain").configured(ig_metric="occlusion-aware")
    planner = spec.make(scene.viewspace, EpisodeSettings())
    assert planner.name == "info-gain" and planner.metric == "occlusion-aware"
