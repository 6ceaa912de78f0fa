"""The experiments: runner (cache, resume, pool, Ray), tables, metrics, and every --quick run."""

from __future__ import annotations

import csv
import hashlib
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from activehof.cli import main
from activehof.configs import Bounds, option
from activehof.data.build import BuildConfig, build_dataset
from activehof.data.render import RenderConfig
from activehof.data.sources import procedural_sources
from activehof.data.store import Dataset
from activehof.experiments import multiview
from activehof.experiments.common import EpisodeConfig, views_stats
from activehof.experiments.entropy import entropy_maps
from activehof.experiments.records import to_plain
from activehof.experiments.registry import EXPERIMENTS
from activehof.experiments.runner import CACHE_VERSION, Unit, UnitFailure, run_units
from activehof.experiments.tables import Table
from activehof.planning.episode import first_reach

REAL_DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-dev"


@pytest.fixture(scope="module")
def exp_data(tmp_path_factory) -> Path:
    """Two mugs and two shoes (one of each per split), 12 views of 32 px."""
    out = tmp_path_factory.mktemp("expdata") / "ds"
    build_dataset(out, procedural_sources({"mug": 2, "shoe": 2}, 0.5, 0),
                  BuildConfig(RenderConfig(views=12, size=32, supersample=1), points=400),
                  progress=False)
    return out


@pytest.fixture(scope="module")
def tiny_model(exp_data, tmp_path_factory) -> Path:
    from activehof.model.train import train

    run = tmp_path_factory.mktemp("exprun") / "run"
    train(exp_data, run, "tiny", steps=2, device="cpu", progress=False)
    return run


# --- tables and small pure functions --------------------------------------------------------

def test_table_renders_round_trips_and_checks_its_shape():
    t = Table("II", "views", ["Coverage", "ours", "paper"], [["70%", "2.00 / 0.10", "2.44 / 0.53"]],
              ["a note"])
    md = t.to_markdown().splitlines()
    assert md[2] == "| Coverage | ours | paper |" and md[3] == "|---|---|---|"
    assert md[4] == "| 70% | 2.00 / 0.10 | 2.44 / 0.53 |" and md[-1] == "- a note"
    assert "<td>2.44 / 0.53</td>" in t.to_html() and Table.from_dict(t.to_dict()) == t
    assert t.shape == (1, 3)
    with pytest.raises(ValueError, match="2 cells for 3 columns"):
        Table("X", "bad", ["a", "b", "c"], [["1", "2"]])


def test_views_to_coverage_counts_unreached_at_the_cap():
    assert first_reach([0.3, 0.69999999999999, 0.9], 0.7) == 2
    assert first_reach([0.3, 0.5], 0.7) is None and first_reach(None, 0.5) is None
    stats = views_stats([2, None, 4], cap=20)
    assert stats["unreached"] == 1 and stats["n"] == 3
    assert stats["mean"] == pytest.approx(26 / 3) and stats["std"] == pytest.approx(
        np.std([2, 20, 4]))


def test_entropy_maps_vote_and_visibility_by_hand():
    # Two single-view reconstructions on a 4^3 grid of 0.1 m voxels around the origin.
    a = np.array([[-0.15, -0.15, -0.15], [0.05, 0.05, 0.05], [0.05, 0.06, 0.05]])
    b = np.array([[-0.15, -0.15, -0.15], [0.15, 0.15, 0.15]])
    recon = {"center": np.zeros(3), "points": [a, b],
             "visible": [np.array([False, True, False]), np.array([False, True])]}
    ids, h, vis, whole = entropy_maps(recon, 2, 4, 0.4)
    # voxel 0 (both vote): p = 1, H = 0; voxel (2,2,2) and (3,3,3) (one vote each): H = 1 bit.
    assert list(ids) == [0, 42, 63] and list(h) == [0.0, 1.0, 1.0]
    # a's voxel 42 has 1 of 2 points visible: a tie counts as seen; b's voxel 63 is seen.
    assert list(vis) == [False, True, True]
    assert whole.shape == (4, 4, 4) and whole.sum() == pytest.approx(2.0)
    ids1, h1, _, _ = entropy_maps(recon, 1, 4, 0.4)
    assert list(ids1) == [0, 42] and np.all(h1 == 0)  # one reconstruction: no disagreement


