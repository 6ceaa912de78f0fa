"""Importing posed captures: format round trips, alignment, upright views, masks, visual hull."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image
from scipy.spatial.transform import Rotation

from activehof.capture.camera_sim import SimulatedCamera
from activehof.captures import CaptureError, RawCapture, import_capture, read_capture
from activehof.captures.frame import optical_axes_centre, roll_to_upright, roll_view
from activehof.cli import main
from activehof.geometry.camera import Intrinsics, invert_rigid, look_at

W, H = 48, 36
K = Intrinsics(W, H, 50.0, 51.0, 23.5, 18.25)
TARGET = np.array([0.2, -0.1, 0.05])


def scene_poses(up=(0.0, 1.0, 0.0), n=10, seed=0) -> np.ndarray:
    """OpenCV camera_to_world poses on a hemisphere about ``up`` looking at TARGET."""
    rng = np.random.default_rng(seed)
    up = np.asarray(up, float)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[(d @ up) < 0.2] *= -1
    d = d + 0.4 * up
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return look_at(TARGET + 0.5 * d, TARGET, up=np.array([0.3, 0.2, 1.0]))  # arbitrary roll


def write_images(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(folder / name)


def rotation_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """COLMAP's (w, x, y, z)."""
    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return w, x, y, z


def write_transforms(root: Path, poses: np.ndarray) -> Path:
    names = [f"f{i}.png" for i in range(len(poses))]
    write_images(root / "images", names)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    frames = [{"file_path": f"images/{n}", "transform_matrix": (p @ flip).tolist()}
              for n, p in zip(names, poses, strict=True)]
    data = {"fl_x": K.fx, "fl_y": K.fy, "cx": K.cx, "cy": K.cy, "w": W, "h": H, "frames": frames}
    (root / "transforms.json").write_text(json.dumps(data))
    return root


def write_colmap(root: Path, poses: np.ndarray) -> Path:
    names = [f"c{i}.png" for i in range(len(poses))]
    write_images(root / "images", names)
    model = root / "sparse" / "0"
    model.mkdir(parents=True)
    (model / "cameras.txt").write_text(f"# camera list\n1 PINHOLE {W} {H} {K.fx} {K.fy} {K.cx} "
                                       f"{K.cy}\n")
    lines = ["# image list"]
    for i, (name, pose) in enumerate(zip(names, poses, strict=True)):
        w2c = invert_rigid(pose)
        q = rotation_to_quaternion(w2c[:3, :3])
        lines += [f"{i + 1} {' '.join(repr(float(v)) for v in q)} "
                  f"{' '.join(repr(float(v)) for v in w2c[:3, 3])} 1 {name}", "1.0 2.0 -1"]
    (model / "images.txt").write_text("\n".join(lines) + "\n")
    return model


def write_bop(root: Path, poses: np.ndarray) -> Path:
    write_images(root / "rgb", [f"{i:06d}.png" for i in range(len(poses))])
    cams = {}
    for i, pose in enumerate(poses):
        w2c = invert_rigid(pose)
        cams[str(i)] = {"cam_K": K.matrix.ravel().tolist(),
                        "cam_R_w2c": w2c[:3, :3].ravel().tolist(),
                        "cam_t_w2c": (w2c[:3, 3] * 1000).tolist(), "depth_scale": 1.0}
    (root / "scene_camera.json").write_text(json.dumps(cams))
    return root


def write_middlebury(root: Path, poses: np.ndarray, images: list[np.ndarray] | None = None,
                     k: Intrinsics = K) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    lines = [str(len(poses))]
    for i, pose in enumerate(poses):
        name = f"m{i:04d}.png"
        image = np.zeros((k.height, k.width, 3), np.uint8) if images is None else images[i]
        Image.fromarray(image).save(root / name)
        w2c = invert_rigid(pose)
        values = [*k.matrix.ravel(), *w2c[:3, :3].ravel(), *w2c[:3, 3]]
        lines.append(name + " " + " ".join(repr(float(v)) for v in values))
    (root / "scene_par.txt").write_text("\n".join(lines) + "\n")
    return root


WRITERS = {"transforms": write_transforms, "colmap": write_colmap, "bop": write_bop,
           "middlebury": write_middlebury}


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_formats_round_trip_the_camera_to_world_poses(tmp_path, fmt):
    poses = scene_poses()
    raw = read_capture(WRITERS[fmt](tmp_path / fmt, poses), fmt)
    got = raw.camera_to_world.copy()
    got[:, :3, 3] *= raw.unit_m  # BOP stores millimetres
    np.testing.assert_allclose(got, poses, atol=1e-6)
    assert all(k == K for k in raw.intrinsics) and len(raw.images) == len(poses)


