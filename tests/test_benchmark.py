"""The field's measures (planning/field_metrics.py) and ``activehof benchmark``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from activehof.cli import main
from activehof.experiments.benchmark import BenchmarkConfig, episode_row, run
from activehof.experiments.benchmark_report import paired, stat
from activehof.experiments.benchmark_suite import get_suite, suite_objects
from activehof.experiments.common import Context
from activehof.geometry.camera import look_at
from activehof.planning.episode import EpisodeSettings, EpisodeStep
from activehof.planning.field_metrics import PointCoverage, curve_auc, path_length, value_at
from activehof.planning.scene import PlanningScene, plan


def test_curves_are_read_at_a_view_and_averaged_over_the_budget():
    curve = [0.2, 0.5, 0.7]
    assert value_at(curve, 2) == 0.5
    assert value_at(curve, 10) == 0.7  # carried past the episode's end
    assert value_at(None, 3) is None
    assert curve_auc(curve, 5) == pytest.approx((0.2 + 0.5 + 0.7 * 3) / 5)


def test_path_length_adds_the_straight_moves():
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[1, :3, 3] = [3.0, 4.0, 0.0]
    poses[2, :3, 3] = [3.0, 4.0, 1.0]
    assert path_length(poses) == pytest.approx(6.0)


def test_point_coverage_of_a_cube_seen_from_above_is_its_top_and_a_5mm_band():
    # A 10 cm cube from straight above sees its top face (1/6 of the area); points of the
    # sides within 5 mm of the top edge count too: 4 x 0.1 x 0.005 m^2 of 0.06 m^2.
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    mesh.apply_translation([0, 0, 0.05])
    scene = PlanningScene.from_mesh(mesh, size=160, gt_points=500, gt_reference=32)
    cover = PointCoverage(scene.ground_truth, n_points=20_000)
    pose = look_at(np.array([0.0, 0.0, 0.45]), np.array([0.0, 0.0, 0.05]))
    depth, seen = cover.add(scene.sensor.capture(pose))
    expected = (0.01 + 4 * 0.1 * 0.005) / 0.06
    assert seen == pytest.approx(expected, abs=0.015)
    assert depth is not None and depth == pytest.approx(expected, abs=0.02)


def test_episode_records_carry_the_field_measures_and_stay_readable():
    mesh = trimesh.creation.box(extents=(0.1, 0.07, 0.05))
    mesh.apply_translation([0, 0, 0.025])
    scene = PlanningScene.from_mesh(mesh, size=40, gt_points=500, gt_reference=32)
    record, _ = plan(scene, "uniform", EpisodeSettings(alpha=1.0, stop="true", max_views=3,
                                                       candidates=6,
                                                       point_coverage_points=2000))
    data = json.loads(json.dumps(record.to_dict()))
    assert len(data["point_coverage"]) == len(data["point_coverage_seen"]) == record.views
    assert np.all(np.diff(data["point_coverage_seen"]) >= 0)
    assert data["path_length"] > 0 and data["seconds_per_view"] >= 0
    assert data["reconstruction"] is None  # uniform makes no reconstruction
    assert {"coverage_true", "steps", "seconds"} <= set(data)  # what older readers read
    # Older callers build steps without the new fields.
    step = EpisodeStep(np.eye(4), -1, None, 0.5, 0.1, 0.0)
    assert step.point_coverage is None
    off = plan(scene, "uniform", EpisodeSettings(max_views=2, candidates=4, stop="true",
                                                 point_coverage_points=0))[0]
    assert off.point_coverage_seen is None
    with pytest.raises(ValueError, match="point_coverage_tau"):
        EpisodeSettings(point_coverage_tau=0.0)


def test_suites_list_their_objects_and_licences(tmp_path):
    with pytest.raises(ValueError, match="unknown suite"):
        get_suite("nope")
    with pytest.raises(ValueError, match="--meshes"):
        suite_objects(get_suite("folder"), None)
    small = suite_objects(get_suite("field-small"), None)
    assert {o.group for o in small} >= {"procedural"}
    assert all(o.licence for o in small)
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.04))
    (tmp_path / "box-a").mkdir()
    box.export(tmp_path / "box-a" / "mesh.obj")
    (tmp_path / "manifest.csv").write_text("id,category,licence\nbox-a,box,CC0\n")
    (found,) = suite_objects(get_suite("folder"), tmp_path)
    assert (found.group, found.licence) == ("mesh folder", "CC0")


def test_stats_and_paired_differences():
    s = stat(["a", "b", "c"], [0.5, 0.6, 0.7])
    assert s["mean"] == pytest.approx(0.6) and s["ci95"][0] < 0.6 < s["ci95"][1]
    assert stat(["a"], [0.5])["ci95"] == [None, None]  # one object: no interval (JSON: null)
    with pytest.raises(ValueError, match="view budget 20 exceeds max_views 10"):
        BenchmarkConfig(max_views=10)  # cov@20 would repeat cov@10
    cfg = BenchmarkConfig(planners=("random", "uniform"), reference="uniform", budgets=(1,))
    rows = [{"object": o, "seed": 0, "planner": p, "group": "g", "cov@1": v}
            for o, p, v in [("a", "random", 0.4), ("a", "uniform", 0.5),
                            ("b", "random", 0.6), ("b", "uniform", 0.8)]]
    diff = paired(rows, cfg)["random"]["cov@1"]
    assert diff["mean"] == pytest.approx(-0.15) and diff["n"] == 2


def test_episode_rows_read_the_curves():
    cfg = BenchmarkConfig(planners=("random", "pb-nbv"), max_views=4, budgets=(2, 4))
    from types import SimpleNamespace

    from activehof.experiments.episodes import EpisodeResult

    unit = SimpleNamespace(params=SimpleNamespace(source=SimpleNamespace(object_id="x"),
                                                  group="g", planner="pb-nbv", seed=0))
    result = EpisodeResult(views=3, coverage_true=(0.5, 0.95, 1.0),
                           point_coverage=(0.1, 0.2, 0.3), point_coverage_seen=(0.4, 0.6, 0.9),
                           reconstruction={"chamfer_l1": 0.002, "fscore": 0.8},
                           seconds_per_view=1.5, path_length=0.7)
    row = episode_row(unit, result, cfg)
    assert (row["cov@2"], row["cov@4"], row["dcov@4"]) == (0.6, 0.9, 0.3)
    assert row["auc"] == pytest.approx((0.4 + 0.6 + 0.9 + 0.9) / 4)
    assert row["views_to_90"] == 2 and row["chamfer_l1_mm"] == pytest.approx(2.0)


def test_benchmark_writes_a_leaderboard_and_resumes(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.05))
    box.export(meshes / "box-a.obj")
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.08)
    cyl.export(meshes / "can-b.obj")
    cfg = BenchmarkConfig(suite="folder", planners=("random", "uniform", "oracle",
                                                    "oracle@resolution=8"),
                          reference="uniform", max_views=3, candidates=4, size=32,
                          gt_points=300, gt_reference=16, budgets=(1, 3))
    ctx = Context(out=tmp_path / "out", meshes=meshes, progress=False, command="test")
    data = run(ctx, cfg)
    assert not data["failures"]
    for name in ("leaderboard.md", "leaderboard.html", "leaderboard.csv", "leaderboard.json",
                 "figures/coverage_curves.png", "results.csv"):
        assert (ctx.out / name).is_file(), name
    board = json.loads((ctx.out / "leaderboard.json").read_text())
    assert board["suite"] == "folder" and board["version"] == 1
    cov = board["summary"]["all"]["oracle"]["cov@3"]
    assert cov["n"] == 2 and 0 < cov["mean"] <= 1 and len(cov["ci95"]) == 2
    assert set(board["paired"]) == {"random", "oracle", "oracle@resolution=8"}
    assert board["summary"]["all"]["oracle@resolution=8"]["cov@3"]["n"] == 2
    assert "Paired differences" in (ctx.out / "leaderboard.md").read_text()
    cached = sorted(p.stat().st_mtime_ns for p in (ctx.out / "units").glob("*.json"))
    run(ctx, cfg)  # resumes: every unit is read back, none recomputed
    assert sorted(p.stat().st_mtime_ns for p in (ctx.out / "units").glob("*.json")) == cached


def test_benchmark_cli_names_a_bad_argument(tmp_path, capsys):
    code = main(["benchmark", "--suite", "folder", "--meshes", str(tmp_path / "missing"),
                 "--out", str(tmp_path / "out")])
    assert code == 2 and "--meshes" in capsys.readouterr().err
    code = main(["benchmark", "--planners", "nope", "--out", str(tmp_path / "o2")])
    assert code == 2 and "unknown planner" in capsys.readouterr().err


def test_a_scaled_mesh_source_keeps_its_scale_in_unit_params():
    from activehof.data.sources import ObjectSource
    from activehof.experiments.records import from_plain, to_plain

    scaled = ObjectSource("bunny", "bunny", "test", path="bunny.obj", scale=0.1)
    assert to_plain(scaled)["scale"] == 0.1
    assert from_plain(ObjectSource, to_plain(scaled)) == scaled


def test_a_planner_s_revision_enters_only_its_own_unit_digests(tmp_path, monkeypatch):
    from activehof.experiments import benchmark

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=(0.08, 0.06, 0.05)).export(meshes / "box-a.obj")
    cfg = BenchmarkConfig(suite="folder", planners=("pb-nbv", "random", "pb-nbv@sectors=1"),
                          max_views=3, budgets=(1,))
    ctx = Context(out=tmp_path / "out", meshes=meshes, progress=False)
    objects = suite_objects(get_suite("folder"), meshes)
    before = {u.params.planner: u for u in benchmark.make_units(ctx, cfg, objects, None)}
    assert before["pb-nbv"].params.label == f"revision {benchmark.REVISIONS['pb-nbv']}"
    assert before["random"].params.label == ""
    # a setting of pb-nbv is its own unit, with pb-nbv's revision and a file-safe key
    variant = before["pb-nbv@sectors=1"]
    assert variant.params.label == before["pb-nbv"].params.label
    assert variant.key == "box-a__pb-nbv@sectors=1__s0"
    assert variant.digest != before["pb-nbv"].digest
    monkeypatch.setitem(benchmark.REVISIONS, "pb-nbv", benchmark.REVISIONS["pb-nbv"] + 1)
    after = {u.params.planner: u for u in benchmark.make_units(ctx, cfg, objects, None)}
    assert after["pb-nbv"].digest != before["pb-nbv"].digest  # its cached units are stale
    assert after["random"].digest == before["random"].digest
    assert after["pb-nbv@sectors=1"].digest != variant.digest
