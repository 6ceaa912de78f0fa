"""Bad input and faults, command by command: one table of cases, each ending with its exit code
(2: bad input, 1: an I/O failure, 130: an interrupt), a one-line message that names the
argument or file, no traceback and nothing left behind. New commands and options join the
table."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

from activehof.capture.sensor import Observation
from activehof.cli import main
from activehof.data.build import BuildConfig, build_dataset
from activehof.data.render import RenderConfig
from activehof.data.sources import ObjectSource
from activehof.geometry.camera import Intrinsics
from activehof.model.checkpoint import save_weights
from activehof.model.config import get_preset
from activehof.model.network import MultiHOF
from activehof.model.train import train
from activehof.objects.mesh import MeshError, load_mesh


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bad")
    mesh = root / "box.obj"
    trimesh.creation.box((0.1, 0.08, 0.06)).export(mesh)
    sources = [ObjectSource(f"box{i}", "box", "test" if i == 3 else "train", path=str(mesh))
               for i in range(4)]
    data = root / "ds"
    build_dataset(data, sources, BuildConfig(RenderConfig(views=8, size=32, supersample=1),
                                             points=300), progress=False)
    run = root / "run"
    train(data, run, "tiny", steps=1, progress=False)
    config = get_preset("tiny").model
    config.fov_x_deg = config.fov_y_deg = 42.6
    nan_model = MultiHOF(config)
    with torch.no_grad():
        for p in nan_model.parameters():
            p.fill_(float("nan"))
    save_weights(root / "nan.safetensors", nan_model)
    (root / "a-file").write_text("not a folder")
    (root / "a-folder").mkdir()
    broken = root / "broken-ds"
    broken.mkdir()
    (broken / "manifest.json").write_text('{"format": "activehof-dataset", "vers')
    _issue32_files(root, run, data)
    return {"root": root, "mesh": mesh, "data": data, "run": run, "nan": root / "nan.safetensors",
            "file": root / "a-file", "folder": root / "a-folder", "broken": broken}


def _issue32_files(root: Path, run: Path, data: Path) -> None:
    """Weights whose metadata asks for a giant network, a model's sidecar card, folders of
    other commands and a second dataset."""
    import shutil

    from safetensors.torch import load_file, save_file

    tensors = load_file(run / "model.safetensors")
    config = json.loads((run / "config.json").read_text())["model"]
    for name, change in (("big-image", {"image_size": 200000}),
                         ("big-layer", {"g2_hidden": [400000000]})):
        save_file(tensors, root / f"{name}.safetensors", metadata={
            "format": "activehof-multihof", "schema_version": "1",
            "model_config": json.dumps({**config, **change})})
    shutil.copy(run / "model.safetensors", root / "card.safetensors")
    (root / "card.json").write_text(json.dumps({"model_config": config}))
    (root / "exp-coverage").mkdir()
    (root / "exp-coverage" / "results.json").write_text('{"experiment": "coverage"}')
    (root / "imported").mkdir()
    (root / "imported" / ".activehof-out.json").write_text('{"command": "import"}')
    shutil.copytree(data, root / "ds2")


# (argv with {placeholders}, exit code, phrase of the message, path that must not appear)
CASES = [
    ("train --data {data} --out {root}/t1 --batch-size 0", 2, "--batch-size: must be at least 1",
     "t1"),
    ("train --data {data} --out {root}/t2 --device tpu", 2, "unknown device 'tpu'", "t2"),
    ("train --data {data} --out {root}/t3 --steps 0", 2, "--steps: must be at least 1", "t3"),
    ("train --data {data} --out {root}/t4 --steps -5", 2, "--steps: must be at least 1", "t4"),
    ("train --data {data} --out {run} --resume --lr 0.5", 2, "cannot change a resumed run", None),
    ("train --data {broken} --out {root}/t5", 2, "manifest.json is not valid JSON", "t5"),
    ("plan {mesh} --out {root}/p1 --size 0", 2, "--size: must be at least 16", "p1"),
    ("plan {mesh} --out {root}/p2 --size -32", 2, "--size: must be at least 16", "p2"),
    ("plan {mesh} --out {root}/p3 --size 2", 2, "--size: must be at least 16", "p3"),
    ("plan {mesh} --out {root}/p4 --recon-points 0", 2, "--recon-points: must be at least 1",
     "p4"),
    ("plan {mesh} --out {file}", 2, "is a file, not a folder", None),
    ("plan {mesh} --out {root}/p5 --coverage 1.5", 2, "--coverage: must be in (0, 1]", "p5"),
    ("plan {mesh} --out {root}/p9 --resolution 0", 2, "--resolution: must be at least 1", "p9"),
    ("plan {mesh} --out {root}/p10 --visibility exakt", 2, "--visibility: invalid choice",
     "p10"),
    ("plan {mesh} --out {root}/p11 --planner active-hof-cover --cover-alternatives 3", 2,
     "use the cover order 'tour'", "p11"),
    ("capture {mesh} --out {file}", 2, "is a file, not a folder", None),
    ("capture {mesh} --out {file}/sub", 2, "is a file, so", None),
    ("capture {root}/missing.obj --out {root}/c1", 2, "mesh file not found", "c1"),
    ("data build --classes box --count 1 --points 0 --out {root}/d1", 2,
     "--points: must be at least 1", "d1"),
    ("data build --classes box --count 1 --points -5 --out {root}/d2", 2,
     "--points: must be at least 1", "d2"),
    ("data build --classes box --count 1 --out {file}", 2, "is a file, not a folder", None),
    ("data build --classes box --count 1 --test-fraction 1.5 --out {root}/d3", 2,
     "--test-fraction: must be in [0, 1)", "d3"),
    ("data show {data} --out {folder}", 2, "is a folder; give a file name", None),
    ("data show {data} --out {root}/s1.png --views-per-object -3", 2,
     "--views-per-object: must be at least 1", "s1.png"),
    ("data show {data} --out {root}/s2.png --objects 0", 2, "--objects: must be at least 1",
     "s2.png"),
    ("data show {broken} --out {root}/s3.png", 2, "manifest.json is not valid JSON", "s3.png"),
    ("eval recon --model {run} --data {data} --points 0", 2, "--points: must be at least 1",
     None),
    ("eval recon --model {run} --data {data} --views 5..1", 2, "the range 5..1 is empty", None),
    ("eval recon --model {run} --data {data} --out {file}", 2, "is a file, not a folder", None),
    ("eval recon --model {nan} --data {data}", 2, "non-finite values", None),
    ("eval figure --model {run} --data {data} --views 0 --out {root}/f1.png", 2,
     "--views: must be at least 1", "f1.png"),
    ("eval figure --model {run} --data {data} --objects 0 --out {root}/f2.png", 2,
     "--objects must be at least 1", "f2.png"),
    ("shapes sample --class mug --count 1 --columns 0 --out {root}/sh1", 2,
     "--columns: must be at least 1", "sh1"),
    ("experiment coverage --quick --max-views 0 --out {root}/e1", 2,
     "--max-views: must be at least 1", "e1"),
    # issue 32, group 3: Python-internal messages for arguments
    ("data build --classes box --count abc --out {root}/d4", 2,
     "--count: expected positive whole numbers separated by commas, got 'abc'", "d4"),
    ("experiment entropy --quick --elevation-deg nan --out {root}/e2", 2,
     "--elevation-deg: expected a finite number, got 'nan'", "e2"),
    ("experiment robot --quick --yaws 0,inf --out {root}/e3", 2,
     "--yaws: expected finite numbers separated by commas", "e3"),
    ("import {root} --format transforms --threshold nan --out {root}/i1", 2,
     "--threshold: expected a finite number", "i1"),
    ("shapes sample --class mug --count 1 --param height=nan --out {root}/sh2", 2,
     "--param height=nan: expected a finite number", "sh2"),
    ("train --data {data} --out {root}/t6 --image-size 200000", 2,
     "--image-size: must be between 16 and 1024, got 200000", "t6"),
    # group 4: misleading messages
    ("eval recon --model {root}/card.json --data {data}", 2,
     "card.json is a model's JSON sidecar card, not its weights; pass", None),
    # group 6: sizes whose arrays cannot fit are refused with the figure, before any work
    ("plan {mesh} --out {root}/p6 --size 100000", 2, "--size 100000 needs about 2.3 TiB", "p6"),
    ("plan {mesh} --out {root}/p7 --epsilon 1e-9", 2,
     "--epsilon 1e-09 (2.07e+10 candidates a step) needs about", "p7"),
    ("plan {mesh} --out {root}/p8 --model {run} --recon-points 2000000000", 2,
     "--recon-points 2000000000 needs about", "p8"),
    ("capture {mesh} --out {root}/c2 --size 100000", 2,
     "--size 100000 with --supersample 2 needs about", "c2"),
    ("eval recon --model {root}/big-image.safetensors --data {data}", 2,
     "image_size must be 16 to 1024 pixels, got 200000", None),
    ("eval recon --model {root}/big-layer.safetensors --data {data}", 2,
     "g2_hidden must be at most 8 layers of 1 to 16384 units", None),
    # group 8: a resume refuses every changed option, listing them
    ("train --data {data} --out {run} --resume --seed 5 --config fast", 2,
     "--config fast, --seed 5 cannot change a resumed run (it was started with --config "
     "tiny, --seed 0)", None),
    ("train --data {root}/ds2 --out {run} --resume", 2,
     "cannot change a resumed run (it was started with --data", None),
    # group 9: checked before the work
    ("train --data {data} --out {root}/t7 --export ../evil", 2,
     "--export: model name '../evil' must be letters, digits, - and _ only", "t7"),
    ("train --data {data} --out {root}/t8 --points 100000", 2,
     "--points 100000 is more than the 300 surface points per object", "t8"),
    # groups 7 and 12: a folder another command (or experiment) wrote is refused
    ("plan {mesh} --out {root}/imported --planner random", 2,
     "imported holds the output of `activehof import`; give `activehof plan` another --out",
     None),
    ("experiment entropy --quick --out {root}/exp-coverage", 2,
     "exp-coverage holds the output of `activehof experiment coverage`", None),
    # group 13: NaN and negative values
    ("experiment robot --quick --motion-weight nan --out {root}/e4", 2,
     "--motion-weight: expected a finite number, got 'nan'", "e4"),
    ("experiment robot --quick --motion-weight -1 --out {root}/e5", 2,
     "--motion-weight: must be at least 0, got -1", "e5"),
    # an option the experiment would not read is refused, not ignored
    ("experiment robot --quick --meshes {root} --out {root}/e6", 2,
     "experiment robot plans on objects of its own and reads no --meshes", "e6"),
    # issue 28: the benchmark
    ("benchmark --suite folder --meshes {root}/no-such-folder --out {root}/b1", 2,
     "--meshes", "b1"),
    ("benchmark --suite folder --out {root}/b2", 2, "pass --meshes DIR", "b2"),
    ("benchmark --planners nope --out {root}/b3", 2, "unknown planner 'nope'", "b3"),
    ("benchmark --reference uniform --planners random --out {root}/b4", 2,
     "must be one of the planners benchmarked", "b4"),
]


@pytest.mark.parametrize(("argv", "code", "phrase", "leftover"), CASES,
                         ids=[c[0].split(" --")[0] + f" #{i}" for i, c in enumerate(CASES)])
def test_bad_input_gets_one_clear_line(files, capsys, argv, code, phrase, leftover):
    args = argv.format(**{k: str(v) for k, v in files.items()}).split()
    rc = main(args)  # argparse's own errors return their code too
    err = capsys.readouterr().err
    assert rc == code, err
    assert phrase in err, err
    assert "Traceback" not in err
    if leftover:
        assert not (files["root"] / leftover).exists(), f"{leftover} was left behind"


def test_an_interrupt_says_how_to_resume(files, capsys, monkeypatch):
    import activehof.cli.shapes_cmd as shapes_cmd

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(shapes_cmd, "_list", interrupted)
    assert main(["shapes", "list"]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "rerun the same command" in err


def test_a_closed_pipe_ends_quietly(tmp_path):
    proc = subprocess.run(f"{sys.executable} -m activehof.cli shapes list | head -c 20",
                          shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stdout and "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


def test_resume_drops_a_torn_last_log_line_and_writes_nothing_before_its_checks(files, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(files["run"], run)
    config_before = (run / "config.json").read_bytes()
    with open(run / "log.jsonl", "a") as fh:
        fh.write('{"step": 1, "loss": 0.0')  # killed mid-write
    with pytest.raises(ValueError, match="cannot change a resumed run"):
        train(files["data"], run, resume=True, overrides={"lr": 0.5}, progress=False)
    assert (run / "config.json").read_bytes() == config_before
    result = train(files["data"], run, steps=2, resume=True, progress=False)
    assert result.step == 2
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 1]


# --- fuzz: the mesh loader and Observation ---------------------------------------------------

@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from([".obj", ".ply", ".glb", ".stl"]),
       st.one_of(st.binary(max_size=600),
                 st.lists(st.sampled_from(["v 0 0 0", "v 0.1 0 0", "v 0 0.1 0", "v nan 0 1",
                                           "v 1e30 0 0", "f 1 2 3", "f 1 2 9", "vt 0 0", "f",
                                           "v", "o x", "ply", "format ascii 1.0",
                                           "element vertex 3", "end_header"]),
                          max_size=12).map(lambda lines: "\n".join(lines).encode())))
def test_the_mesh_loader_gives_a_mesh_or_one_clear_error(tmp_path, suffix, data):
    path = tmp_path / f"fuzz{suffix}"
    path.write_bytes(data)
    try:
        mesh = load_mesh(path)
    except MeshError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
        return
    assert len(mesh.faces) > 0 and np.all(np.isfinite(mesh.vertices))


DTYPES = st.sampled_from([np.uint8, np.float32, np.float64, np.int16, np.bool_])


@settings(max_examples=80, deadline=None)
@given(arrays(DTYPES, array_shapes(min_dims=1, max_dims=3, max_side=5)),
       arrays(DTYPES, array_shapes(min_dims=1, max_dims=3, max_side=5)),
       arrays(DTYPES, array_shapes(min_dims=1, max_dims=3, max_side=5)),
       arrays(np.float64, st.sampled_from([(4, 4), (3, 4), (4,)]),
              elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_observation_accepts_valid_data_or_names_the_problem(rgb, mask, depth, pose):
    try:
        obs = Observation(rgb, mask, depth, Intrinsics.square(max(1, rgb.shape[-2]
                                                                  if rgb.ndim > 1 else 1)), pose)
    except ValueError as exc:
        assert str(exc).startswith(("Observation", "intrinsics")), exc
        return
    assert obs.rgb.dtype == np.uint8 and obs.mask.dtype == np.bool_


def test_a_full_disk_is_an_io_error_with_the_path(files, capsys, monkeypatch):
    import errno
    import os

    def full(src, dst):  # the rename that finishes every atomic write
        raise OSError(errno.ENOSPC, "No space left on device", str(dst))

    # os.replace, not an activehof function: a module imported during the test would keep a
    # patched function after it.
    monkeypatch.setattr(os, "replace", full)
    out = files["root"] / "full.png"
    assert main(["data", "show", str(files["data"]), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and str(out) in err and "Traceback" not in err
    assert not out.exists() and not list(out.parent.glob(".full.png.*"))  # no temporary left


def test_ctrl_c_during_a_parallel_build_stops_it_cleanly_and_a_rerun_resumes(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C sends it: one message from the
    parent (exit 130), no worker tracebacks, the queue is dropped, the rerun completes."""
    import os
    import signal
    import time

    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "activehof.cli", "data", "build", "--classes", "box,mug",
           "--count", "12", "--views", "8", "--size", "32", "--out", str(out), "--workers", "2"]
    # A terminal's child has SIGINT at its default; a process that inherits it ignored (as
    # from a pytest worker that ignores it) rightly keeps ignoring it and never stops.
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not list(out.glob("objects/*/meta.json")) and time.time() < deadline:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert len(list(out.glob("objects/*/meta.json"))) < 24  # the queue was not worked off
    done = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and json.loads(done.stdout)["objects"] == 24