def test_the_optical_axes_meet_at_the_target():
    centre, rms = optical_axes_centre(scene_poses())
    np.testing.assert_allclose(centre, TARGET, atol=1e-9)
    assert rms < 1e-9


@settings(max_examples=20, deadline=None)
@given(st.floats(-np.pi, np.pi), st.integers(0, 100))
def test_rolling_a_view_upright_keeps_every_projection(angle, seed):
    """The rolled view sees each point where the rolled image shows what the old one showed."""
    pose = scene_poses(up=(0, 0, 1), n=1, seed=seed)[0]
    k = Intrinsics(64, 64, 60.0, 60.0, 32.0, 32.0)
    image = np.zeros((64, 64, 3), np.uint8)
    image[20:30, 36:50] = 255  # a bright patch
    rolled, mask, new_pose = roll_view(image, image[..., 0] > 0, pose, k, angle)
    np.testing.assert_allclose(new_pose[:3, 2], pose[:3, 2], atol=1e-12)  # same optical axis
    # The patch's centre, back-projected through the old camera, lands on the rolled patch.
    ray_old = np.array([(43 - k.cx) / k.fx, (25 - k.cy) / k.fy, 1.0])
    world = pose[:3, :3] @ ray_old
    ray_new = new_pose[:3, :3].T @ world
    u, v = k.fx * ray_new[0] / ray_new[2] + k.cx, k.fy * ray_new[1] / ray_new[2] + k.cy
    if 2 <= u < 62 and 2 <= v < 62:
        assert rolled[int(v), int(u)].max() > 200 and mask[int(v), int(u)]
    assert abs(roll_to_upright(new_pose)) < 1e-6 or abs(angle - roll_to_upright(pose)) > 1e-6


def render_y_up_scene(root: Path, n: int = 24) -> tuple[Path, trimesh.Trimesh]:
    """A box rendered by the simulated camera in a y-up world, written as Middlebury files."""
    mesh = trimesh.creation.box((0.10, 0.06, 0.08))  # y is up: 0.06 tall
    mesh.apply_translation(TARGET - [0, TARGET[1] - (-0.1 + 0.03), 0])  # rests on y = -0.1
    k = Intrinsics(96, 72, 110.0, 110.0, 48.0, 36.0)
    camera = SimulatedCamera(mesh, k)
    rng = np.random.default_rng(3)
    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.05, 1.2, n)
    d = np.stack([np.cos(el) * np.cos(az), np.sin(el), np.cos(el) * np.sin(az)], 1)
    centre = mesh.bounds.mean(0)
    poses = look_at(centre + 0.5 * d, centre, up=np.array([0.0, 1.0, 0.0]))
    poses[::3] = poses[::3] @ np.diag([-1.0, -1.0, 1.0, 1.0])  # every third view upside down
    images = [camera.capture(p).rgb for p in poses]
    return write_middlebury(root, poses, images, k), mesh


