"""The calibrated coverage estimate and its conformal bound (activehof.model.calibration), the
calibrated stop of the episode runner, and the typed choice fields of the configs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ShrunkSurface

from activehof.capture.sensor import Observation
from activehof.geometry.camera import Intrinsics, look_at
from activehof.io import CorruptFileError
from activehof.model.calibration import (
    LEVELS,
    CoverageCalibration,
    Evidence,
    PlannerCalibration,
    Trajectory,
    direction_spread,
    evidence_after,
    fit_planner,
    mask_confidence,
    outside_masks,
    silhouette_missed,
    sphere_coverage,
    stopped_below,
    view_directions,
)
from activehof.model.regressors import LinearModel, fit_trees, regressor_from_dict
from activehof.planning.active_hof import ActiveHOFConfig
from activehof.planning.episode import EpisodeSettings
from activehof.planning.options import ActiveHOFOptions, CoverOptions, InfoGainOptions
from activehof.planning.scene import PlanningScene, plan


def step_evidence(own: float, views: int, change: float = 0.0, outside: float = 0.0
                  ) -> Evidence:
    """Evidence whose view-sphere shares grow with the views, as a planner's spread views do."""
    return Evidence(own, views, change, 0.0, outside, min(1.0, 0.15 * views),
                    min(1.0, 0.5 + 0.1 * views), min(0.6, 0.1 * (views - 1)), 0.0)


def synthetic_episodes(n: int, rng: np.random.Generator) -> list[Trajectory]:
    """Own coverage rising to ~1; the true coverage lags it by an episode-level offset (the
    object's) and per-view noise, as the learned planners' estimates do."""
    out = []
    for e in range(n):
        lag = rng.uniform(0.0, 0.25)
        own = np.minimum(1.0, np.cumsum(rng.uniform(0.1, 0.35, 12)))
        true = np.clip(own - lag * (1 - own / 2) + rng.normal(0, 0.02, 12), 0, 1)
        evidence = [step_evidence(float(c), k + 1, float(c - (own[k - 1] if k else 0.0)),
                                  lag / 2) for k, c in enumerate(own)]
        out.append(Trajectory(evidence, true.tolist(), f"object-{e}"))
    return out


def calibrated_stop(calibration: PlannerCalibration, t: Trajectory, alpha: float
                    ) -> int | None:
    """The view index at which the calibrated stop for alpha fires (None: never)."""
    return next((k for k, e in enumerate(t.evidence) if calibration.stops(e, alpha)), None)


def test_the_stop_fires_below_its_target_in_at_most_delta_of_new_episodes():
    rng = np.random.default_rng(0)
    calibration = fit_planner(synthetic_episodes(400, rng), delta=0.1)
    assert calibration.episodes == 200
    fresh = synthetic_episodes(2000, rng)
    for alpha in (0.7, 0.8, 0.9):
        q = calibration.quantile(alpha)
        assert math.isfinite(q) and q >= 0
        wrong = np.mean([stopped_below(calibration, t, calibration.level(alpha), q)
                         for t in fresh])
        assert wrong <= 0.1 + 0.025  # the guarantee, up to the sampling of 2000 episodes
        stops = [calibrated_stop(calibration, t, alpha) for t in fresh]
        fired = [(k, t) for k, t in zip(stops, fresh, strict=True) if k is not None]
        assert len(fired) > 1000  # the stop is not so cautious that it never fires
        own_stops = [next((k for k, e in enumerate(t.evidence) if e.own >= alpha), None)
                     for t in fresh]
        own_wrong = np.mean([k is not None and t.true[k] < alpha
                             for k, t in zip(own_stops, fresh, strict=True)])
        assert own_wrong > 0.3  # the own estimate, which lags nothing, stops early far more


def test_the_estimate_tracks_the_truth_better_than_the_own_estimate():
    rng = np.random.default_rng(1)
    calibration = fit_planner(synthetic_episodes(400, rng), delta=0.1)
    fresh = synthetic_episodes(200, rng)
    own_err = [abs(e.own - y) for t in fresh for e, y in zip(t.evidence, t.true, strict=True)]
    est_err = [abs(calibration.estimate(e) - y) for t in fresh
               for e, y in zip(t.evidence, t.true, strict=True)]
    assert np.mean(est_err) < 0.6 * np.mean(own_err)
    # Targets between the fitted levels use the level above.
    assert calibration.level(0.705) == 0.71 and calibration.quantile(0.995) == math.inf


def test_too_few_episodes_give_no_stop_and_bad_settings_are_refused():
    rng = np.random.default_rng(2)
    few = fit_planner(synthetic_episodes(8, rng), delta=0.1)  # 4 calibration episodes < 9
    assert all(q == math.inf for q in few.quantiles)
    assert not few.stops(step_evidence(0.99, 5), 0.8)
    with pytest.raises(ValueError, match="delta"):
        fit_planner(synthetic_episodes(8, rng), delta=0.0)
    with pytest.raises(ValueError, match="at least 4 episodes on 2 objects"):
        fit_planner(synthetic_episodes(1, rng))