def _square(params: dict) -> dict:
    if params["x"] < 0:
        raise ValueError("negative")
    return {"y": params["x"] ** 2, "t": time.perf_counter()}


def test_runner_caches_resumes_recomputes_stale_units_and_reports_errors(tmp_path):
    units = [Unit(f"u{i}", {"x": i}) for i in range(3)]
    first = run_units(_square, units, tmp_path, progress=False)
    assert [r["y"] for r in first] == [0, 1, 4]
    assert sorted(p.name for p in tmp_path.glob("*.json")) == ["u0.json", "u1.json", "u2.json"]
    again = run_units(_square, units, tmp_path, progress=False)
    assert again == first  # every unit came from the cache (same timestamps)
    changed = [units[0], Unit("u1", {"x": 5}), units[2]]
    mixed = run_units(_square, changed, tmp_path, progress=False)
    assert mixed[0] == first[0] and mixed[1]["y"] == 25 and mixed[2] == first[2]
    fresh = run_units(_square, units, tmp_path, resume=False, progress=False)
    assert fresh[0]["t"] != first[0]["t"]
    bad = run_units(_square, [Unit("neg", {"x": -1})], tmp_path, progress=False)
    assert isinstance(bad[0], UnitFailure) and bad[0].error == "ValueError: negative"
    assert not (tmp_path / "neg.json").exists()
    with pytest.raises(ValueError, match="unique"):
        run_units(_square, [units[0], units[0]], None, progress=False)
    with pytest.raises(ValueError, match="file name"):
        Unit("a/b", {})


@dataclass(frozen=True)
class _Point:
    x: float
    tags: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Cube:
    side: float
    corner: _Point | None
    volume: float


def _cube(params: _Point) -> _Cube:
    return _Cube(params.x, _Point(params.x, ("corner",)), np.float64(params.x) ** 3)


