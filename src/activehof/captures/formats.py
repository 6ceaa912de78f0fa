"""Readers of posed-capture formats, each into one :class:`RawCapture` (OpenCV camera axes).

Supported: nerfstudio / instant-ngp ``transforms.json`` (OpenGL camera axes: x right, y up,
z backwards), COLMAP's text model (``cameras.txt`` + ``images.txt``: world-to-camera
quaternion and translation), BOP scenes (``scene_camera.json``: K and world-to-camera
``cam_R_w2c``/``cam_t_w2c`` in millimetres, images in ``rgb/``) and Middlebury multi-view
``*_par.txt`` (``name K R t`` per line, projection ``K [R | t]``). Poses come back as
``camera_to_world`` in the file's own world frame and units; :mod:`activehof.captures.frame`
moves them into the project's conventions.

:data:`FORMATS` maps each format's name (``activehof import --format``) to its
:class:`FormatSpec`: its reader and the docs' words on it. A new format is one reader function
and one :func:`register_format` call (docs/architecture.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from activehof.geometry.camera import Intrinsics, invert_rigid
from activehof.registries import Registry
from activehof.schema import Node, text_rows, tokens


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


OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Right-multiplying a camera_to_world flips the camera's y and z axes (OpenGL <-> OpenCV)."""


def read_transforms(path: str | Path) -> RawCapture:
    """nerfstudio / instant-ngp ``transforms.json`` (a file, or the folder holding it).

    Intrinsics from ``fl_x``/``fl_y``/``cx``/``cy``/``w``/``h`` (per frame or global), or from
    ``camera_angle_x`` (instant-ngp) and the image size. Image names must stay inside the
    file's folder.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "transforms.json"
    doc = Node.load_json(path, CaptureError)
    doc.mapping()
    images, intr, poses = [], [], []
    for frame in doc.field("frames").items():
        frame.mapping()
        file = frame.field("file_path").relative_path(path.parent)
        if not file.suffix and not file.exists():
            file = next(iter(file.parent.glob(file.name + ".*")), file)
        matrix = frame.field("transform_matrix").matrix((4, 4))
        images.append(file)
        intr.append(_transforms_intrinsics(doc, frame, file))
        poses.append(matrix @ OPENGL_TO_OPENCV)
    return RawCapture(images, intr, np.stack(poses))


def _transforms_intrinsics(doc: Node, frame: Node, image: Path) -> Intrinsics:
    def get(name: str) -> Node | None:  # a frame's own value first, then the file's
        return frame.field(name) if frame.has(name) else doc.field(name) if doc.has(name) \
            else None

    w, h = get("w"), get("h")
    if w is None or h is None:
        width, height = _image_size(image)
    else:
        width, height = w.integer(minimum=1), h.integer(minimum=1)
    fl_x, fl_y, angle = get("fl_x"), get("fl_y"), get("camera_angle_x")
    if fl_x is not None:
        fx = fl_x.number(positive=True)
        fy = fx if fl_y is None else fl_y.number(positive=True)
    elif angle is not None:
        radians = angle.number(positive=True)
        if radians >= math.pi:
            angle.fail(f"is {radians:g}, not a field of view in radians (0 < angle < pi)")
        fx = fy = 0.5 * width / math.tan(0.5 * radians)
    else:
        raise CaptureError(f"{doc.file} gives no focal length (fl_x or camera_angle_x)")
    cx, cy = get("cx"), get("cy")
    return Intrinsics(width, height, fx, fy, width / 2 if cx is None else cx.number(),
                      height / 2 if cy is None else cy.number())


def quaternion_to_rotation(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    """Quaternion in COLMAP's (w, x, y, z) order -> 3x3 rotation (normalised first)."""
    q = np.array([qx, qy, qz, qw], dtype=np.float64)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise CaptureError(f"quaternion (w, x, y, z) = {(qw, qx, qy, qz)} is not a rotation")
    return Rotation.from_quat(q).as_matrix()


COLMAP_PARAMS = {"SIMPLE_PINHOLE": ("f", "cx", "cy"), "SIMPLE_RADIAL": ("f", "cx", "cy"),
                 "RADIAL": ("f", "cx", "cy"), "PINHOLE": ("fx", "fy", "cx", "cy"),
                 "OPENCV": ("fx", "fy", "cx", "cy"), "FULL_OPENCV": ("fx", "fy", "cx", "cy")}
"""The leading parameters of each supported COLMAP camera model (distortion is ignored)."""


