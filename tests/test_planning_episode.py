"""Episodes: every planner in the runner, stopping rules, determinism, errors, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh
from conftest import ShrunkSurface

from activehof.capture.sensor import EmptyMaskError, Observation
from activehof.cli import main
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.planning import (
    REGISTRY,
    ActiveHOFConfig,
    CoveragePlanner,
    EpisodeSettings,
    EpisodeViews,
    FixedCandidates,
    RandomPlanner,
    ResampledCandidates,
    SetCoverChoice,
    TrueSurfaceBelief,
    UnreachableCoverageError,
    active_hof_planner,
    first_view,
    make_planner,
    run_episode,
)
from activehof.planning.coverage import CoverageState
from activehof.planning.scene import PlanningScene, plan

SIZE = 48


@pytest.fixture(scope="module")
def scene() -> PlanningScene:
    mesh = trimesh.creation.box(extents=(0.12, 0.08, 0.06))
    mesh.apply_translation([0, 0, 0.03])
    return PlanningScene.from_mesh(mesh, size=SIZE, gt_points=1500, gt_reference=96)


def small_plan(scene, name, **settings):
    settings.setdefault("candidates", 16)
    return plan(scene, name, EpisodeSettings(**settings), ShrunkSurface(scene.mesh))


def set_cover(scene, alpha: float) -> CoveragePlanner:
    return CoveragePlanner("set-cover", TrueSurfaceBelief(scene.ground_truth),
                           SetCoverChoice(alpha))


@pytest.mark.parametrize("name", tuple(REGISTRY))
def test_every_planner_reaches_true_coverage(scene, name):
    record, _ = small_plan(scene, name, alpha=0.8, max_views=8, stop="true")
    assert record.stopped_by == "true"
    assert record.coverage_true[-1] >= 0.8 > max(record.coverage_true[:-1], default=0)
    assert record.steps[0].index == -1
    assert all(0 <= s.index < 16 for s in record.steps[1:])
    json.dumps(record.to_dict())


def test_own_rule_stops_at_predicted_alpha(scene):
    record, planner = small_plan(scene, "active-hof", alpha=0.85, max_views=10)
    assert record.stopped_by == "own"
    pred = record.coverage_pred
    assert pred[-1] >= 0.85 and all(p < 0.85 for p in pred[:-1])
    assert planner.belief.predictor.num_views == record.views


def test_cap_fires_when_alpha_is_not_reached(scene):
    record, _ = small_plan(scene, "random", alpha=1.0, max_views=2, stop="true")
    assert record.stopped_by == "cap" and record.views == 2


def test_set_cover_never_needs_more_views_than_oracle(scene):
    for alpha in (0.7, 0.9):
        greedy, _ = small_plan(scene, "oracle", alpha=alpha, fixed_candidates=True)
        exact, _ = small_plan(scene, "set-cover", alpha=alpha)
        assert exact.stopped_by == greedy.stopped_by == "own"
        assert exact.views <= greedy.views


@pytest.mark.parametrize("name", ["info-gain", "active-hof-depth"])
def test_episodes_replay_by_seed(scene, name):
    a, _ = small_plan(scene, name, alpha=0.9, max_views=3, seed=4)
    b, _ = small_plan(scene, name, alpha=0.9, max_views=3, seed=4)
    c, _ = small_plan(scene, name, alpha=0.9, max_views=3, seed=5)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert [s.index for s in a.steps] == [s.index for s in b.steps]
    assert a.coverage_pred == b.coverage_pred
    assert not np.allclose(a.poses[0], c.poses[0])
    np.testing.assert_array_equal(first_view(scene.viewspace, 4), a.poses[0])
    cands = ResampledCandidates(scene.viewspace, 5, seed=4)
    np.testing.assert_array_equal(cands(2), cands(2))
    assert not np.allclose(cands(1), cands(2))


def test_dynamic_prediction_recomputes_past_coverage(scene):
    predictor = ShrunkSurface(scene.mesh)
    planner = active_hof_planner(predictor, scene.viewspace,
                                 ActiveHOFConfig(n_points=800, reference_views=0))
    vs = scene.viewspace
    poses = vs.poses(vs.sample_uniform(3, 1))
    planner.reset(scene.sensor.capture(poses[0]))
    for pose in poses[1:]:
        planner.update(scene.sensor.capture(pose))
    fresh = CoverageState.build(planner.points, planner.state.grid,
                                planner.belief.visibility()(planner.points, poses))
    np.testing.assert_array_equal(planner.state.covered, fresh.covered)
    np.testing.assert_allclose(planner.points, predictor.sample(800))


def test_static_keeps_first_prediction_and_reconstructs_from_all(scene):
    predictor = ShrunkSurface(scene.mesh)
    planner = active_hof_planner(predictor, scene.viewspace,
                                 ActiveHOFConfig(dynamic=False, n_points=500))
    vs = scene.viewspace
    poses = vs.poses(vs.sample_uniform(3, 2))
    planner.reset(scene.sensor.capture(poses[0]))
    first = planner.points.copy()
    for pose in poses[1:]:
        planner.update(scene.sensor.capture(pose))
    np.testing.assert_array_equal(planner.points, first)
    assert predictor.num_views == 1
    planner.belief.reconstruction(100)
    assert predictor.num_views == 3


def test_real_predictor_drives_active_hof(scene):
    from activehof.model.config import ModelConfig
    from activehof.model.network import MultiHOF
    from activehof.model.predictor import Predictor

    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    config = ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6, f_hidden=(32,),
                         g2_hidden=(32,))
    record, planner = plan(scene, "active-hof", EpisodeSettings(0.99, max_views=2, candidates=8),
                           Predictor(MultiHOF(config), device="cpu"))
    assert record.views == 2 and planner.belief.reconstruction(50).shape == (50, 3)


def test_errors(scene, tmp_path):
    sensor, vs = scene.sensor, scene.viewspace
    cands = ResampledCandidates(vs, 4)
    views = EpisodeViews(first_view(vs, 0), cands)
    with pytest.raises(UnreachableCoverageError):
        EpisodeSettings(alpha=1.5)
    with pytest.raises(ValueError, match="EpisodeSettings.stop = .never. is not allowed"):
        EpisodeSettings(stop="never")
    with pytest.raises(ValueError, match="max_views"):
        EpisodeSettings(max_views=0)
    with pytest.raises(ValueError, match="ground truth"):
        run_episode(RandomPlanner(), sensor, views, EpisodeSettings(0.5, stop="true"))
    # Two top-down-ish candidates can never see the whole visible surface.
    few = FixedCandidates(vs.poses(vs.points_from_angles(np.zeros(2), np.radians([80, 85]))))
    with pytest.raises(UnreachableCoverageError, match="unreachable"):
        run_episode(RandomPlanner(), sensor, EpisodeViews(few.poses[0], few),
                    EpisodeSettings(1.0, stop="true"), scene.ground_truth)
    planner = set_cover(scene, 1.0)
    planner.reset(sensor.capture(few.poses[0]))
    with pytest.raises(UnreachableCoverageError):
        planner.next_view(few.poses)
    planner = set_cover(scene, 0.5)
    planner.reset(sensor.capture(first_view(vs, 0)))
    planner.next_view(cands(1))
    with pytest.raises(ValueError, match="fixed candidate set"):
        planner.next_view(cands(2))
    away = ViewSpace((5.0, 0.0, 0.0), vs.radius)  # looks at empty space
    oracle = make_planner("oracle", vs, ground_truth=scene.ground_truth)
    with pytest.raises(EmptyMaskError):
        run_episode(oracle, sensor, EpisodeViews(first_view(away, 0), cands))
    with pytest.raises(ValueError, match="does not fit the view space"):
        PlanningScene.from_mesh(scene.mesh, size=SIZE, radius=0.05)
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("greedy", vs)
    with pytest.raises(ValueError, match="needs a predictor"):
        make_planner("active-hof", vs)
    random = RandomPlanner()
    random.reset(sensor.capture(first_view(vs, 0)))
    with pytest.raises(ValueError, match="candidates must be"):
        random.next_view(np.zeros((0, 4, 4)))


def test_plan_cli_writes_outputs(scene, tmp_path, capsys):
    mesh_path = tmp_path / "box.obj"
    scene.mesh.export(mesh_path)
    out = tmp_path / "out"
    code = main(["plan", str(mesh_path), "--planner", "uniform", "--coverage", "0.8",
                 "--candidates", "12", "--size", "32", "--stop", "true", "--seed", "3",
                 "--out", str(out), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["planner"] == "uniform" and result["stopped_by"] in ("true", "cap")
    assert len(result["coverage_true"]) == result["views"] and result["coverage_pred"] is None
    poses = json.loads((out / "poses.json").read_text())["poses"]
    assert len(poses) == result["views"]
    assert len(list((out / "images").glob("view_*.png"))) == result["views"]
    rows = (out / "coverage.csv").read_text().strip().splitlines()
    assert rows[0].startswith("view,index,coverage_pred,coverage_true")
    assert len(rows) == result["views"] + 1
    assert (out / "coverage.png").stat().st_size > 0
    assert result["html"] == str(out / "episode.html") and (out / "episode.html").is_file()
    code = main(["plan", str(mesh_path), "--coverage", "0", "--out", str(out)])
    assert code == 2 and "(0, 1]" in capsys.readouterr().err
    code = main(["plan", str(mesh_path), "--carve-fraction", "1.5", "--out", str(out)])
    assert code == 2 and "--carve-fraction: must be in [0, 1)" in capsys.readouterr().err


@pytest.mark.parametrize("planner", ["active-hof", "active-hof-hull", "active-hof-depth"])
def test_plan_cli_active_hof_writes_reconstruction(planner, tmp_path, capsys):
    from activehof.model.checkpoint import save_weights
    from activehof.model.config import ModelConfig
    from activehof.model.network import MultiHOF

    weights = tmp_path / "tiny.safetensors"
    torch.manual_seed(0)  # the same untrained weights every run
    save_weights(weights, MultiHOF(ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6,
                                               f_hidden=(32,), g2_hidden=(32,))))
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    mesh.apply_translation([0, 0, 0.05])
    mesh_path = tmp_path / "ball.ply"
    mesh.export(mesh_path)
    out = tmp_path / "out"
    argv = ["plan", str(mesh_path), "--model", str(weights), "--candidates", "6", "--size",
            "32", "--max-views", "2", "--recon-points", "300", "--out", str(out), "--json",
            "--planner", planner]
    if planner == "active-hof-hull":  # carved only where both images that see it agree
        argv += ["--carve-fraction", "0.5"]
    code = main(argv)
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["planner"] == planner and len(result["coverage_pred"]) == result["views"]
    assert result["carve_fraction"] == (0.5 if planner == "active-hof-hull" else 0.0)
    # by default the planners that read no depth fit their final reconstruction to the masks
    assert result["reconstruction_fitted"] == (planner != "active-hof-depth")
    cloud = trimesh.load(out / "reconstruction.ply")
    assert len(cloud.vertices) == 300
    if planner != "active-hof":
        # The carved shape it planned on (with depth: around the measured ball; the hull only
        # removes, so it keeps a part of the untrained prediction: tests/test_carving.py).
        belief = trimesh.load(out / "belief.ply")
        assert len(belief.faces) > 0
        if planner == "active-hof-depth":
            assert np.abs(belief.bounds.mean(axis=0) - [0, 0, 0.05]).max() < 0.02
    else:
        assert not (out / "belief.ply").exists()


def test_planner_protocol_is_met(scene):
    from activehof.planning.base import Planner

    for name in REGISTRY:
        planner = make_planner(name, scene.viewspace, predictor=ShrunkSurface(scene.mesh),
                               ground_truth=scene.ground_truth)
        assert isinstance(planner, Planner), name


def test_empty_mask_rejected_by_planners(scene):
    k = Intrinsics.square(8)
    empty = Observation(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8), bool),
                        np.zeros((8, 8), np.float32), k, np.eye(4))
    for name in REGISTRY:
        planner = make_planner(name, scene.viewspace, predictor=ShrunkSurface(scene.mesh),
                               ground_truth=scene.ground_truth)
        with pytest.raises(EmptyMaskError):
            planner.reset(empty)


def test_scene_depth_noise_perturbs_only_the_depth(scene):
    from activehof.capture.noise import DepthNoise

    noisy = PlanningScene.from_mesh(scene.mesh, size=SIZE, gt_points=200, gt_reference=16,
                                    depth_noise=DepthNoise())
    pose = first_view(scene.viewspace, 0)
    exact, measured = scene.sensor.capture(pose), noisy.sensor.capture(pose)
    np.testing.assert_array_equal(exact.mask, measured.mask)
    both = (exact.depth > 0) & (measured.depth > 0)
    error = np.abs(exact.depth[both] - measured.depth[both])
    assert error.max() > 0 and np.median(error) < 0.002


def test_noisy_episodes_replay_whatever_ran_before(scene):
    from activehof.capture.noise import DepthNoise

    noisy = PlanningScene.from_mesh(scene.mesh, size=SIZE, gt_points=400, gt_reference=32,
                                    depth_noise=DepthNoise())
    first, _ = small_plan(noisy, "info-gain", alpha=0.9, max_views=3, seed=1)
    small_plan(noisy, "info-gain", alpha=0.9, max_views=3, seed=2)  # draws noise in between
    again, _ = small_plan(noisy, "info-gain", alpha=0.9, max_views=3, seed=1)
    np.testing.assert_array_equal(first.poses, again.poses)
    for a, b in zip(first.observations, again.observations, strict=True):
        np.testing.assert_array_equal(a.depth, b.depth)


def test_translating_the_whole_scene_leaves_the_active_hof_plan_unchanged(scene):
    """The predictor works in the object's own frame (ViewSpace.object_origin) and the float32
    kernels (Embree, the z-buffer) in frames centred on the object, so an object 1.5 km from
    the world origin is planned on exactly as at the origin."""
    from activehof.model.predictor import load_predictor

    shift = np.array([1000.0, 1000.0, 500.0])
    moved = PlanningScene.from_mesh(scene.mesh.copy().apply_translation(shift), size=SIZE,
                                    gt_points=1500, gt_reference=96)
    np.testing.assert_allclose(moved.viewspace.object_origin, shift, atol=1e-9)
    records = []
    for s in (scene, moved):
        record, planner = plan(s, "active-hof", EpisodeSettings(0.95, max_views=3, candidates=16),
                               load_predictor("default", device="cpu"))
        offset = np.asarray(s.viewspace.center)
        records.append((record.poses[:, :3, 3] - offset,
                        planner.belief.reconstruction(400) - offset, record.coverage_true))
    (views_a, recon_a, cov_a), (views_b, recon_b, cov_b) = records
    np.testing.assert_allclose(views_a, views_b, atol=1e-9)
    np.testing.assert_allclose(recon_a, recon_b, atol=1e-9)
    np.testing.assert_allclose(cov_a, cov_b, atol=1e-12)


def test_episode_page_data_holds_each_steps_belief_candidates_and_gains(scene, tmp_path):
    from activehof.viz.episode_page import PageEpisode, episode_data, write_episode_page

    record, _ = small_plan(scene, "active-hof", alpha=0.95, max_views=3, snapshots=True)
    data = episode_data([PageEpisode("active-hof", record)], scene.mesh, scene.intrinsics, "t")
    steps = data["planners"][0]["steps"]
    assert len(steps) == record.views == 3 and data["mesh"]["kind"] == "mesh"
    assert steps[0]["candidates"] == [] and steps[0]["gains"] == []
    for k, step in enumerate(steps):
        assert step["points"] and step["image"].startswith("data:image/jpeg;base64,")
        assert step["cov_true"] == record.coverage_true[k]
        assert len(step["covered"]) + len(step["uncovered"]) > 0
        assert len(step["frustum"]) == 18  # 4 rays and the closed image rectangle, None-separated
    assert len(steps[1]["candidates"]) == len(steps[1]["gains"]) == 16
    chosen = record.steps[1].index
    assert steps[1]["gains"][chosen] == max(steps[1]["gains"])  # greedy took the best gain
    size = write_episode_page(tmp_path / "p.html", [PageEpisode("a", record)], scene.mesh,
                              scene.intrinsics)
    assert size == (tmp_path / "p.html").stat().st_size < 2.5 * 2**20


def test_plan_rerun_recording_reads_back_with_one_entry_per_view(tmp_path, capsys):
    pytest.importorskip("rerun", reason="pip install 'activehof[viz]'")
    from rerun.chunk import RrdReader

    mesh_path = tmp_path / "box.obj"
    trimesh.creation.box((0.1, 0.08, 0.06)).export(mesh_path)
    rrd = tmp_path / "ep.rrd"
    assert main(["plan", str(mesh_path), "--planner", "oracle", "--coverage", "0.9",
                 "--max-views", "4", "--size", "32", "--candidates", "16", "--out",
                 str(tmp_path / "out"), "--rerun", str(rrd), "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    chunks = RrdReader(rrd).stream().to_chunks()
    entities = {str(c.entity_path) for c in chunks}
    views = result["views"]
    assert {f"/world/oracle/view_{k}" for k in range(1, views + 1)} <= entities
    assert f"/world/oracle/view_{views + 1}" not in entities
    assert {"/world/mesh", "/world/oracle/belief", "/coverage/oracle/true"} <= entities
    true_rows = sum(c.num_rows for c in chunks if str(c.entity_path) == "/coverage/oracle/true")
    assert true_rows == views