def test_calibration_files_round_trip_and_damage_is_named(tmp_path):
    rng = np.random.default_rng(3)
    fitted = fit_planner(synthetic_episodes(40, rng), delta=0.1)  # trees
    entry = PlannerCalibration(LinearModel(("own",), (0.0, 1.0)), LinearModel((), (0.05,)),
                               (math.inf,) + (1.0,) * (len(LEVELS) - 1), 0.1, 30)
    calibration = CoverageCalibration("abc", {"active-hof": entry, "active-hof-hull": fitted},
                                      {"objects": ["shoe-0001"]})
    path = tmp_path / "m.calibration.json"
    calibration.save(path)
    assert "Infinity" not in path.read_text()  # plain JSON: an unreachable bound is null
    back = CoverageCalibration.load(path)
    assert back.for_planner("active-hof") == entry and back.for_planner("oracle") is None
    assert back.for_planner("active-hof-hull") == fitted
    probe = synthetic_episodes(1, rng)[0].evidence
    np.testing.assert_array_equal(back.planners["active-hof-hull"].scores(probe)[0],
                                  fitted.scores(probe)[0])
    path.write_text('{"version": 2, "planners": {}}')
    with pytest.raises(CorruptFileError, match="m.calibration.json.*version"):
        CoverageCalibration.load(path)
    path.write_text('{"version": 3, "planners": {"active-hof": {"estimator": {"kind": "x"}}}}')
    with pytest.raises(CorruptFileError, match="damaged"):
        CoverageCalibration.load(path)
    damaged = entry.estimator.to_dict() | {"features": ["own", "cheer"],
                                           "coefficients": [0.0, 1.0, 0.0]}
    with pytest.raises(ValueError, match="cheer"):
        PlannerCalibration(regressor_from_dict(damaged), entry.scale, entry.quantiles, 0.1, 30)


def test_tree_ensembles_predict_as_the_fitted_boosting_does():
    from sklearn.ensemble import GradientBoostingRegressor

    from activehof.model import regressors

    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, (300, 3))
    y = np.sin(3 * x[:, 0]) + x[:, 1] * x[:, 2] + rng.normal(0, 0.05, 300)
    trees = fit_trees(x, y, ("a", "b", "c"))
    reference = GradientBoostingRegressor(
        n_estimators=regressors.TREES, max_depth=regressors.TREE_DEPTH,
        learning_rate=regressors.LEARNING_RATE, min_samples_leaf=regressors.MIN_LEAF,
        random_state=0).fit(x, y)
    fresh = rng.uniform(0, 1, (50, 3))
    np.testing.assert_allclose(trees.predict(fresh), reference.predict(fresh), atol=1e-9)
    assert trees == fit_trees(x, y, ("a", "b", "c"))  # deterministic
    assert regressor_from_dict(trees.to_dict()) == trees


def test_view_sphere_evidence_of_known_axes():
    from activehof.geometry.visibility import fibonacci_sphere

    up, side = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    poses = np.stack([look_at(0.5 * up, np.zeros(3)), look_at(0.5 * side, np.zeros(3))])
    directions = view_directions(poses)
    np.testing.assert_allclose(directions, [up, side], atol=1e-12)
    # One view covers a cap of solid angle 2 pi (1 - cos 45°): 14.6 % of the sphere.
    assert sphere_coverage(directions[:1], 45.0) == pytest.approx(
        (1 - np.cos(np.radians(45))) / 2, abs=0.01)
    assert sphere_coverage(directions[:1], 90.0) == pytest.approx(0.5, abs=0.01)
    # Two perpendicular hemispheres overlap in a quarter of the sphere: 3/4 covered.
    assert sphere_coverage(directions, 90.0) == pytest.approx(0.75, abs=0.01)
    assert direction_spread(directions[:1]) == pytest.approx(0.0, abs=1e-12)
    assert direction_spread(directions) == pytest.approx(1 - np.sqrt(0.5))
    assert direction_spread(np.array([up, -up])) == pytest.approx(1.0)
    assert sphere_coverage(fibonacci_sphere(256), 1.0) == 1.0


def square_observation() -> Observation:
    """A 40 px camera 0.5 m above the origin, looking down, whose mask is the central square."""
    k = Intrinsics.square(40)
    pose = look_at(np.array([0.0, 0.0, 0.5]), np.zeros(3))
    mask = np.zeros((40, 40), bool)
    mask[15:25, 15:25] = True
    return Observation(np.zeros((40, 40, 3), np.uint8), mask, np.zeros((40, 40), np.float32), k,
                       pose)


