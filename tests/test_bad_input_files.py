"""Bad input files, reader by reader: captures (transforms.json, COLMAP, BOP, Middlebury), an
imported capture read by ``replay``, a dataset manifest, a training run's config.json and
meshes. One table of damaged files, each ending with exit code 2 and one line that names the
file and the field, no traceback and nothing written; then fuzz tests that feed malformed files
to every capture reader and to replay's loader (issue 32)."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from test_captures import (
    render_y_up_scene,
    scene_poses,
    write_bop,
    write_colmap,
    write_middlebury,
    write_transforms,
)

from activehof.captures import CaptureError, import_capture, read_capture
from activehof.captures.replay import CapturedViews
from activehof.cli import main
from activehof.geometry.camera import invert_rigid
from activehof.io import atomic_savez
from activehof.schema import Node

OUTSIDE = "../../outside/x.png"


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> dict[str, Path]:
    """Valid inputs that each case copies and damages."""
    root = tmp_path_factory.mktemp("files")
    poses = scene_poses()
    rendered, _ = render_y_up_scene(root / "rendered")
    out = {"transforms": write_transforms(root / "transforms", poses),
           "colmap": write_colmap(root / "colmap", poses).parent.parent,
           "bop": write_bop(root / "bop", poses),
           "middlebury": write_middlebury(root / "middlebury", poses),
           "rendered": rendered}
    import_capture(rendered, "middlebury", root / "imported", up="+y", hull_resolution=16,
                   progress=False)
    out["imported"] = root / "imported"
    out["run"] = root / "run"
    out["run"].mkdir()
    (out["run"] / "state.json").write_text('{"step": 1}')
    (out["run"] / "config.json").write_text('{"train": {}, "data": "ds"}')
    out["dataset"] = root / "ds"
    out["dataset"].mkdir()
    (out["dataset"] / "manifest.json").write_text(json.dumps(
        {"format": "activehof-dataset", "version": 1, "config": {}, "objects": []}))
    return out


def _json(path: Path, edit: Callable[[object], object]) -> None:
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))


def _lines(path: Path, edit: Callable[[list[str]], list[str]]) -> None:
    path.write_text("\n".join(edit(path.read_text().splitlines())) + "\n")


def _frame0(key: str, value: object) -> Callable[[dict], dict]:
    def edit(d: dict) -> dict:
        d["frames"][0][key] = value
        return d
    return edit


def _set(key: str, value: object) -> Callable[[dict], dict]:
    return lambda d: {**d, key: value}


def _image_line(edit: Callable[[list[str]], list[str]]) -> Callable[[list[str]], list[str]]:
    """Edit the tokens of the first image line of COLMAP's images.txt (line 2)."""
    return lambda lines: [lines[0], " ".join(edit(lines[1].split())), *lines[2:]]


def _bop0(key: str, value: object) -> Callable[[dict], dict]:
    def edit(d: dict) -> dict:
        d["0"][key] = value
        return d
    return edit


def _npz(path: Path, edit: Callable[[dict], dict]) -> None:
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    atomic_savez(path, **edit(arrays))


def _half_focal(lines: list[str]) -> list[str]:
    out = [lines[0]]
    for i, line in enumerate(lines[1:]):
        t = line.split()
        if i % 2 == 0:  # every other view's camera: twice the focal length
            t[1], t[5] = repr(2 * float(t[1])), repr(2 * float(t[5]))
        out.append(" ".join(t))
    return out