def test_typed_units_round_trip_through_the_cache_and_another_version_is_recomputed(tmp_path):
    units = [Unit(f"c{i}", _Point(float(i), ("a", "b"))) for i in range(1, 3)]
    first = run_units(_cube, units, tmp_path, progress=False)
    # In-process results are what the cache gives back: the same types, Python floats.
    assert first == [_Cube(1.0, _Point(1.0, ("corner",)), 1.0), _Cube(2.0, _Point(2.0, (
        "corner",)), 8.0)]
    assert type(first[1].volume) is float
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.json")}
    assert run_units(_cube, units, tmp_path, progress=False) == first
    assert {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.json")} == stamps
    cached = json.loads((tmp_path / "c1.json").read_text())
    assert cached["version"] == CACHE_VERSION and cached["params"] == {"x": 1.0,
                                                                       "tags": ["a", "b"]}
    # A cache file of another version (or shape) is recomputed, never read.
    (tmp_path / "c1.json").write_text(json.dumps({**cached, "version": CACHE_VERSION - 1}))
    (tmp_path / "c2.json").write_text(json.dumps({**cached, "result": {"side": 2.0}}))
    assert run_units(_cube, units, tmp_path, progress=False) == first
    assert all(p.stat().st_mtime_ns != stamps[p] for p in tmp_path.glob("*.json"))
    assert json.loads((tmp_path / "c1.json").read_text())["version"] == CACHE_VERSION


def test_a_calibration_file_s_place_is_not_in_the_digest_but_its_content_is():
    """Moving the calibration file (or the repository) keeps the cached stopping episodes, a
    refit (another sha256) reruns them, and a unit without one keeps the digest it had."""
    config = EpisodeConfig(max_views=6, candidates=None, size=None, gt_points=100,
                           gt_reference=100, resolution=20)

    def unit(**calibration: str) -> Unit:
        return Unit("u", replace(config, **calibration))

    here = unit(calibration_file="/a/calibration.json", calibration_sha256="1" * 64)
    assert unit(calibration_file="/b/moved.json", calibration_sha256="1" * 64).digest \
        == here.digest
    assert unit(calibration_file="/a/calibration.json", calibration_sha256="2" * 64).digest \
        != here.digest
    assert unit().digest == hashlib.sha256(json.dumps(to_plain(config), sort_keys=True)
                                           .encode()).hexdigest()[:16]


def test_a_fitted_planner_s_units_change_with_its_fit_settings_and_no_others_do():
    """The fit's settings are in a fitted planner's digest (a changed default reruns its
    episodes instead of reusing them); every other planner's unit keeps the digest it had
    before the stamp existed, and the label (the stopping experiment's role) is left alone. An
    unfitted planner that fits its final reconstruction (by default where it reads no depth)
    is stamped with that fit."""
    from activehof.data.sources import ObjectSource
    from activehof.experiments.common import Context
    from activehof.experiments.episodes import episode_params, planner_stamp
    from activehof.planning.registry import planner_spec
    from activehof.reconstruction.fitting import FitConfig

    config = EpisodeConfig(max_views=6, candidates=None, size=None, gt_points=100,
                           gt_reference=100, resolution=20)
    source = ObjectSource(object_id="cube", class_name="box", split="test", path="/a/cube.obj")

    def params(planner: str, label: str = ""):
        return episode_params(Context(out=Path("/tmp"), device="cpu"), source, "mesh folder",
                              planner, 0, 0.9, "true", config, "default", "sha", label)

    for planner in ("active-hof-depth", "active-hof@fit_reconstruction=false",
                    "oracle@resolution=8"):
        unit = Unit("u", params(planner, "true"))
        assert unit.params.stamp == "" and unit.params.label == "true"
        plain = to_plain(unit.params)
        del plain["stamp"]  # the params as they were written before the stamp existed
        assert unit.digest == hashlib.sha256(json.dumps(plain, sort_keys=True)
                                             .encode()).hexdigest()[:16]
    # a planner that fits its final reconstruction only (the RGB planners' default)
    assert params("active-hof").stamp.startswith("fit ")
    assert params("active-hof").stamp == params("active-hof-hull@fit_reconstruction=true").stamp
    fitted = params("active-hof-fit", "true")
    assert fitted.label == "true" and fitted.stamp.startswith("fit ")
    assert fitted.stamp == params("active-hof-hull-fit").stamp
    spec = planner_spec("active-hof-fit")
    # another default of the fit (a field the planner's options do not set) ...
    other = replace(spec, build=replace(spec.build, fit=FitConfig(mask_pixels=128)))
    assert "" != planner_stamp(other) != fitted.stamp
    assert planner_stamp(replace(spec, build=replace(spec.build, fit=FitConfig()))) \
        == fitted.stamp
    # ... or another setting of its options, which acts through the same FitConfig
    assert planner_stamp(planner_spec("active-hof-fit@fit_prior=parameters")) != fitted.stamp


def test_recon_unit_matches_activehof_eval_recon(exp_data, tiny_model):
    from activehof.data.store import Dataset
    from activehof.experiments.common import Context
    from activehof.model.evaluate import evaluate_recon
    from activehof.model.predictor import load_model

    ds = Dataset(exp_data)
    ref = evaluate_recon(load_model(tiny_model, "cpu")[0], ds, [1, 3], n_points=200,
                         progress=False)
    ctx = Context(out=exp_data, device="cpu")
    units = multiview.recon_units(ctx, ds, ds.object_ids("test"), (1, 3), 200, str(tiny_model),
                                  "sha")
    per_k = multiview.iou_by_k(run_units(multiview.recon_unit, units, None, progress=False),
                               (1, 3))
    for k in (1, 3):
        assert per_k[str(k)]["iou"] == pytest.approx(ref["per_k"][k]["iou"])
        assert per_k[str(k)]["iou_std"] == pytest.approx(ref["per_k"][k]["iou_std"])


def _values(results: list) -> np.ndarray:
    return np.array([[row.k, row.iou, row.chamfer_l1, row.fscore]
                     for r in results for row in r.rows])


def test_process_pool_gives_the_in_process_results_and_caches_them(tmp_path):
    units = [Unit(f"u{i}", {"x": i}) for i in range(4)]
    pooled = run_units(_square, units, tmp_path, workers=2, progress=False)
    assert [r["y"] for r in pooled] == [0, 1, 4, 9]
    assert run_units(_square, units, tmp_path, progress=False) == pooled  # all from the cache


def test_ray_gives_the_in_process_results(exp_data, tiny_model, tmp_path):
    pytest.importorskip("ray")
    from activehof.data.store import Dataset
    from activehof.experiments.common import Context

    ds = Dataset(exp_data)
    units = multiview.recon_units(Context(out=tmp_path, device="cpu"), ds,
                                  ds.object_ids("test"), (1, 2), 100, str(tiny_model), "sha")
    inline = run_units(multiview.recon_unit, units, None, progress=False)
    on_ray = run_units(multiview.recon_unit, units, None, workers=2, ray_address="local",
                       progress=False)
    np.testing.assert_allclose(_values(on_ray), _values(inline), rtol=1e-6)


# --- every experiment's --quick run and the report --------------------------------------------

TABLE_SHAPES = {  # experiment -> {table id: (rows, columns)} of the --quick runs below
    "entropy": {"I": (6, 6)},
    # II-c: 3 levels x 5 pairs; II-d: one row per planner
    "coverage": {"II": (3, 14), "II-a": (3, 14), "II-b": (3, 14), "II-c": (15, 8),
                 "II-d": (10, 3)},
    "multiview": {"III": (2, 5), "IV": (4, 3), "V": (4, 7)},
    "novel-class": {"VI": (4, 4), "VII": (3, 5)},
    "robot": {"VIII": (10, 7)},
    # quick: active-hof x 3 levels x (calibrated, own, true); IX-a, IX-b: each group's
    "stopping": {"IX": (9, 12), "IX-a": (9, 12), "IX-b": (9, 12)},
}
READS_MESHES = ("coverage", "stopping")  # the quick runs given --meshes REAL_DEV


@pytest.fixture(scope="module")
def quick_runs(exp_data, tiny_model, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("quick")
    outs, seconds = {}, {}
    for name in EXPERIMENTS:
        out = root / name
        argv = ["experiment", name, "--out", str(out), "--data", str(exp_data), "--model",
                str(tiny_model), "--quick", "--device", "cpu", "--json"]
        if name in READS_MESHES and REAL_DEV.exists():
            argv += ["--meshes", str(REAL_DEV)]
        t0 = time.perf_counter()
        assert main(argv) == 0, name
        seconds[name] = time.perf_counter() - t0
        outs[name] = out
    print("quick run seconds:", {k: round(v, 1) for k, v in seconds.items()})
    return outs


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_quick_run_writes_results_tables_and_figures(quick_runs, name):
    out = quick_runs[name]
    data = json.loads((out / "results.json").read_text())
    assert data["experiment"] == name and data["failures"] == []
    assert data["command"].startswith(f"activehof experiment {name} --out ")
    assert "--quick" in data["command"]
    shapes = {t["id"]: Table.from_dict(t).shape for t in data["tables"]}
    expected = dict(TABLE_SHAPES[name])
    if name in READS_MESHES and not REAL_DEV.exists():  # no group tables
        expected = {k: v for k, v in expected.items() if k[-2:] not in ("-a", "-b")}
    assert shapes == expected
    assert (out / "results.csv").read_text().count("\n") >= 2
    md = (out / "tables.md").read_text()
    assert all(f"**Table {tid}.**" in md for tid in expected)
    assert data["figures"] and all((out / "figures" / f).stat().st_size > 1000
                                   for f in data["figures"])
    assert data["findings"]
    assert list((out / "units").glob("*.json"))


def test_stopping_fits_a_calibration_on_training_objects_and_stops_on_it(
        quick_runs, tiny_model, exp_data, tmp_path):
    import shutil

    from activehof.data.store import Dataset
    from activehof.model.checkpoint import ModelLoadError
    from activehof.model.predictor import load_predictor

    out = quick_runs["stopping"]
    data = json.loads((out / "results.json").read_text())
    fitted = Path(data["settings"]["calibration"])
    calibration = json.loads(fitted.read_text())
    train = set(Dataset(exp_data).object_ids("train"))
    assert set(calibration["settings"]["objects"]) <= train  # never a test object
    rows = list(csv.DictReader((out / "results.csv").open()))
    calibrated = [r for r in rows if r["stop"] == "calibrated"]
    assert calibrated and all(r["stopped_by"] in ("calibrated", "cap") for r in calibrated)
    # The calibration read from beside the weights, and refused for other weights.
    model = tmp_path / "run"
    shutil.copytree(tiny_model, model)
    shutil.copy(fitted, model / "model.calibration.json")
    assert load_predictor(model).calibration.for_planner("active-hof") is not None
    broken = json.loads(fitted.read_text()) | {"model": "0" * 64}
    (model / "model.calibration.json").write_text(json.dumps(broken))
    with pytest.raises(ModelLoadError, match="fitted for other weights"):
        load_predictor(model)


def test_stopping_measures_each_rule_against_a_perfect_stop_on_the_same_path(quick_runs):
    summary = json.loads((quick_runs["stopping"] / "results.json").read_text())["summary"]["all"]
    perfect = [summary["active-hof"][a]["true"] for a in ("0.7", "0.8", "0.9")]
    for cell in perfect:
        assert cell["n"] >= 1 and cell["over_path"] == pytest.approx(1.0)
        # The first view at the target is at the target, unless the episode never got there.
        assert cell["reached"] == pytest.approx(1.0 - cell["capped"])
    views = [c["views"] for c in perfect]
    assert views == sorted(views)  # a higher level is reached no earlier on the same path
    for a in ("0.7", "0.8", "0.9"):
        for stop in ("calibrated", "own"):
            cell = summary["active-hof"][a][stop]
            assert cell["over_path"] == pytest.approx(cell["views"] / cell["own_path"])


@pytest.mark.skipif(not REAL_DEV.exists(), reason="needs shared/data/real-dev")
def test_stopping_evaluates_a_mesh_folder_beside_the_held_out_objects(quick_runs):
    data = json.loads((quick_runs["stopping"] / "results.json").read_text())
    rows = list(csv.DictReader((quick_runs["stopping"] / "results.csv").open()))
    scans = {r["object"] for r in rows if r["group"] == "mesh folder"}
    assert scans and scans <= {p.stem if p.is_file() else p.name for p in REAL_DEV.iterdir()}
    assert {r["object"] for r in rows if r["group"] == "dataset"}.isdisjoint(scans)
    summary = data["summary"]
    for level in ("0.7", "0.8", "0.9"):
        cells = [summary[g]["active-hof"][level]["calibrated"]["n"]
                 for g in ("dataset", "mesh folder")]
        assert all(n >= 1 for n in cells)
        assert sum(cells) == summary["all"]["active-hof"][level]["calibrated"]["n"]
    assert any(line.startswith("mesh folder objects: ") for line in data["findings"])


def test_calibrate_command_writes_the_file_it_names(tiny_model, exp_data, tmp_path, capsys):
    out = tmp_path / "cal.json"
    argv = ["calibrate", "--model", str(tiny_model), "--data", str(exp_data), "--quick",
            "--planners", "active-hof-hull", "--out", str(out), "--work", str(tmp_path / "w"),
            "--workers", "1", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["file"] == str(out) and set(summary["planners"]) == {"active-hof-hull"}
    assert summary["planners"]["active-hof-hull"]["episodes"] == 2  # 2 objects x 2 seeds, half
    assert main(["calibrate", "--model", str(tiny_model), "--planners", "oracle", "--quick",
                 "--out", str(out)]) == 2  # no learned belief to calibrate


def test_quick_numbers_are_consistent(quick_runs):
    cov = json.loads((quick_runs["coverage"] / "results.json").read_text())["summary"]["all"]
    for level in ("0.7", "0.8", "0.9"):
        for stats in cov[level].values():
            assert stats["mean"] is None or 1 <= stats["mean"] <= 6  # quick cap: 6 views
    # More coverage never needs fewer views (same episodes, read at a higher level).
    oracle = [cov[a]["oracle"]["mean"] for a in ("0.7", "0.8", "0.9")]
    assert oracle == sorted(oracle)
    robot = json.loads((quick_runs["robot"] / "results.json").read_text())["summary"]
    for stats in robot.values():
        assert stats["n"] == 1 and 0.5 <= stats["seg_iou"] <= 1 and stats["motion_cost"] > 0
    novel = json.loads((quick_runs["novel-class"] / "results.json").read_text())
    models = {c: Path(m) for c, m in novel["settings"]["models"].items()}
    # Two stages: the evaluated model is the fine-tune of the class's first-stage run.
    assert {m.name for m in models.values()} == {"mug-only-tiny-from-2", "shoe-only-tiny-from-2"}
    for c, m in models.items():
        init = json.loads((m / "config.json").read_text())["init"]["model"]
        assert Path(init) == m.parent / f"{c}-only"
        assert json.loads((m / "state.json").read_text())["step"] == 1


def test_novel_class_never_trains_on_a_test_object_and_keeps_one_folder_per_recipe(tmp_path):
    from types import SimpleNamespace

    from activehof.experiments.novel_class import (
        NovelClassConfig,
        _train_stage,
        check_disjoint,
        recipe_folder,
    )

    def fake(root, sources, train_ids=()):
        return SimpleNamespace(root=tmp_path / root,
                               object_ids=lambda split, classes: list(train_ids),
                               meta=lambda i: {"source": sources[i]})

    test = fake("procedural", {"mug-0003": "procedural mug seed 6"})
    # Ids repeat across datasets built with other seeds: the sources decide.
    apart = fake("train-wide", {"mug-0003": "procedural mug seed 7"}, ["mug-0003"])
    check_disjoint(apart, test, ["mug-0003"])
    leaking = fake("leaky", {"mug-0000": "procedural mug seed 6"}, ["mug-0000"])
    with pytest.raises(ValueError, match="trains on 1 of the test objects.*another --seed"):
        check_disjoint(leaking, test, ["mug-0003"])
    check_disjoint(test, test, ["mug-0003"])  # one dataset: its splits never overlap

    ctx = SimpleNamespace(out=tmp_path / "exp")
    data = SimpleNamespace(root=tmp_path)
    first = recipe_folder(ctx, data, NovelClassConfig())
    assert recipe_folder(ctx, data, NovelClassConfig(train_steps=9000)) == first  # resumes
    other = recipe_folder(ctx, data, NovelClassConfig(train_config="fast"))
    assert other != first and other.parent == first.parent == ctx.out / "models"
    assert json.loads((other / "recipe.json").read_text())["preset"] == "fast"
    # A run longer than asked is refused, not reported as the shorter one.
    (first / "mug-only").mkdir()
    (first / "mug-only" / "state.json").write_text(json.dumps({"step": 4500}))
    with pytest.raises(ValueError, match="trained for 4500 steps, more than the 3000"):
        _train_stage(ctx, data, "mug", first / "data-mug", first / "mug-only", "cpu-long", 3000)


def test_rerun_resumes_from_the_cache(quick_runs, exp_data, tiny_model, capsys):
    out = quick_runs["multiview"]
    before = (out / "results.json").read_text()
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "units").glob("*.json")}
    assert main(["experiment", "multiview", "--out", str(out), "--data", str(exp_data),
                 "--model", str(tiny_model), "--quick", "--device", "cpu", "--json"]) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "units").glob("*.json")} == mtimes
    assert json.loads((out / "results.json").read_text())["summary"] == json.loads(
        before)["summary"]
    capsys.readouterr()


