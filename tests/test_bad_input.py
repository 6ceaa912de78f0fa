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
    return {"root": root, "mesh": mesh, "data": data, "run": run, "nan": root / "nan.safetensors",
            "file": root / "a-file", "folder": root / "a-folder", "broken": broken}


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