def _half_size_images(folder: Path) -> None:
    for f in folder.glob("*.png"):
        with Image.open(f) as im:
            im.resize((im.width // 2, im.height // 2)).save(f)


def _as_bop_in_metres(folder: Path) -> None:
    """The rendered Middlebury scene rewritten as a BOP scene whose translations are metres."""
    raw = read_capture(folder, "middlebury")
    (folder / "rgb").mkdir()
    cams = {}
    for i, (image, k, pose) in enumerate(zip(raw.images, raw.intrinsics, raw.camera_to_world,
                                             strict=True)):
        shutil.copy(image, folder / "rgb" / f"{i:06d}.png")
        w2c = invert_rigid(pose)
        cams[str(i)] = {"cam_K": k.matrix.ravel().tolist(),
                        "cam_R_w2c": w2c[:3, :3].ravel().tolist(),
                        "cam_t_w2c": w2c[:3, 3].tolist()}  # metres, where BOP has mm
    (folder / "scene_camera.json").write_text(json.dumps(cams))


def _white_masks(folder: Path) -> None:
    (folder / "masks").mkdir()
    for f in folder.glob("*.png"):
        with Image.open(f) as im:
            Image.fromarray(np.full((im.height, im.width), 255, np.uint8)).save(
                folder / "masks" / f.name)


IMPORT = "import {model} --format {fmt} --out {out} --hull-resolution 16 --json"
SHOW = "data show {src} --out {out}/show.png"
REPLAY = "replay {src} --planner random --out {out} --json"

# (base input, file to damage (relative), the damage, argv, phrase of the one-line message)
CASES = [
    # 1. security: file names that leave their folder
    ("transforms", "transforms.json", lambda p: _json(p, _frame0("file_path", OUTSIDE)),
     IMPORT, "outside"),
    ("colmap", "sparse/0/images.txt", lambda p: _lines(p, _image_line(
        lambda t: [*t[:9], OUTSIDE])), IMPORT, "outside"),
    ("middlebury", "scene_par.txt", lambda p: _lines(p, lambda ls: [
        ls[0], OUTSIDE + " " + ls[1].split(" ", 1)[1], *ls[2:]]), IMPORT, "outside"),
    ("transforms", "transforms.json", lambda p: _json(p, _frame0("file_path", "/etc/x.png")),
     IMPORT, "absolute path"),
    ("dataset", "manifest.json", lambda p: _json(p, _set("objects", [
        {"id": "../../outside-object", "class": "box", "split": "test"}])),
     "eval recon --data {src}", "not a plain name"),
    # 2. files of the wrong structure
    ("dataset", "manifest.json", lambda p: _json(p, lambda d: {
        k: v for k, v in d.items() if k != "objects"}), SHOW,
     "lacks the field 'objects'"),
    ("dataset", "manifest.json", lambda p: p.write_text("[1, 2]"), SHOW,
     "must be a JSON object, not a list"),
    ("dataset", "manifest.json", lambda p: _json(p, _set("objects", [
        {"id": "a", "class": "box"}])), SHOW,
     "objects[0] lacks the field 'split'"),
    ("run", "config.json", lambda p: None, "train --data {dataset} --out {src} --resume",
     "lacks the field 'model'"),
    ("transforms", "transforms.json", lambda p: _json(p, _set("frames", "f0.png")), IMPORT,
     "frames must be a list, not the string"),
    ("transforms", "transforms.json", lambda p: _json(p, _set("frames", [1, 2])), IMPORT,
     "frames[0] must be a JSON object, not the number 1"),
    ("transforms", "transforms.json", lambda p: p.write_text("[1, 2]"), IMPORT,
     "must be a JSON object, not a list"),
    ("transforms", "transforms.json", lambda p: _json(p, lambda d: {
        **{k: v for k, v in d.items() if k != "fl_x"}, "camera_angle_x": 0}), IMPORT,
     "camera_angle_x must be positive, got 0"),
    ("colmap", "sparse/0/cameras.txt", lambda p: p.write_text("1 SIMPLE_PINHOLE 48 36\n"),
     IMPORT, "has 4 fields, 7 expected"),
    ("bop", "scene_camera.json", lambda p: _json(p, _set("0", [1, 2, 3])), IMPORT,
     "image 0 must be a JSON object, not a list"),
    ("bop", "scene_camera.json", lambda p: _json(p, _bop0("cam_R_w2c", "identity")), IMPORT,
     "image 0.cam_R_w2c must be a 3x3 array of numbers, not the string 'identity'"),
    ("bop", "scene_camera.json", lambda p: _json(p, _set("first", {})), IMPORT,
     "image id 'first' must be a number"),
    ("imported", "views.npz", lambda p: p.write_bytes(p.read_bytes()[:500]), REPLAY,
     "views.npz is damaged (not an .npz archive"),
    ("imported", "views.npz", lambda p: _npz(p, lambda a: {
        k: v for k, v in a.items() if k != "mask"}), REPLAY, "lacks the array 'mask'"),
    ("imported", "capture.json", lambda p: _json(p, lambda d: {
        k: v for k, v in d.items() if k != "hull"}), REPLAY, "lacks the field 'hull'"),
    ("imported", "views.npz", lambda p: _npz(p, lambda a: {**a, "mask": a["mask"][:-1]}),
     REPLAY, "mask has the shape"),
    ("imported", "views.npz", lambda p: _npz(p, lambda a: {k: v[:0] for k, v in a.items()}),
     REPLAY, "holds no views"),
    # 3. what used to be Python internals
    ("transforms", "transforms.json", lambda p: _json(p, _set("fl_x", 0)), IMPORT,
     "fl_x must be positive, got 0"),
    ("middlebury", "scene_par.txt", lambda p: _lines(p, lambda ls: [
        ls[0], ls[1].split()[0] + " 0 " + ls[1].split(" ", 2)[2], *ls[2:]]), IMPORT,
     "line 2 has the focal length k11 = 0"),
    ("transforms", "transforms.json", lambda p: _json(p, _frame0(
        "transform_matrix", [["a", 0, 0, 0]] * 4)), IMPORT,
     "frames[0].transform_matrix must be a 4x4 array of numbers, not the string 'a'"),
    ("bop", "scene_camera.json", lambda p: _json(p, _bop0("cam_K", [1, 0, 0, 1])), IMPORT,
     "image 0.cam_K must be a 3x3 array of numbers, got 4 numbers"),
    ("imported", "hull.ply", lambda p: p.write_bytes(b"not a ply at all"), REPLAY,
     "hull.ply is not a readable point cloud"),
    ("transforms", "transforms.json", lambda p: _json(p, _set("w", -48)), IMPORT,
     "w must be at least 1, got -48"),
    ("middlebury", "scene_par.txt", lambda p: _lines(p, lambda ls: [
        ls[0], ls[1].rsplit(" ", 1)[0] + " a", *ls[2:]]), IMPORT,
     "line 2 (t3) must be a number, not the string 'a'"),
    ("colmap", "sparse/0/cameras.txt", lambda p: p.write_text("1 PINHOLE 48 36 a 50 24 18\n"),
     IMPORT, "line 1 (fx) must be a number"),
    ("colmap", "sparse/0/images.txt", lambda p: _lines(p, _image_line(
        lambda t: [t[0], "nan", *t[2:]])), IMPORT, "line 2 (QW) must be a finite number"),
    ("transforms", "images/f0.png", lambda p: p.write_bytes(b"\x89PNG garbage"), IMPORT,
     "is not a readable image"),
    # 4. misleading messages
    ("imported", "views.npz", lambda p: p.write_bytes(np.random.default_rng(0).bytes(4000)),
     REPLAY, "views.npz is damaged (not an .npz archive"),
    ("imported", "views.npz", lambda p: _npz(p, lambda a: {
        **a, "mask": np.array([{"x": 1}], dtype=object)}), REPLAY,
     "holds pickled (object) arrays, which activehof never loads"),
    # 5. implausible captures
    ("rendered", "scene_par.txt", lambda p: None, IMPORT + " --threshold -1",
     "the mask threshold (--threshold) must be a brightness in [0, 255), got -1"),
    ("rendered", "scene_par.txt", lambda p: _lines(p, lambda ls: ["2", *ls[1:3]]), IMPORT,
     "only 2 view(s): a visual hull needs at least 4 views"),
    ("rendered", "scene_par.txt", lambda p: _lines(p, _half_focal), IMPORT,
     "match the hull with an IoU below 0.5"),
    ("rendered", "scene_par.txt", lambda p: _half_size_images(p.parent), IMPORT,
     "the intrinsics are for another image size"),
    ("rendered", "scene_par.txt", lambda p: _as_bop_in_metres(p.parent),
     IMPORT.replace("{fmt}", "bop"), "mm across (a tabletop object is 5 mm to 3 m)"),
    ("rendered", "scene_par.txt", lambda p: _white_masks(p.parent),
     IMPORT + " --masks {src}/masks", "the masks cover 100.0% of the images"),
    ("imported", "hull.ply", lambda p: p.write_bytes(
        __import__("trimesh").PointCloud([[0.0, 0, 0]]).export(file_type="ply")), REPLAY,
     "hull.ply holds 1 point(s) but capture.json records a hull of"),
    ("imported", "capture.json", lambda p: (_json(p, lambda d: {
        **d, "hull": {**d["hull"], "voxels": 1}}), p.with_name("hull.ply").write_bytes(
        __import__("trimesh").PointCloud([[0.0, 0, 0]]).export(file_type="ply"))), REPLAY,
     "too small to be a ground truth"),
]
FORMAT_OF = {"transforms": "transforms", "colmap": "colmap", "bop": "bop",
             "middlebury": "middlebury", "rendered": "middlebury"}


@pytest.mark.parametrize(("kind", "target", "damage", "argv", "phrase"), CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[4][:40]}" for c in CASES])
def test_a_bad_file_gets_one_clear_line(base, tmp_path, capsys, kind, target, damage, argv,
                                        phrase):
    src = tmp_path / kind
    shutil.copytree(base[kind], src)
    damage(src / target)
    out = tmp_path / "out"
    model = src / "sparse" / "0" if kind == "colmap" else src  # COLMAP: the model folder
    args = argv.format(src=src, model=model, fmt=FORMAT_OF.get(kind, ""), out=out,
                       dataset=base["dataset"]).split()
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert phrase in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "allow_pickle" not in err and "charset_normalizer" not in err
    assert not out.exists() or not any(out.iterdir()), "something was written"


def test_an_implausible_capture_is_imported_with_the_override_and_a_warning(base, tmp_path,
                                                                            capsys):
    src = tmp_path / "two"
    shutil.copytree(base["rendered"], src)
    _lines(src / "scene_par.txt", lambda ls: ["3", *ls[1:4]])
    out = tmp_path / "out"
    assert main(["import", str(src), "--format", "middlebury", "--out", str(out),
                 "--hull-resolution", "16", "--accept-implausible", "--json"]) == 0
    captured = capsys.readouterr()
    assert "activehof import: warning: only 3 view(s)" in captured.err
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["views"] == 3 and summary["warnings"][0].startswith("only 3 view(s)")
    assert json.loads((out / "capture.json").read_text())["warnings"] == summary["warnings"]


def test_replay_caps_max_views_at_the_captured_count(base, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["replay", str(base["imported"]), "--planner", "random", "--max-views", "500",
                 "--coverage", "0.5", "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    views = len(np.load(base["imported"] / "views.npz")["camera_to_world"])
    assert f"--max-views 500 is more than the {views} captured views" in captured.err
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["max_views"] == views and summary["views"] <= views


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".off"])
def test_binary_garbage_as_a_mesh_names_the_file(tmp_path, capsys, suffix):
    mesh = tmp_path / f"garbage{suffix}"
    mesh.write_bytes(np.random.default_rng(1).bytes(3000))
    assert main(["capture", str(mesh), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert str(mesh) in err and "Traceback" not in err and "charset_normalizer" not in err
    assert len(err.strip().splitlines()) == 1


# --- fuzz: every capture reader and replay's loader ------------------------------------------

JSON = st.recursive(st.none() | st.booleans() | st.integers(-5, 5) | st.floats()
                    | st.text(max_size=6),
                    lambda inner: st.lists(inner, max_size=4)
                    | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=12)
FIELDS = st.sampled_from(["frames", "file_path", "transform_matrix", "fl_x", "fl_y", "w", "h",
                          "cx", "camera_angle_x", "0", "1", "cam_K", "cam_R_w2c", "cam_t_w2c"])
TOKENS = st.sampled_from(["1", "0", "-1", "48", "36", "nan", "1e308", "a", "PINHOLE",
                          "SIMPLE_PINHOLE", "OPENCV", "f0.png", "../x.png", "c0.png", "#", ""])


def _mutate_json(value: object, path: list[str], new: object) -> object:
    """``value`` with the field at ``path`` (dict keys / list positions) set to ``new``."""
    if not path:
        return new
    head, rest = path[0], path[1:]
    if isinstance(value, dict):
        return {**value, head: _mutate_json(value.get(head), rest, new)}
    if isinstance(value, list) and value:
        i = hash(head) % len(value)
        return [*value[:i], _mutate_json(value[i], rest, new), *value[i + 1:]]
    return new


def _copy_once(source: Path, target: Path) -> Path:
    """``target``, a copy of ``source`` made at the first example (the cases edit only text)."""
    if not target.exists():
        shutil.copytree(source, target)
    return target


def _assert_clean(read: Callable[[], object]) -> None:
    try:
        read()
    except CaptureError as exc:
        assert "\n" not in str(exc) and str(exc), exc


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["transforms", "bop"]), st.lists(FIELDS, min_size=1, max_size=3), JSON)
def test_json_capture_readers_give_a_capture_or_one_clear_error(base, tmp_path, fmt, path,
                                                                new):
    name = "transforms.json" if fmt == "transforms" else "scene_camera.json"
    src = _copy_once(base[fmt], tmp_path / f"fuzz-{fmt}")
    original = (base[fmt] / name).read_text()
    (src / name).write_text(json.dumps(_mutate_json(json.loads(original), path, new)))
    _assert_clean(lambda: read_capture(src, fmt))


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["cameras", "images", "middlebury"]), st.integers(0, 6),
       st.lists(TOKENS, max_size=24))