def test_report_gathers_every_experiment(quick_runs, tmp_path, capsys):
    preamble = tmp_path / "preamble.md"
    preamble.write_text("Built with\n\n```bash\nactivehof data build --out d\n\nmore\n```\n")
    assert main(["experiment", "report", "--results", str(next(iter(quick_runs.values())).parent),
                 "--out", str(tmp_path), "--preamble", str(preamble), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["missing"] == [] and len(summary["experiments"]) == len(EXPERIMENTS)
    md = (tmp_path / "results.md").read_text()
    assert md.startswith("# Results: the paper's experiments, reproduced\n\nBuilt with\n\n```bash")
    page = (tmp_path / "results.html").read_text()
    assert "<p>Built with</p><pre>activehof data build --out d\n\nmore</pre>" in page
    for shapes in TABLE_SHAPES.values():
        assert f"**Table {next(iter(shapes))}.**" in md
    assert (md.count("Command: `activehof experiment ") == len(EXPERIMENTS)
            and "Why ours differs" in md)
    page = (tmp_path / "results.html").read_text()
    assert page.count("<table>") >= 8 and "<img src='figures/results/robot/robot_poses.png'" in page
    assert (tmp_path / "figures/results/entropy/entropy_map_40.png").is_file()


def test_clear_errors(tmp_path, capsys):
    assert main(["experiment", "coverage", "--out", str(tmp_path), "--alphas", "70,80"]) == 2
    assert "--alphas: each value must be in (0, 1], got 70" in capsys.readouterr().err
    assert main(["experiment", "report", "--results", str(tmp_path / "none"),
                 "--out", str(tmp_path)]) == 2
    assert main(["experiment", "report", "--results", str(tmp_path), "--out", str(tmp_path),
                 "--preamble", str(tmp_path / "missing.md")]) == 2
    assert "no preamble file" in capsys.readouterr().err


def test_robot_runs_active_hof_with_depth(exp_data, tiny_model, tmp_path, capsys):
    argv = ["experiment", "robot", "--out", str(tmp_path), "--data", str(exp_data), "--model",
            str(tiny_model), "--quick", "--device", "cpu", "--json", "--planner"]
    assert main([*argv, "active-hof-depth"]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["failures"] == [] and data["settings"]["planner"] == "active-hof-depth"
    assert all(s["n"] == 1 and s["seg_iou"] > 0.5 for s in data["summary"].values())
    capsys.readouterr()
    assert main([*argv, "oracle"]) == 2
    assert "plans on the true surface" in capsys.readouterr().err


def test_coverage_with_depth_noise(exp_data, tiny_model, tmp_path, capsys):
    assert main(["experiment", "coverage", "--out", str(tmp_path), "--data", str(exp_data),
                 "--model", str(tiny_model), "--quick", "--device", "cpu", "--json",
                 "--planners", "info-gain,active-hof-depth", "--depth-noise"]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["failures"] == [] and data["settings"]["depth_noise"] is True
    assert data["command"].endswith("--depth-noise")
    units = [json.loads(p.read_text()) for p in (tmp_path / "units").glob("*.json")]
    assert units and all(u["params"]["config"]["depth_noise"] for u in units)
    capsys.readouterr()


def test_coverage_compares_settings_of_one_planner_side_by_side(exp_data, tmp_path, capsys):
    """``NAME@option=value`` is a planner of its own: its own units and its own column."""
    assert main(["experiment", "coverage", "--out", str(tmp_path), "--data", str(exp_data),
                 "--quick", "--json", "--planners", "oracle,oracle@resolution=8"]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["failures"] == []
    with (tmp_path / "results.csv").open() as f:
        assert {r["planner"] for r in csv.DictReader(f)} == {"oracle", "oracle@resolution=8"}
    units = [json.loads(p.read_text()) for p in (tmp_path / "units").glob("*@resolution=8*")]
    assert units and {u["params"]["planner"] for u in units} == {"oracle@resolution=8"}
    assert "Vis. max. (GT points) (resolution=8)" in (tmp_path / "tables.md").read_text()
    capsys.readouterr()


def test_quick_experiment_without_data_builds_a_cached_default_dataset(tmp_path, tiny_model,
                                                                       capsys):
    cache = tmp_path / "cache"
    args = ["experiment", "entropy", "--quick", "--model", str(tiny_model), "--device", "cpu",
            "--cache", str(cache), "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "building the quick default dataset" in err and "activehof data build" in err
    data = cache / "dataset-quick"
    assert len(Dataset(data)) == 12 and len(Dataset(data).object_ids("test")) == 6
    stamp = (data / "manifest.json").stat().st_mtime_ns
    assert main(args + ["--out", str(tmp_path / "b")]) == 0  # reused, not rebuilt
    assert "building" not in capsys.readouterr().err
    assert (data / "manifest.json").stat().st_mtime_ns == stamp
    command = json.loads((tmp_path / "b" / "results.json").read_text())["command"]
    assert f"--data {data}" in command


def test_robot_motion_comparison_runs_every_variant_on_the_same_episodes(exp_data, tiny_model,
                                                                           tmp_path):
    argv = ["experiment", "robot", "--out", str(tmp_path), "--data", str(exp_data), "--model",
            str(tiny_model), "--quick", "--device", "cpu", "--json", "--motion"]
    assert main(argv) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["failures"] == [] and data["command"].endswith("--motion")
    table = next(Table.from_dict(t) for t in data["tables"] if t["id"] == "VIII-b")
    assert [row[0] for row in table.rows] == ["greedy next-best-view", "motion-aware greedy",
                                             "cover, short tour", "cover, arm tour",
                                             "cover, shortest arm tour of 4 covers"]
    assert [row[1] for row in table.rows] == ["active-hof", "active-hof+w0.02",
                                             "active-hof-cover+tour", "active-hof-cover+arm-tour",
                                             "active-hof-cover+arm-tourx4"]
    assert all(row[2] == "6" for row in table.rows)  # six shoes x one yaw x one first view
    assert all(float(row[4]) >= 0 and float(row[5]) >= 0 for row in table.rows)


def test_paired_interval_treats_objects_as_the_sample():
    from scipy import stats

    from activehof.experiments.coverage import object_interval

    rng = np.random.default_rng(0)
    objects = [f"obj-{i}" for i in range(6) for _ in range(3)]
    diffs = rng.integers(-2, 3, len(objects)).astype(float)
    low, high = object_interval(objects, diffs)
    # Equal episodes per object: Student's t over the 6 per-object means.
    means = diffs.reshape(6, 3).mean(axis=1)
    ref = stats.t.interval(0.95, 5, loc=means.mean(), scale=stats.sem(means))
    assert np.allclose((low, high), ref)
    # Unequal episodes: centred on the episodes' mean; three episodes per object are not three
    # independent samples, so the interval is wider than the naive one over episodes.
    objects2, diffs2 = objects[:-2], diffs[:-2]
    low2, high2 = object_interval(objects2, diffs2)
    assert np.isclose((low2 + high2) / 2, diffs2.mean())
    shared = ["a", "a", "a", "a", "b", "b", "b", "b"]
    wide = object_interval(shared, np.array([1.0, 1, 1, 1, -1, -1, -1, -1]))
    naive = stats.t.interval(0.95, 7, loc=0.0, scale=stats.sem([1.0] * 4 + [-1.0] * 4))
    assert wide[1] - wide[0] > naive[1] - naive[0]
    assert all(np.isnan(object_interval(["a", "a"], np.array([1.0, 2.0]))))


# --- a toy experiment registered from outside: the CLI, the cache and the report read it -------

@dataclass(frozen=True)
class ToyConfig:
    count: int = option(3, "how many squares", bounds=Bounds(1))
    levels: tuple[float, ...] = option((0.5,), "levels to mark", bounds=Bounds(0.0, 1.0))
    loud: bool = option(False, "shout the title")
    hidden: int = 7
    """Not an option: no metadata."""


def _toy_unit(params: _Point) -> _Cube:
    return _Cube(params.x, None, params.x ** 2)


def _toy_run(ctx, cfg: ToyConfig) -> dict:
    from activehof.experiments.common import failures_of, write_outputs

    units = [Unit(f"n{i}", _Point(float(i))) for i in range(cfg.count)]
    results = ctx.sweep(_toy_unit, units, "toy")
    table = Table("T", "Squares!" if cfg.loud else "Squares", ["n", "n^2"],
                  [[f"{r.side:g}", f"{r.volume:g}"] for r in results])
    return write_outputs(ctx, "toy", {"count": cfg.count, "levels": list(cfg.levels)},
                         [{"n": r.side} for r in results], {}, [table], ["a finding"], [],
                         failures_of(units, results))


def test_a_registered_toy_experiment_runs_through_the_cli_and_the_report(tmp_path, capsys,
                                                                         monkeypatch):
    from activehof.experiments.registry import ExperimentSpec

    spec = ExperimentSpec("toy", ToyConfig, lambda quick: ToyConfig(count=2 if quick else 3),
                          _toy_run, "A toy experiment (Table T)", "it is a toy",
                          needs_data=False)
    monkeypatch.setitem(EXPERIMENTS, "toy", spec)
    assert main(["experiment", "toy", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--count COUNT" in text and "how many squares (default 3; --quick: 2)" in text
    assert "--loud" in text and "--hidden" not in text
    out = tmp_path / "runs" / "toy"
    assert main(["experiment", "toy", "--out", str(out), "--count", "4", "--levels",
                 "0.25,0.75", "--loud", "--workers", "1", "--json"]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["settings"] == {"count": 4, "levels": [0.25, 0.75]}
    assert data["tables"][0]["title"] == "Squares!" and data["tables"][0]["rows"][3] == ["3", "9"]
    assert data["command"].endswith("--count 4 --levels 0.25,0.75 --loud")
    assert len(list((out / "units").glob("*.json"))) == 4
    capsys.readouterr()
    assert main(["experiment", "toy", "--out", str(tmp_path / "bad"), "--count", "0"]) == 2
    assert "--count: must be at least 1, got 0" in capsys.readouterr().err
    assert main(["experiment", "report", "--results", str(tmp_path / "runs"), "--out",
                 str(tmp_path / "report"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["experiments"] == ["toy"] and "toy" not in summary["missing"]
    md = (tmp_path / "report" / "results.md").read_text()
    assert "## A toy experiment (Table T)" in md and "Why ours differs: it is a toy" in md
    assert "**Table T.** Squares!" in md