def test_import_puts_a_y_up_capture_upright_on_z0_and_carves_its_hull(tmp_path, capsys):
    src, mesh = render_y_up_scene(tmp_path / "src")
    out = tmp_path / "out"
    # Estimated from the hemisphere of cameras, up is close to the source's +y ...
    estimated = import_capture(src, "middlebury", tmp_path / "est", hull_resolution=16,
                               progress=False)
    assert np.degrees(np.arccos(estimated["up_in_source"][1])) < 15
    # ... and given, exact: the box (0.10 x 0.08, 0.06 tall) stands on z = 0. The rendered
    # masks are exact, so any one view may carve (--carve-fraction 0).
    assert main(["import", str(src), "--format", "middlebury", "--out", str(out), "--up", "+y",
                 "--hull-resolution", "48", "--carve-fraction", "0", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    voxel = summary["hull"]["voxel_m"]
    extent = np.array(summary["hull"]["extent_m"])
    # No camera is below the horizon and 24 views carve coarsely, so silhouettes bound the
    # base loosely from below: a visual hull is never smaller than the object, here taller.
    assert 0.06 - voxel <= extent[2] <= 0.08
    assert sorted(extent[:2]) == pytest.approx([0.08, 0.10], abs=2 * voxel)
    assert summary["mask_hull_iou"]["mean"] > 0.7
    views = np.load(out / "views.npz")
    poses = views["camera_to_world"]
    assert np.all(poses[:, 2, 1] < 1e-6)  # every view upright: image rows point down
    assert np.all(poses[:, 2, 3] > 0)  # cameras above the resting plane
    hull = trimesh.load(out / "hull.ply").vertices
    assert hull[:, 2].min() == pytest.approx(voxel / 2, abs=1e-6)
    assert np.abs(hull[:, :2].mean(0)).max() < 2 * voxel
    for name in ("contact-sheet.png", "poses.png", "capture.json", "rgb_000.png",
                 "mask_000.png"):
        assert (out / name).is_file(), name
    assert sum(abs(r) > 90 for r in summary["roll_to_upright_deg"]) >= 8  # the upside-down ones


def test_bad_captures_get_clear_errors(tmp_path):
    poses = scene_poses()
    src = write_middlebury(tmp_path / "a", poses)
    (src / "m0003.png").unlink()
    with pytest.raises(CaptureError, match="m0003.png is missing"):
        read_capture(src, "middlebury")
    bad = poses.copy()
    bad[2, :3, :3] *= 1.5
    with pytest.raises(CaptureError, match="not a rotation"):
        read_capture(write_transforms(tmp_path / "b", bad), "transforms")
    nan = poses.copy()
    nan[1, 0, 3] = np.nan
    with pytest.raises(CaptureError, match="NaN"):
        read_capture(write_colmap(tmp_path / "c", nan), "colmap")
    scattered = poses.copy()
    rng = np.random.default_rng(1)
    scattered[:, :3, 3] += rng.normal(scale=2.0, size=(len(poses), 3))
    with pytest.raises(CaptureError, match="common point"):
        import_capture(write_bop(tmp_path / "d", scattered), "bop", tmp_path / "out",
                       progress=False)
    with pytest.raises(CaptureError, match="unknown capture format"):
        read_capture(src, "nerf")
    with pytest.raises(CaptureError, match="not found"):
        read_capture(tmp_path / "nowhere", "bop")


@pytest.fixture(scope="module")
def imported(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("replay")
    src, _ = render_y_up_scene(root / "src")
    import_capture(src, "middlebury", root / "cap", up="+y", hull_resolution=32,
                   progress=False)
    return root / "cap"


@pytest.mark.parametrize("planner", ["oracle", "random", "active-hof", "active-hof-depth"])
def test_replay_chooses_among_the_captured_views(imported, tmp_path, capsys, planner):
    out = tmp_path / planner
    assert main(["replay", str(imported), "--planner", planner, "--coverage", "0.8",
                 "--stop", "true", "--max-views", "8", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    captured = np.load(imported / "views.npz")["camera_to_world"]
    chosen = np.array(json.loads((out / "poses.json").read_text())["poses"][0]
                      ["camera_to_world"])
    assert np.abs(captured - chosen[None]).reshape(len(captured), -1).max(1).min() < 1e-9
    assert result["candidates"] == len(captured) == 24
    assert result["views"] <= 8 and (result["stopped_by"] == "cap"
                                     or result["coverage_true"][-1] >= 0.8)
    assert set(result["views_to"]) == {"70%", "80%", "90%"}
    assert (result["depth"] is not None) == (planner == "active-hof-depth")
    # real masks: replay carves only where more than a fifth of the images agree (plan: any
    # one); the RGB-only planner's reconstruction is fitted to them, the depth planner's not
    assert result["carve_fraction"] == (0.2 if planner == "active-hof-depth" else 0.0)
    assert result["reconstruction_fitted"] == (planner == "active-hof")
    assert (out / "episode.html").is_file()
    recon = result["reconstruction_vs_hull"]
    if planner.startswith("active-hof"):  # learned planners reconstruct from the real frames
        assert recon == json.loads((out / "reconstruction.json").read_text())
        assert recon["frames"] == result["views"] and 0 <= recon["iou"] <= 1
        assert 0 <= recon["fscore"] <= 1 and recon["chamfer_l1"] > 0
        assert (out / "reconstruction.png").stat().st_size > 1000
    else:
        assert recon is None and not (out / "reconstruction.json").exists()


def test_the_replay_sensor_returns_the_frame_of_exactly_a_captured_pose(imported):
    from activehof.captures.replay import CapturedViews, CapturedViewsSensor

    views = CapturedViews.load(imported)
    sensor = CapturedViewsSensor(views)
    for i in (0, 7, len(views.camera_to_world) - 1):
        obs = sensor.capture(views.camera_to_world[i].copy())
        assert sensor.index_of(views.camera_to_world[i]) == i
        np.testing.assert_array_equal(obs.rgb, views.rgb[i])
        np.testing.assert_array_equal(obs.camera_to_world, views.camera_to_world[i])
    near = views.camera_to_world[3].copy()
    near[0, 3] += 1e-3
    with pytest.raises(ValueError, match="only return captured views"):
        sensor.capture(near)


def test_replay_refuses_a_folder_that_is_not_an_import(tmp_path, capsys):
    assert main(["replay", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "not an imported capture" in capsys.readouterr().err


def test_a_mask_that_misses_part_of_the_object_in_one_view_carves_only_without_tolerance():
    from activehof.captures.hull import visual_hull
    from activehof.geometry.voxels import VoxelGrid

    box = trimesh.creation.box((0.06, 0.06, 0.08))
    box.apply_translation([0, 0, 0.04])
    k = Intrinsics(64, 64, 80.0, 80.0, 32.0, 32.0)
    camera = SimulatedCamera(box, k)
    rng = np.random.default_rng(0)
    az, el = rng.uniform(0, 2 * np.pi, 20), rng.uniform(0.2, 1.2, 20)
    eyes = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1) * 0.4
    poses = look_at(eyes + [0, 0, 0.04], np.array([0.0, 0.0, 0.04]))
    masks = [camera.capture(p).mask for p in poses]
    masks[0] = masks[0].copy()
    masks[0][:32] = False  # one shadowed view: its mask loses the top half of the object
    grid = VoxelGrid.cube(np.array([0.0, 0.0, 0.04]), 0.12, 24)
    heights = {}
    for fraction in (0.0, 0.1):
        hull = visual_hull(masks, [k] * 20, poses, grid, carve_fraction=fraction)
        heights[fraction] = hull[:, 2].max() - hull[:, 2].min()
    assert heights[0.1] >= 0.08 - grid.voxel_size  # one wrong view among 20 does not carve
    assert heights[0.0] < heights[0.1] - 2 * grid.voxel_size  # any one view does


def _read_toy(path: Path) -> RawCapture:
    """A toy format: one JSON file of image names, intrinsics and OpenCV camera_to_world."""
    doc = json.loads(path.read_text())
    return RawCapture([path.parent / n for n in doc["images"]],
                      [Intrinsics(*k) for k in doc["intrinsics"]], np.array(doc["poses"]))


def test_a_registered_toy_format_imports_through_the_cli(tmp_path, capsys, monkeypatch):
    from activehof.captures.formats import FORMATS, FormatSpec, format_table

    src, _ = render_y_up_scene(tmp_path / "src", n=12)
    raw = read_capture(src, "middlebury")
    toy = src / "capture.toy.json"
    toy.write_text(json.dumps({
        "images": [p.name for p in raw.images],
        "intrinsics": [[k.width, k.height, k.fx, k.fy, k.cx, k.cy] for k in raw.intrinsics],
        "poses": raw.camera_to_world.tolist()}))
    monkeypatch.setitem(FORMATS, "toy", FormatSpec("toy", "a toy JSON file", "OpenCV",
                                                   _read_toy))
    assert "| `toy` | a toy JSON file | OpenCV |" in format_table()
    common = ["--up", "+y", "--hull-resolution", "16", "--json"]
    assert main(["import", str(toy), "--format", "toy", "--out", str(tmp_path / "t"),
                 *common]) == 0
    assert main(["import", str(src), "--format", "middlebury", "--out", str(tmp_path / "m"),
                 *common]) == 0
    summaries = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert summaries[0]["format"] == "toy" and summaries[0]["views"] == 12
    with np.load(tmp_path / "t" / "views.npz") as t, np.load(tmp_path / "m" / "views.npz") as m:
        np.testing.assert_allclose(t["camera_to_world"], m["camera_to_world"], atol=1e-12)
        assert (t["mask"] == m["mask"]).all()
    monkeypatch.delitem(FORMATS, "toy")
    assert main(["import", str(toy), "--format", "toy", "--out", str(tmp_path / "x")]) == 2


def test_the_docs_format_table_is_the_registry():
    from activehof.captures.formats import format_table

    docs = Path(__file__).resolve().parents[1] / "docs" / "captures.md"
    assert format_table() in docs.read_text(), (
        "docs/captures.md's format table differs from the registry; paste "
        "activehof.captures.formats.format_table() there")