def test_text_capture_readers_give_a_capture_or_one_clear_error(base, tmp_path, which, line,
                                                                tokens):
    fmt = "middlebury" if which == "middlebury" else "colmap"
    src = _copy_once(base[fmt], tmp_path / f"fuzz-{which}")
    name = {"cameras": "sparse/0/cameras.txt", "images": "sparse/0/images.txt",
            "middlebury": "scene_par.txt"}[which]
    lines = (base[fmt] / name).read_text().splitlines()
    lines[line % len(lines)] = " ".join(tokens)
    (src / name).write_text("\n".join(lines) + "\n")
    source = src / "sparse" / "0" if fmt == "colmap" else src
    _assert_clean(lambda: read_capture(source, fmt))


ARRAY_NAMES = st.sampled_from(["rgb", "mask", "camera_to_world", "intrinsics"])


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["drop", "shape", "dtype", "nan", "bytes", "json", "hull"]), ARRAY_NAMES,
       st.integers(0, 3), st.binary(max_size=300), JSON)
def test_replays_loader_gives_a_capture_or_one_clear_error(base, tmp_path, how, name, n, data,
                                                           doc):
    src = tmp_path / "fuzz-replay"
    if src.exists():
        shutil.rmtree(src)
    shutil.copytree(base["imported"], src)
    if how == "bytes":
        (src / "views.npz").write_bytes(data)
    elif how == "json":
        (src / "capture.json").write_text(json.dumps(doc))
    elif how == "hull":
        (src / "hull.ply").write_bytes(b"ply\nformat ascii 1.0\n" + data)
    else:
        def edit(a: dict) -> dict:
            v = a[name]
            if how == "drop":
                return {k: x for k, x in a.items() if k != name}
            if how == "shape":
                return {**a, name: v.reshape(-1)[: v.size - n] if n else v[None]}
            if how == "dtype":
                return {**a, name: v.astype([np.float32, np.int8, np.bool_, np.uint8][n])}
            w = v.astype(np.float64)
            w.reshape(-1)[n % max(1, w.size)] = np.nan
            return {**a, name: w}
        _npz(src / "views.npz", edit)
    _assert_clean(lambda: CapturedViews.load(src))