# --- issue 32: outputs, arguments and models -------------------------------------------------

def _plan(files, out: Path, *extra: str) -> int:
    return main(["plan", str(files["mesh"]), "--planner", "random", "--size", "32",
                 "--stop", "true", "--out", str(out), *extra])


def test_a_mesh_name_with_html_is_escaped_in_the_episode_page(files, tmp_path):
    import shutil

    mesh = tmp_path / "<img src=x onerror=alert(1)>&.obj"  # (no "/" in a file name)
    shutil.copy(files["mesh"], mesh)
    assert main(["plan", str(mesh), "--planner", "random", "--size", "32", "--max-views", "1",
                 "--stop", "true", "--out", str(tmp_path / "out")]) == 0
    page = (tmp_path / "out" / "episode.html").read_text()
    assert "<img src=x" not in page
    assert "<title>&lt;img src=x onerror=alert(1)&gt;&amp;.obj: random</title>" in page
    data = page.split('<script id="data" type="application/json">')[1].split("</script>")[0]
    assert json.loads(data)["title"] == "<img src=x onerror=alert(1)>&.obj: random"


@settings(max_examples=60, deadline=None)
@given(st.text())
def test_json_in_a_script_element_cannot_close_it(text):
    from activehof.viz.episode_page import script_json

    blob = script_json({"title": text})
    assert not set("<>&\u2028\u2029") & set(blob)
    assert json.loads(blob)["title"] == text


