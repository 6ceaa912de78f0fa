"""The assembled procedural classes (fruit, tool, toy) and the primitives they are built from:
each class makes the shape it exists for (a curved banana, a drill's overhanging housing, an
animal standing on legs), every object is one connected watertight piece, and the ellipsoid,
tube, rotation and face-count helpers agree with their closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from activehof.objects.procedural import generate, sdf
from activehof.objects.procedural.fruit import TYPES as FRUIT_TYPES
from activehof.objects.procedural.tool import TYPES as TOOL_TYPES
from activehof.objects.procedural.toy import TYPES as TOY_TYPES

KINDS = [("fruit", k) for k in FRUIT_TYPES] + [("tool", k) for k in TOOL_TYPES] + [
    ("toy", k) for k in TOY_TYPES]


def _hits_down(mesh: trimesh.Trimesh, x: float, y: float) -> np.ndarray:
    """Heights where a vertical ray at (x, y) crosses the surface, lowest first."""
    locations, _, _ = mesh.ray.intersects_location([[x, y, 1.0]], [[0.0, 0.0, -1.0]])
    return np.sort(locations[:, 2])


@pytest.fixture(scope="module")
def objects() -> dict[tuple[str, str], trimesh.Trimesh]:
    return {(name, kind): generate(name, 3, type=kind) for name, kind in KINDS}


@pytest.mark.parametrize(("name", "kind"), KINDS)
def test_every_type_is_one_watertight_piece_on_the_table(objects, name, kind):
    mesh = objects[name, kind]
    assert mesh.metadata["type"] == kind
    assert mesh.is_watertight and mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 1  # the parts really join
    assert mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-9)
    assert 5_000 <= len(mesh.faces) <= 32_000


def _bow(mesh: trimesh.Trimesh) -> float:
    """How far the middle of a long object sits off the line through its two ends, as a
    share of its length (0 for a straight tube)."""
    v = np.asarray(mesh.vertices)
    along = v[:, np.argmax(mesh.extents)]
    lo, length = along.min(), np.ptp(along)

    def centre(a: float, b: float) -> np.ndarray:
        return v[(along >= lo + a * length) & (along <= lo + b * length)].mean(axis=0)

    start, end, middle = centre(0.1, 0.2), centre(0.8, 0.9), centre(0.45, 0.55)
    axis = (end - start) / np.linalg.norm(end - start)
    off = middle - start
    return float(np.linalg.norm(off - (off @ axis) * axis) / length)


def test_a_banana_is_long_thin_and_curved():
    for seed in range(4):
        banana = generate("fruit", seed, type="banana")
        assert banana.extents.max() > 3 * np.sort(banana.extents)[1]
        assert _bow(banana) > 0.03
    straight = sdf.mesh_from_sdf(lambda x, y, z: sdf.capsule(x, y, z, (-0.1, 0, 0.02),
                                                             (0.1, 0, 0.02), 0.02),
                                 (-0.13, -0.03, -0.01), (0.13, 0.03, 0.05), 0.003)
    assert _bow(straight) < 0.005


def test_a_drill_housing_overhangs_its_grip_and_a_spray_head_its_neck(objects):
    drill = objects["tool", "drill"]
    front = drill.bounds[1][0] - 0.25 * drill.extents[0]  # under the housing, before the chuck
    hits = _hits_down(drill, front, 0.0)
    assert len(hits) >= 2 and hits[0] > 0.5 * drill.extents[2]  # nothing below: an overhang
    spray = objects["tool", "spray"]
    nozzle = spray.bounds[1][0] - 0.05 * spray.extents[0]
    hits = _hits_down(spray, nozzle, 0.0)
    assert len(hits) >= 2 and hits[0] > 0.45 * spray.extents[2]


def test_a_hammer_lies_long_and_flat(objects):
    hammer = objects["tool", "hammer"]
    x, y, z = hammer.extents
    assert x > 2 * y > 2 * z


def test_an_animal_stands_on_legs_and_a_duck_holds_its_head_up(objects):
    animal = objects["toy", "animal"]
    belly = _hits_down(animal, 0.0, 0.0)
    assert len(belly) >= 2 and belly[0] > 0.15 * animal.extents[2]  # air under the belly
    duck = objects["toy", "duck"]
    v = np.asarray(duck.vertices)
    assert v[np.argmax(v[:, 2]), 0] > 0.0  # the highest point is the head, at the front


def test_the_wide_variety_reaches_further():
    for name in ("fruit", "tool", "toy"):
        key = "length" if name == "fruit" else "size"
        standard = [generate(name, s).metadata[key] for s in range(8)]
        wide = [generate(name, s, variety="wide").metadata[key] for s in range(8)]
        assert max(wide) > max(standard) or min(wide) < min(standard)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.02, 0.2), min_size=3, max_size=3),
       st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_the_ellipsoid_bound_has_the_closed_form_sign_and_is_zero_on_the_surface(radii, p):
    radii = np.asarray(radii)
    point = np.asarray(p) * 0.3
    inside = np.sum((point / radii) ** 2) < 1.0
    value = sdf.ellipsoid(point[0], point[1], point[2], (0, 0, 0), radii)
    assert (value < 0) == inside or abs(np.sum((point / radii) ** 2) - 1.0) < 1e-9
    direction = np.asarray(p) + [1e-3, 0, 0]
    on = radii * direction / np.linalg.norm(direction)
    assert abs(sdf.ellipsoid(on[0], on[1], on[2], (0, 0, 0), radii)) < 1e-9
    sphere = sdf.ellipsoid(point[0], point[1], point[2], (0, 0, 0), np.full(3, radii[0]))
    assert sphere == pytest.approx(np.linalg.norm(point) - radii[0], abs=1e-12)


def test_tube_rotation_and_face_count_helpers():
    p = np.array([[0.0, 0.3, 0.0], [0.0, 1.5, 0.0], [0.0, 2.2, 0.0]])
    line = np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0]], float)
    d = sdf.tube(p[:, 0], p[:, 1], p[:, 2], line, np.array([0.2, 0.2, 0.1]))
    assert np.allclose(d, [-0.2, -0.15, 0.1])  # a capsule, then a cone to the 0.1 end
    with pytest.raises(ValueError, match="at least two"):
        sdf.tube(p[:, 0], p[:, 1], p[:, 2], line[:1], np.array([0.2]))
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +x to +y

    def ball(x, y, z):
        return np.sqrt((x - 1.0) ** 2 + y * y + z * z) - 0.5

    turned = sdf.rotated(ball, quarter)
    assert turned(0.0, 1.0, 0.0) == pytest.approx(-0.5)  # the centre went to +y
    mesh, voxel = sdf.mesh_of_faces(ball, (-3, -3, -3), (3, 3, 3), faces=8000)
    assert mesh.is_watertight and 6000 <= len(mesh.faces) <= 10000
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.125, rel=0.02)
    assert voxel < 6 / 64  # finer than the coarse pass over the loose box
