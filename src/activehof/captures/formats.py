"""Readers of posed-capture formats, each into one :class:`RawCapture` (OpenCV camera axes).

Supported: nerfstudio / instant-ngp ``transforms.json`` (OpenGL camera axes: x right, y up,
z backwards), COLMAP's text model (``cameras.txt`` + ``images.txt``: world-to-camera
quaternion and translation), BOP scenes (``scene_camera.json``: K and world-to-camera
``cam_R_w2c``/``cam_t_w2c`` in millimetres, images in ``rgb/``) and Middlebury multi-view
``*_par.txt`` (``name K R t`` per line, projection ``K [R | t]``). Poses come back as
``camera_to_world`` in the file's own world frame and units; :mod:`activehof.captures.frame`
moves them into the project's conventions.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from activehof.geometry.camera import Intrinsics

FORMATS = ("transforms", "colmap", "bop", "middlebury")


class CaptureError(ValueError):
    """A capture that cannot be imported; the message names the file and the problem."""


@dataclass
class RawCapture:
    """Images with their cameras, as the file gives them (OpenCV camera axes)."""

    images: list[Path]
    """Image files, one per view."""
    intrinsics: list[Intrinsics]
    """The camera of each view."""
    camera_to_world: np.ndarray
    """(V, 4, 4) poses in the file's world frame, OpenCV camera axes."""
    unit_m: float = 1.0
    """Metres per unit of the file's world frame."""

    def __post_init__(self) -> None:
        n = len(self.images)
        if n == 0:
            raise CaptureError("the capture has no images")
        if len(self.intrinsics) != n or self.camera_to_world.shape != (n, 4, 4):
            raise CaptureError(f"{n} images but {len(self.intrinsics)} cameras and "
                               f"{len(self.camera_to_world)} poses")
        missing = [p for p in self.images if not p.is_file()]
        if missing:
            raise CaptureError(f"{len(missing)} image(s) of the capture are missing, e.g. "
                               f"{missing[0]}; the poses name images that are not there")
        for i, pose in enumerate(self.camera_to_world):
            check_pose(pose, f"pose of {self.images[i].name}")