def test_a_plan_rerun_into_its_folder_removes_the_stale_views(files, tmp_path):
    out = tmp_path / "plan"
    assert _plan(files, out, "--max-views", "3") == 0
    assert len(list((out / "images").glob("view_*.png"))) == 3
    assert _plan(files, out, "--max-views", "2") == 0
    assert sorted(p.name for p in (out / "images").iterdir()) == ["view_00.png", "view_01.png"]
    assert len(json.loads((out / "poses.json").read_text())["poses"]) == 2


def test_stale_products_go_only_after_success(tmp_path):
    from activehof.io import atomic_write_bytes
    from activehof.outdir import claimed_output

    out = tmp_path / "imp"
    out.mkdir()
    for i in range(4):
        (out / f"rgb_{i:03d}.png").write_text("old")
    (out / "notes.txt").write_text("the user's")
    with pytest.raises(RuntimeError), claimed_output(out, "import", ("rgb_*.png",)):
        raise RuntimeError("the import failed")
    assert len(list(out.glob("rgb_*.png"))) == 4  # a failed rerun removes nothing
    with claimed_output(out, "import", ("rgb_*.png",)):
        for i in range(2):
            atomic_write_bytes(out / f"rgb_{i:03d}.png", b"new")
    assert sorted(p.name for p in out.glob("rgb_*.png")) == ["rgb_000.png", "rgb_001.png"]
    assert (out / "notes.txt").exists()
    with pytest.raises(ValueError, match="holds the output of `activehof import`"), \
            claimed_output(out, "plan"):
        pass