def read_colmap(folder: str | Path, images_dir: str | Path | None = None) -> RawCapture:
    """COLMAP's text model: ``cameras.txt`` (PINHOLE, SIMPLE_PINHOLE, or the radial models,
    whose distortion is ignored) and ``images.txt`` (every other line: the 2D points).

    Images are looked up in ``images_dir`` (default: ``images/`` beside or above the model);
    their names must stay inside it.
    """
    folder = Path(folder)
    cameras = {}
    for row in text_rows(folder / "cameras.txt", CaptureError):
        cam_id, model, w, h = (n.value for n in tokens(row, 0, ("CAMERA_ID", "MODEL", "WIDTH",
                                                                "HEIGHT")))
        if model not in COLMAP_PARAMS:
            raise CaptureError(f"{folder / 'cameras.txt'}: camera model {model} is not supported "
                               "(use PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL or OPENCV)")
        params = {name: node.number() for name, node in
                  zip(COLMAP_PARAMS[model], tokens(row, 4, COLMAP_PARAMS[model]), strict=True)}
        width, height = (n.integer(minimum=1) for n in tokens(row, 2, ("WIDTH", "HEIGHT")))
        fx, fy = params.get("fx", params.get("f", 0.0)), params.get("fy", params.get("f", 0.0))
        if fx <= 0 or fy <= 0:
            row.fail(f"has the focal length {fx:g}, {fy:g}; it must be positive")
        cameras[cam_id] = Intrinsics(width, height, fx, fy, params["cx"], params["cy"])
    if images_dir is None:
        candidates = [folder / "images", folder.parent / "images", folder.parent.parent / "images"]
        images_dir = next((c for c in candidates if c.is_dir()), folder / "images")
    images, intr, poses = [], [], []
    for row in _colmap_image_rows(folder / "images.txt"):
        qw, qx, qy, qz, tx, ty, tz = (n.number() for n in tokens(
            row, 1, ("QW", "QX", "QY", "QZ", "TX", "TY", "TZ")))
        cam_id = tokens(row, 8, ("CAMERA_ID", "NAME"))[0].value
        name = Node(" ".join(row.value[9:]), row.file, f"{row.where} (NAME)", CaptureError)
        if cam_id not in cameras:
            raise CaptureError(f"{folder / 'images.txt'}: image {name.value} names camera "
                               f"{cam_id}, which cameras.txt does not define")
        w2c = rigid(quaternion_to_rotation(qw, qx, qy, qz), [tx, ty, tz])
        images.append(name.relative_path(images_dir))
        intr.append(cameras[cam_id])
        poses.append(invert_rigid(w2c))
    if not images:
        raise CaptureError(f"{folder / 'images.txt'} lists no images")
    return RawCapture(images, intr, np.stack(poses))


def _colmap_image_rows(path: Path) -> list[Node]:
    """The image lines of COLMAP's ``images.txt``: each image has two lines, its pose and its
    2D points (X Y POINT3D_ID triples, possibly none); a file whose every second line is not
    such a points line is read as image lines only (hand-written files without points)."""
    rows = text_rows(path, CaptureError, keep_blank=True)
    while rows and not rows[-1].value:
        rows.pop()
    points = rows[1::2]
    if all(len(r.value) % 3 == 0 and all(_is_number(t) for t in r.value) for r in points):
        return [r for r in rows[0::2] if r.value]
    return [r for r in rows if r.value]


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
    doc = Node.load_json(scene / "scene_camera.json", CaptureError)
    entries = [(Node(key, doc.file, f"image id {key!r}", CaptureError).integer(minimum=0), entry)
               for key, entry in doc.entries("image {}")]
    if not entries:
        doc.fail("lists no images")
    images, intr, poses = [], [], []
    for key, entry in sorted(entries, key=lambda e: e[0]):
        if not (entry.has("cam_R_w2c") and entry.has("cam_t_w2c")):
            entry.fail("lacks cam_R_w2c or cam_t_w2c (a BOP scene for import and replay needs "
                       "the world-to-camera poses)")
        cam_k = entry.field("cam_K")
        k = cam_k.matrix((3, 3))
        r = entry.field("cam_R_w2c").matrix((3, 3))
        t = entry.field("cam_t_w2c").matrix((3,))
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            cam_k.fail(f"has the focal length {k[0, 0]:g}, {k[1, 1]:g}; it must be positive")
        file = next((scene / "rgb" / f"{key:06d}{ext}" for ext in (".png", ".jpg")
                     if (scene / "rgb" / f"{key:06d}{ext}").exists()),
                    scene / "rgb" / f"{key:06d}.png")
        w, h = _image_size(file)
        images.append(file)
        intr.append(Intrinsics(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2]))
        poses.append(invert_rigid(rigid(r, t)))
    return RawCapture(images, intr, np.stack(poses), unit_m=0.001)


def _image_size(file: Path) -> tuple[int, int]:
    if not file.is_file():
        raise CaptureError(f"{file} is missing; the poses name images that are not there")
    from PIL import Image

    try:
        with Image.open(file) as im:
            return im.size
    except OSError as exc:  # PIL's UnidentifiedImageError too: not an I/O failure to the user
        raise CaptureError(f"{file} is not a readable image ({exc})") from None


MIDDLEBURY_FIELDS = tuple(f"k{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)) + tuple(
    f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)) + ("t1", "t2", "t3")