def test_colmap_points_lines_of_any_length_or_none_are_told_from_image_lines(base, tmp_path):
    """COLMAP writes two lines per image, the second its 2D points (X Y POINT3D_ID triples):
    a long points line (whose second token is a number, as an image line's is) and an empty
    one are skipped, and the poses are the file's."""
    src = tmp_path / "colmap"
    shutil.copytree(base["colmap"], src)
    images = src / "sparse" / "0" / "images.txt"
    lines = images.read_text().splitlines()
    lines[2] = " ".join(["12.5 30.25 -1"] * 40)  # 40 points, the first image's line 2
    lines[4] = ""  # the second image has no points
    images.write_text("\n".join(lines) + "\n")
    raw = read_capture(src / "sparse" / "0", "colmap")
    np.testing.assert_allclose(raw.camera_to_world, scene_poses(), atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(["a", "..", ".", "b.png", "", "/", "\\", "~"]), min_size=1,
                max_size=6).map("/".join))
def test_a_file_name_from_a_file_never_leaves_its_folder(name):
    folder = Path("/data/capture")
    try:
        path = Node(name, folder / "transforms.json", "frames[0].file_path",
                    CaptureError).relative_path(folder)
    except CaptureError as exc:
        assert "frames[0].file_path" in str(exc)
        return
    assert Path(os.path.normpath(path)).is_relative_to(folder)