def test_mask_evidence_marks_the_points_the_silhouettes_contradict():
    obs = square_observation()
    inside, outside, behind = [0.0, 0.0, 0.0], [0.12, 0.0, 0.0], [0.0, 0.0, 0.9]
    points = np.array([inside, outside, behind])
    np.testing.assert_array_equal(outside_masks(points, [obs]), [False, True, False])
    np.testing.assert_allclose(mask_confidence(points, [obs, obs]), [1.0, 0.0, 1.0])


def test_silhouette_evidence_counts_the_mask_cells_the_belief_leaves_empty():
    obs = square_observation()  # the mask: pixels 15-24 of 40; cells of 40 / 8 = 5 px
    assert silhouette_missed(np.zeros((0, 3)), obs, cells=8) == 1.0
    centre = np.zeros((1, 3))  # projects to pixel (20, 20): cell (4, 4), which with its
    # neighbours covers cells 3-5; the mask's cells (half their pixels on it) are 3 and 4
    assert silhouette_missed(centre, obs, cells=8) == 0.0
    off = np.array([[0.12, 0.0, 0.0]])  # far right of the image: no mask cell near it
    assert silhouette_missed(off, obs, cells=8) == 1.0
    behind = np.array([[0.0, 0.0, 0.9]])  # behind the camera: projects nowhere
    assert silhouette_missed(behind, obs, cells=8) == 1.0
    evidence = evidence_after([0.5], [10], np.concatenate([centre, off]), [obs])
    assert evidence.outside_masks == 0.5 and evidence.views == 1
    assert evidence.sphere_seen == pytest.approx(0.5, abs=0.01) and evidence.spread == 0.0


def identity_calibration() -> PlannerCalibration:
    """estimate = own, bound = own - 0.05 (q = 1, sigma = 0.05) at every level."""
    return PlannerCalibration(LinearModel(("own",), (0.0, 1.0)), LinearModel((), (0.05,)),
                              (1.0,) * len(LEVELS), 0.1, 30)


@pytest.fixture(scope="module")
def scene(request) -> PlanningScene:
    import trimesh

    box = trimesh.creation.box((0.10, 0.07, 0.05))
    box.apply_translation((0, 0, 0.025))
    return PlanningScene.from_mesh(box, size=40, gt_points=800, gt_reference=48)


def test_the_calibrated_stop_fires_on_the_bound_and_records_it(scene):
    predictor = ShrunkSurface(scene.mesh)
    predictor.calibration = CoverageCalibration("test", {"active-hof": identity_calibration()})
    settings = EpisodeSettings(alpha=0.8, max_views=12, stop="calibrated", candidates=12)
    record, _ = plan(scene, "active-hof", settings, predictor)
    bound, own = record.coverage_bound, record.coverage_pred
    assert record.stopped_by == "calibrated" and bound[-1] >= 0.8
    assert all(b < 0.8 for b in bound[:-1])
    np.testing.assert_allclose(bound, np.clip(np.asarray(own) - 0.05, 0, 1))
    step = record.to_dict()["steps"][-1]
    assert step["coverage_bound"] == bound[-1] and step["evidence"]["views"] == record.views
    # Without a calibration the own estimate stops it (views with an own estimate of 0.8).
    own_record, _ = plan(scene, "active-hof", EpisodeSettings(alpha=0.8, max_views=12,
                                                              candidates=12),
                         ShrunkSurface(scene.mesh))
    assert own_record.views <= record.views and own_record.coverage_bound is None


def test_a_learned_planner_without_calibration_is_refused_before_planning(scene):
    settings = EpisodeSettings(alpha=0.8, stop="calibrated", candidates=8)
    with pytest.raises(ValueError, match="no calibration for planner 'active-hof'.*calibrate"):
        plan(scene, "active-hof", settings, ShrunkSurface(scene.mesh))
    record, _ = plan(scene, "oracle", settings)  # a baseline stops on its own estimate
    assert record.stopped_by in ("own", "cap")


@pytest.mark.parametrize(("make", "field", "allowed"), [
    (lambda: ActiveHOFOptions(visibility="exakt"), "visibility", "'fast', 'hpr'"),
    (lambda: CoverOptions(order="tuor"), "order", "'gain', 'tour', 'arm-tour'"),
    (lambda: InfoGainOptions(metric="nope"), "metric", "'occlusion-aware'"),
    (lambda: EpisodeSettings(stop="never"), "stop", "'own', 'true', 'calibrated'"),
    (lambda: ActiveHOFConfig(visibility="exact"), "visibility", "'fast', 'hpr'"),
])
def test_unknown_strings_are_refused_naming_the_field_and_the_values(make, field, allowed):
    with pytest.raises(ValueError, match=rf"\.{field} = '.*' is not allowed; choose one of "
                                         rf"{allowed}"):
        make()