def check_pose(pose: np.ndarray, what: str) -> None:
    """Raise :class:`CaptureError` unless ``pose`` is a finite rigid 4x4 transform."""
    if not np.all(np.isfinite(pose)):
        raise CaptureError(f"the {what} has NaN or inf entries")
    rot = pose[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0:
        raise CaptureError(f"the {what} is not a rotation (R^T R != I or det < 0): check the "
                           "format (--format) and the file")
    if not np.allclose(pose[3], [0, 0, 0, 1]):
        raise CaptureError(f"the {what} does not end in the row 0 0 0 1")


def rigid(rotation: np.ndarray, translation: ArrayLike) -> np.ndarray:
    """4x4 from a 3x3 rotation and a translation."""
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation, translation
    return out


def invert(pose: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    r, t = pose[:3, :3], pose[:3, 3]
    return rigid(r.T, -r.T @ t)


OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Right-multiplying a camera_to_world flips the camera's y and z axes (OpenGL <-> OpenCV)."""


def _load_json(path: Path) -> dict:
    if not path.is_file():
        raise CaptureError(f"{path} not found")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CaptureError(f"{path} is not valid JSON ({exc})") from None


def read_transforms(path: str | Path) -> RawCapture:
    """nerfstudio / instant-ngp ``transforms.json`` (a file, or the folder holding it).

    Intrinsics from ``fl_x``/``fl_y``/``cx``/``cy``/``w``/``h`` (per frame or global), or from
    ``camera_angle_x`` (instant-ngp) and the image size.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "transforms.json"
    data = _load_json(path)
    frames = data.get("frames")
    if not frames:
        raise CaptureError(f"{path} has no frames")
    images, intr, poses = [], [], []
    for i, frame in enumerate(frames):
        merged = {**data, **frame}
        try:
            file = path.parent / frame["file_path"]
            matrix = np.asarray(frame["transform_matrix"], dtype=np.float64)
        except (KeyError, TypeError) as exc:
            raise CaptureError(f"{path} frame {i} lacks {exc}") from None
        if not file.suffix and not file.exists():
            file = next(iter(file.parent.glob(file.name + ".*")), file)
        if matrix.shape != (4, 4):
            raise CaptureError(f"{path} frame {i}: transform_matrix is not 4x4")
        images.append(file)
        intr.append(_transforms_intrinsics(merged, file, path))
        poses.append(matrix @ OPENGL_TO_OPENCV)
    return RawCapture(images, intr, np.stack(poses))


def _transforms_intrinsics(d: dict, image: Path, path: Path) -> Intrinsics:
    w, h = d.get("w"), d.get("h")
    if w is None or h is None:
        if not image.is_file():
            raise CaptureError(f"{image} (named in {path}) is missing")
        from PIL import Image

        with Image.open(image) as im:
            w, h = im.size
    if "fl_x" in d:
        fx = float(d["fl_x"])
        fy = float(d.get("fl_y", fx))
    elif "camera_angle_x" in d:
        fx = fy = 0.5 * w / math.tan(0.5 * float(d["camera_angle_x"]))
    else:
        raise CaptureError(f"{path} gives no focal length (fl_x or camera_angle_x)")
    return Intrinsics(int(w), int(h), fx, fy, float(d.get("cx", w / 2)), float(d.get("cy", h / 2)))


def _data_lines(path: Path) -> list[list[str]]:
    if not path.is_file():
        raise CaptureError(f"{path} not found")
    return [line.split() for line in path.read_text().splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


def quaternion_to_rotation(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    """Quaternion in COLMAP's (w, x, y, z) order -> 3x3 rotation (normalised first)."""
    q = np.array([qx, qy, qz, qw], dtype=np.float64)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise CaptureError(f"quaternion (w, x, y, z) = {(qw, qx, qy, qz)} is not a rotation")
    return Rotation.from_quat(q).as_matrix()


def read_colmap(folder: str | Path, images_dir: str | Path | None = None) -> RawCapture:
    """COLMAP's text model: ``cameras.txt`` (PINHOLE, SIMPLE_PINHOLE, or the radial models,
    whose distortion is ignored) and ``images.txt`` (every other line: the 2D points).

    Images are looked up in ``images_dir`` (default: ``images/`` beside or above the model).
    """
    folder = Path(folder)
    cameras = {}
    for row in _data_lines(folder / "cameras.txt"):
        cam_id, model, w, h, *params = row
        p = [float(v) for v in params]
        if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
            fx = fy = p[0]
            cx, cy = p[1], p[2]
        elif model in ("PINHOLE", "OPENCV", "FULL_OPENCV"):
            fx, fy, cx, cy = p[:4]
        else:
            raise CaptureError(f"{folder / 'cameras.txt'}: camera model {model} is not supported "
                               "(use PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL or OPENCV)")
        cameras[cam_id] = Intrinsics(int(w), int(h), fx, fy, cx, cy)
    rows = _data_lines(folder / "images.txt")
    if images_dir is None:
        candidates = [folder / "images", folder.parent / "images", folder.parent.parent / "images"]
        images_dir = next((c for c in candidates if c.is_dir()), folder / "images")
    images, intr, poses = [], [], []
    for row in rows:
        if len(row) < 10 or not _is_number(row[1]):
            continue  # the 2D-point lines
        qw, qx, qy, qz, tx, ty, tz = (float(v) for v in row[1:8])
        if row[8] not in cameras:
            raise CaptureError(f"{folder / 'images.txt'}: image {row[9]} names camera {row[8]}, "
                               "which cameras.txt does not define")
        w2c = rigid(quaternion_to_rotation(qw, qx, qy, qz), [tx, ty, tz])
        images.append(Path(images_dir) / " ".join(row[9:]))
        intr.append(cameras[row[8]])
        poses.append(invert(w2c))
    if not images:
        raise CaptureError(f"{folder / 'images.txt'} lists no images")
    return RawCapture(images, intr, np.stack(poses))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_bop(scene: str | Path) -> RawCapture:
    """A BOP scene folder: ``scene_camera.json`` (``cam_K``, ``cam_R_w2c``, ``cam_t_w2c`` in
    mm) and ``rgb/NNNNNN.png`` (or ``.jpg``). Units: millimetres (``unit_m`` = 0.001)."""
    scene = Path(scene)
    data = _load_json(scene / "scene_camera.json")
    images, intr, poses = [], [], []
    for key in sorted(data, key=int):
        entry = data[key]
        try:
            k = np.asarray(entry["cam_K"], dtype=np.float64).reshape(3, 3)
            r = np.asarray(entry["cam_R_w2c"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(entry["cam_t_w2c"], dtype=np.float64).reshape(3)
        except KeyError as exc:
            raise CaptureError(f"{scene / 'scene_camera.json'} image {key} lacks {exc} (a BOP "
                               "scene for replay needs the world-to-camera poses)") from None
        file = next((scene / "rgb" / f"{int(key):06d}{ext}" for ext in (".png", ".jpg")
                     if (scene / "rgb" / f"{int(key):06d}{ext}").exists()),
                    scene / "rgb" / f"{int(key):06d}.png")
        w, h = _image_size(file)
        images.append(file)
        intr.append(Intrinsics(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2]))
        poses.append(invert(rigid(r, t)))
    return RawCapture(images, intr, np.stack(poses), unit_m=0.001)


def _image_size(file: Path) -> tuple[int, int]:
    if not file.is_file():
        raise CaptureError(f"{file} is missing; the poses name images that are not there")
    from PIL import Image

    with Image.open(file) as im:
        return im.size


def read_middlebury(path: str | Path) -> RawCapture:
    """Middlebury multi-view ``*_par.txt`` (a file, or the folder holding one): a count line,
    then ``name k11..k33 r11..r33 t1 t2 t3`` per image; projection ``K [R | t]``."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*_par.txt"))
        if not found:
            raise CaptureError(f"no *_par.txt in {path}")
        path = found[0]
    rows = _data_lines(path)
    if rows and len(rows[0]) == 1:
        rows = rows[1:]
    images, intr, poses = [], [], []
    for row in rows:
        if len(row) != 22:
            raise CaptureError(f"{path}: a line has {len(row)} fields, expected 22 (name, K, R, "
                               "t)")
        values = np.array([float(v) for v in row[1:]])
        k, r, t = values[:9].reshape(3, 3), values[9:18].reshape(3, 3), values[18:]
        file = path.parent / row[0]
        w, h = _image_size(file)
        images.append(file)
        intr.append(Intrinsics(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2]))
        poses.append(invert(rigid(r, t)))
    if not images:
        raise CaptureError(f"{path} lists no images")
    return RawCapture(images, intr, np.stack(poses))


READERS: dict[str, Callable[[str | Path], RawCapture]] = {
    "transforms": read_transforms, "colmap": read_colmap, "bop": read_bop,
    "middlebury": read_middlebury}


def read_capture(source: str | Path, fmt: str) -> RawCapture:
    """Read a capture of format ``fmt`` (one of :data:`FORMATS`)."""
    if fmt not in READERS:
        raise CaptureError(f"unknown capture format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if not Path(source).exists():
        raise CaptureError(f"capture not found: {source}")
    return READERS[fmt](source)