def test_a_folder_no_command_wrote_is_never_swept(tmp_path):
    """A user's own folder (no marker) keeps files that merely match a product glob."""
    from activehof.outdir import claimed_output

    desktop = tmp_path / "Desktop"
    desktop.mkdir()
    (desktop / "episode.html").write_text("the user's page")
    with claimed_output(desktop, "plan", ("episode.html",)):
        pass
    assert (desktop / "episode.html").read_text() == "the user's page"


def test_a_run_refused_by_the_lock_leaves_the_holders_lock(tmp_path):
    from activehof.io import LockedError
    from activehof.outdir import MARKER, claimed_output

    out = tmp_path / "new"
    with claimed_output(out, "plan"):
        with pytest.raises(LockedError), claimed_output(out, "plan"):
            pass
        assert (out / ".lock").exists() and (out / MARKER).exists()


def test_a_failed_first_run_leaves_no_folder(tmp_path):
    from activehof.outdir import claimed_output

    with pytest.raises(RuntimeError), claimed_output(tmp_path / "new", "plan"):
        raise RuntimeError
    assert not (tmp_path / "new").exists()


HOLD = ("import sys, time\nfrom activehof.outdir import claimed_output\n"
        "with claimed_output(sys.argv[1], sys.argv[2]):\n    print('held', flush=True)\n"
        "    time.sleep(60)\n")