def read_middlebury(path: str | Path) -> RawCapture:
    """Middlebury multi-view ``*_par.txt`` (a file, or the folder holding one): a count line,
    then ``name k11..k33 r11..r33 t1 t2 t3`` per image; projection ``K [R | t]``. Image names
    must stay inside the file's folder."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*_par.txt"))
        if not found:
            raise CaptureError(f"no *_par.txt in {path}")
        path = found[0]
    rows = text_rows(path, CaptureError)
    if rows and len(rows[0].value) == 1:
        rows = rows[1:]
    images, intr, poses = [], [], []
    for row in rows:
        if len(row.value) != 22:
            row.fail(f"has {len(row.value)} fields, expected 22 (name, K, R, t)")
        values = np.array([n.number() for n in tokens(row, 1, MIDDLEBURY_FIELDS)])
        k, r, t = values[:9].reshape(3, 3), values[9:18].reshape(3, 3), values[18:]
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            row.fail(f"has the focal length k11 = {k[0, 0]:g}, k22 = {k[1, 1]:g}; it must be "
                     "positive")
        file = Node(row.value[0], row.file, f"{row.where} (name)", CaptureError).relative_path(
            path.parent)
        w, h = _image_size(file)
        images.append(file)
        intr.append(Intrinsics(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2]))
        poses.append(invert_rigid(rigid(r, t)))
    if not images:
        raise CaptureError(f"{path} lists no images")
    return RawCapture(images, intr, np.stack(poses))


@dataclass(frozen=True)
class FormatSpec:
    """One capture format: its name, how it is read, and the docs' words on it."""

    name: str
    """``activehof import --format NAME``."""
    reads: str
    """What it reads (docs/captures.md's format table, Markdown)."""
    axes: str
    """Its camera axes and units, and how they become the project's."""
    read: Callable[[Path], RawCapture] | None
    """The reader: the capture's file or folder -> a :class:`RawCapture`. None for a format
    with an import of its own (:attr:`topics`)."""
    topics: bool = False
    """A ROS bag: imported by :func:`activehof.captures.rosbag.import_rosbag`, which needs
    the bag's topics and frames (``activehof import``'s bag options)."""


FORMATS: Registry[FormatSpec] = Registry("capture format", CaptureError)
"""Name -> spec, in the order of docs/captures.md's table."""


def register_format(spec: FormatSpec) -> FormatSpec:
    """Add ``spec`` to :data:`FORMATS` (a name is registered once)."""
    return FORMATS.add(spec.name, spec)


def format_spec(fmt: str) -> FormatSpec:
    """The spec of ``fmt``; a :class:`CaptureError` lists the registered formats."""
    return FORMATS.spec(fmt)


def format_table() -> str:
    """docs/captures.md's table of the formats (Markdown), from :data:`FORMATS`."""
    rows = [f"| `{s.name}` | {s.reads} | {s.axes} |" for s in FORMATS.values()]
    return "\n".join(["| `--format` | what it reads | camera axes and units |",
                      "|---|---|---|", *rows]) + "\n"


def read_capture(source: str | Path, fmt: str) -> RawCapture:
    """Read a capture of format ``fmt`` (a name of :data:`FORMATS`)."""
    spec = format_spec(fmt)
    if spec.read is None:
        raise CaptureError(f"a ROS bag needs its topics: import it with activehof.captures."
                           f"rosbag.import_rosbag (activehof import BAG --format {fmt})")
    if not Path(source).exists():
        raise CaptureError(f"capture not found: {source}")
    return spec.read(Path(source))


register_format(FormatSpec(
    "transforms", "nerfstudio / instant-ngp `transforms.json` (file or folder): "
    "`transform_matrix` per frame; `fl_x`, `fl_y`, `cx`, `cy`, `w`, `h` (per frame or global) "
    "or `camera_angle_x`", "OpenGL (x right, y up, z backwards): flipped to OpenCV",
    read_transforms))
register_format(FormatSpec(
    "colmap", "COLMAP's text model folder (`cameras.txt`, `images.txt`; PINHOLE, SIMPLE_PINHOLE, "
    "SIMPLE_RADIAL, RADIAL, OPENCV — distortion is ignored); images in `images/` beside or "
    "above it", "world-to-camera quaternion (w, x, y, z) + translation, inverted", read_colmap))
register_format(FormatSpec(
    "bop", "a BOP scene folder: `scene_camera.json` (`cam_K`, `cam_R_w2c`, `cam_t_w2c`) and "
    "`rgb/NNNNNN.png`", "millimetres, scaled to metres", read_bop))
register_format(FormatSpec(
    "middlebury", "Middlebury multi-view `*_par.txt` (`name K R t` per line, projection "
    "`K [R | t]`)", "OpenCV", read_middlebury))
register_format(FormatSpec(
    "rosbag", "a ROS 1 `.bag` or a ROS 2 bag folder (sqlite3 `.db3` or `.mcap`): images, "
    "CameraInfo and tf ([below](#ros-bags))",
    "ROS optical frame = OpenCV; the base frame's +z is up", None, topics=True))