def test_a_second_command_into_a_held_folder_is_refused_naming_the_holder(files, tmp_path,
                                                                          capsys):
    """A real second process holds the folder (as a running `train` or `plan` would)."""
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out), "train"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        rc = main(["train", "--data", str(files["data"]), "--out", str(out), "--config", "tiny",
                   "--steps", "1", "--no-progress"])
        err = capsys.readouterr().err
        assert rc == 2 and f"is being written by process {holder.pid} (activehof train)" in err
        assert not (out / "config.json").exists()
        assert _plan(files, out) == 2  # a plan too, while the train holds it
    finally:
        holder.kill()
        holder.wait()
    # The kernel dropped the dead holder's lock: the folder is taken over, not stuck.
    from activehof.outdir import claimed_output

    with claimed_output(out, "train"):
        pass


def test_an_experiment_folder_of_another_experiment_keeps_its_results(files):
    before = (files["root"] / "exp-coverage" / "results.json").read_bytes()
    assert main(["experiment", "stopping", "--quick", "--out",
                 str(files["root"] / "exp-coverage")]) == 2
    assert (files["root"] / "exp-coverage" / "results.json").read_bytes() == before


def test_rerun_without_its_sdk_is_refused_before_the_episode(files, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    out = files["root"] / "p9"
    assert _plan(files, out, "--rerun", str(files["root"] / "x.rrd")) == 2
    assert "--rerun needs the Rerun SDK" in capsys.readouterr().err
    assert not out.exists()


def test_a_resumed_run_keeps_its_files_when_refused(files, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(files["run"], run)
    config_before = (run / "config.json").read_bytes()
    for kwargs in ({"seed": 5}, {"preset": "fast"}, {"data": files["root"] / "ds2"}):
        data = kwargs.pop("data", files["data"])
        with pytest.raises(ValueError, match="cannot change a resumed run"):
            train(data, run, resume=True, progress=False, **kwargs)
    assert (run / "config.json").read_bytes() == config_before


def test_shipped_model_names_win_over_a_folder_of_that_name(files, tmp_path, monkeypatch):
    import shutil

    from activehof.model.predictor import WEIGHTS_DIR, resolve_weights, shipped_models

    name = shipped_models()[0]
    shutil.copytree(files["run"], tmp_path / name)
    monkeypatch.chdir(tmp_path)
    assert resolve_weights(name) == WEIGHTS_DIR / f"{name}.safetensors"
    assert resolve_weights(f"./{name}") == Path(name) / "model.safetensors"
    assert resolve_weights(Path(name)) == Path(name) / "model.safetensors"


def test_weights_too_large_for_memory_are_refused_before_the_network_is_built(files,
                                                                              monkeypatch):
    import activehof.memory as memory
    from activehof.model.checkpoint import load_weights

    monkeypatch.setattr(memory, "available_bytes", lambda: 10_000)
    with pytest.raises(memory.InsufficientMemoryError, match=r"model.safetensors \(its model "
                       r"config\) needs about .* of memory, but 9.8 KiB is available"):
        load_weights(files["run"] / "model.safetensors")


def test_a_data_build_rerun_with_another_count_names_the_count(tmp_path, capsys):
    from activehof.data.sources import split_indices

    assert list(split_indices(10, 0.2, 0)[:5]) != list(split_indices(5, 0.2, 0))  # splits move
    out = tmp_path / "ds"
    argv = ["data", "build", "--classes", "box", "--views", "4", "--size", "16",
            "--supersample", "1", "--points", "50", "--workers", "1", "--out", str(out)]
    assert main([*argv, "--count", "5"]) == 0
    capsys.readouterr()
    manifest = (out / "manifest.json").read_bytes()
    assert main([*argv, "--count", "10"]) == 2
    err = capsys.readouterr().err
    assert "holds 5 'box' objects but this build asks for 10" in err
    assert "Repeat the original --count (5)" in err
    assert (out / "manifest.json").read_bytes() == manifest
    assert len(list((out / "objects").iterdir())) == 5  # nothing built before the check


def test_nan_and_negative_geometry_is_refused():
    from activehof.geometry.camera import Intrinsics as K
    from activehof.geometry.viewspace import ViewSpace, fit_radius

    with pytest.raises(ValueError, match="fx must be a finite positive focal length"):
        K(32, 32, float("nan"), 30.0, 16.0, 16.0)
    with pytest.raises(ValueError, match="fy must be a finite positive"):
        K(32, 32, 30.0, 0.0, 16.0, 16.0)
    with pytest.raises(ValueError, match="cx must be a finite principal point"):
        K(32, 32, 30.0, 30.0, float("inf"), 16.0)
    with pytest.raises(ValueError, match="ViewSpace center must be 3 finite coordinates"):
        ViewSpace((0.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="fit_radius needs a finite positive bounding radius"):
        fit_radius(-0.1, K.square(32))


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_fit_radius_is_positive_and_linear_or_refused(r):
    from activehof.geometry.viewspace import fit_radius

    k = Intrinsics.square(64)
    try:
        d = fit_radius(r, k)
    except ValueError:
        assert not (np.isfinite(r) and r > 0)
        return
    assert d > r > 0 and d == pytest.approx(r * fit_radius(1.0, k), rel=1e-12)


def test_a_nan_captured_pose_is_named_not_reported_as_a_radius():
    from activehof.captures.replay import CapturedViews, replay_scene

    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    poses[:, 2, 3] = 0.5
    poses[1, 0, 3] = np.nan
    grid = np.stack(np.meshgrid(*[np.linspace(-0.02, 0.02, 5)] * 3), -1).reshape(-1, 3)
    views = CapturedViews(np.zeros((3, 16, 16, 3), np.uint8), np.zeros((3, 16, 16), bool),
                          poses, Intrinsics.square(16), grid + [0, 0, 0.02], 0.01)
    with pytest.raises(ValueError, match=r"camera_to_world of view\(s\) \[1\] is not finite"):
        replay_scene(views, rendered_depth=False)
