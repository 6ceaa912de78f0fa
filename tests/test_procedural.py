"""Procedural object classes: determinism, placement, sizes, variety, errors, textures, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from activehof.objects import textures as tx
from activehof.objects.procedural import (
    CLASSES,
    VARIETIES,
    Choice,
    Range,
    class_params,
    generate,
    sdf,
)
from activehof.objects.procedural.shoe import TYPES as SHOE_TYPES
from activehof.viz.sheets import contact_sheet

# (smallest, largest) overall extent in metres that each class may take, per variety
EXTENTS = {"standard": {"shoe": (0.14, 0.34), "mug": (0.06, 0.16), "cup": (0.05, 0.23),
                        "bowl": (0.09, 0.27), "bottle": (0.09, 0.34), "box": (0.04, 0.31),
                        "fruit": (0.05, 0.26), "tool": (0.12, 0.32), "toy": (0.06, 0.19)},
           "wide": {"shoe": (0.14, 0.34), "mug": (0.05, 0.22), "cup": (0.05, 0.27),
                    "bowl": (0.07, 0.29), "bottle": (0.07, 0.37), "box": (0.04, 0.31),
                    "fruit": (0.04, 0.30), "tool": (0.10, 0.37), "toy": (0.05, 0.23)}}


def _ray_down(mesh: trimesh.Trimesh, x: float, y: float) -> np.ndarray:
    """Heights where a vertical ray at (x, y) crosses the surface, highest first."""
    locations, _, _ = mesh.ray.intersects_location([[x, y, 1.0]], [[0.0, 0.0, -1.0]])
    return np.sort(locations[:, 2])[::-1]


@pytest.fixture(scope="module")
def samples() -> dict[tuple[str, str], list[trimesh.Trimesh]]:
    return {(name, variety): [generate(name, seed, variety) for seed in (1, 2)]
            for name in CLASSES for variety in VARIETIES}


def test_registry_lists_the_issue_classes():
    assert {"shoe", "mug", "cup", "bowl", "bottle", "box"} <= set(CLASSES)
    for name in CLASSES:
        specs = class_params(name)
        assert specs and all(isinstance(s, Choice | Range) and s.help for s in specs.values())


@pytest.mark.parametrize("variety", VARIETIES)
@pytest.mark.parametrize("name", CLASSES)
def test_placement_watertight_colours_and_size(samples, name, variety):
    for mesh in samples[name, variety]:
        lo, hi = mesh.bounds
        assert mesh.is_watertight and mesh.volume > 0
        assert lo[2] == pytest.approx(0.0, abs=1e-9)
        assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)
        assert EXTENTS[variety][name][0] <= mesh.extents.max() <= EXTENTS[variety][name][1]
        assert 5_000 <= len(mesh.faces) <= 32_000
        colors = mesh.visual.vertex_colors
        assert colors.shape == (len(mesh.vertices), 4) and colors.dtype == np.uint8
        assert len(np.unique(colors[:, :3], axis=0)) > 10  # not one flat colour
        assert mesh.metadata["class"] == name and mesh.metadata["seed"] in (1, 2)
        assert mesh.metadata["variety"] == variety


@pytest.mark.parametrize("name", CLASSES)
def test_same_seed_same_mesh_other_seed_other_mesh(samples, name):
    again = generate(name, 1)
    first, second = samples[name, "standard"]
    assert np.array_equal(again.vertices, first.vertices)
    assert np.array_equal(again.faces, first.faces)
    assert np.array_equal(again.visual.vertex_colors, first.visual.vertex_colors)
    assert again.metadata == first.metadata
    assert first.vertices.shape != second.vertices.shape or not np.allclose(
        first.vertices, second.vertices)


@pytest.mark.parametrize("kind", SHOE_TYPES)
def test_every_shoe_type_reads_as_a_shoe(kind):
    shoe = generate("shoe", 7, type=kind, side="right")
    meta = shoe.metadata
    assert meta["type"] == kind and meta["side"] == "right" and shoe.is_watertight
    length, width, height = shoe.extents
    assert length > 2 * width  # points along x
    lo, _ = shoe.bounds
    # an opening: looking down into the heel region the first surface is the low insole, well
    # below the collar, and the toe end is closed (the vamp is the first surface there)
    x_heel = lo[0] + (0.22 if kind == "boot" else 0.12) * length
    insole = _ray_down(shoe, x_heel, 0.0)[0]
    assert insole < 0.6 * height
    toe = _ray_down(shoe, lo[0] + 0.8 * length, 0.0)
    assert len(toe) >= 4  # vamp outside, vamp inside, insole, sole bottom
    if kind == "boot":
        assert height > 0.12
    if kind == "heel":  # the heel seat is raised and there is air under the arch
        under_arch = _ray_down(shoe, lo[0] + 0.3 * length, 0.0)
        assert under_arch[-1] > 0.02
        assert meta["heel_height"] >= 0.04


def test_shoe_heel_styles_and_lengths():
    for style in ("stiletto", "block"):
        shoe = generate("shoe", 4, type="heel", heel_style=style)
        assert shoe.metadata["heel_style"] == style
    kinds = {generate("shoe", seed).metadata["type"] for seed in range(12)}
    assert len(kinds) >= 4  # the seed alone reaches many types


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(length=st.floats(0.15, 0.32), kind=st.sampled_from(SHOE_TYPES))
def test_shoe_length_is_honoured(length, kind):
    shoe = generate("shoe", 0, type=kind, length=length)
    assert shoe.extents[0] == pytest.approx(length, rel=0.04)


def test_left_shoe_mirrors_the_right():
    right = generate("shoe", 5, side="right")
    left = generate("shoe", 5, side="left")
    assert np.allclose(left.vertices, right.vertices * [1.0, -1.0, 1.0], atol=1e-9)
    assert np.array_equal(left.visual.vertex_colors, right.visual.vertex_colors)
    assert left.volume == pytest.approx(right.volume)  # faces flipped: still outward


@pytest.mark.parametrize("handle", ["loop", "d", "angular"])
def test_mug_handles_and_open_cavity(handle):
    mug = generate("mug", 3, handle=handle, height=0.1, profile="cylinder")
    assert mug.metadata["handle"] == handle and mug.is_watertight
    assert mug.extents[2] == pytest.approx(0.1, abs=0.01)
    lo, hi = mug.bounds
    assert hi[0] - lo[0] > mug.extents[1] + 0.015  # the handle sticks out along +x
    body_x = lo[0] + 0.5 * mug.extents[1]  # the body's axis, left of the handle
    hits = _ray_down(mug, body_x, 0.0)
    assert hits[0] < 0.03  # the first surface down the middle is the inside bottom


@pytest.mark.parametrize("profile", ["cylinder", "tapered", "barrel", "conical"])
def test_mug_profiles_and_height_range(profile):
    mug = generate("mug", 11, profile=profile, height=0.07)
    assert 0.065 <= mug.extents[2] <= 0.08


@pytest.mark.parametrize(("name", "kinds"), [("cup", ["tumbler", "paper", "stemmed"]),
                                             ("bottle", ["wine", "water", "jar", "square"]),
                                             ("box", ["cuboid", "can", "carton"])])
def test_novel_class_types(name, kinds):
    for kind in kinds:
        mesh = generate(name, 2, type=kind)
        assert mesh.metadata["type"] == kind and mesh.is_watertight


def test_bad_class_and_params_are_clear():
    with pytest.raises(ValueError, match="known classes: shoe, mug"):
        generate("teapot", 0)
    with pytest.raises(ValueError, match="unknown parameter.*'colour'.*parameters are"):
        generate("mug", 0, colour="red")
    with pytest.raises(ValueError, match="type='sandal' is not allowed.*boot"):
        generate("shoe", 0, type="sandal")
    with pytest.raises(ValueError, match=r"length=0.5 is out of range.*\[0.15, 0.32\]"):
        generate("shoe", 0, length=0.5)
    with pytest.raises(ValueError, match="not a number"):
        generate("mug", 0, height="tall")
    with pytest.raises(ValueError, match="heel_style applies to type='heel' only"):
        generate("shoe", 0, type="boot", heel_style="block")
    with pytest.raises(ValueError, match="non-negative integer"):
        generate("box", -1)


def test_sdf_primitives_against_closed_forms():
    p = np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.7, 0.0]])
    d = sdf.round_cone(p[:, 0], p[:, 1], p[:, 2], (0, 0, 0), (0, 1, 0), 0.2, 0.2)
    assert np.allclose(d, [0.1, -0.2, -0.2])  # a capsule when both radii agree
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert np.allclose(sdf.polygon_sdf(np.array([0.5, 2.0]), np.array([0.5, 0.5]), square),
                       [-0.5, 1.0])
    box = sdf.mesh_from_sdf(lambda x, y, z: sdf.rounded_box(x, y, z, (0, 0, 0),
                                                            (0.05, 0.03, 0.02), 0.0),
                            (-0.05, -0.03, -0.02), (0.05, 0.03, 0.02), 0.002)
    assert box.is_watertight
    assert box.volume == pytest.approx(0.1 * 0.06 * 0.04, rel=0.02)


@pytest.mark.parametrize("pattern", tx.PATTERNS)
def test_patterns_give_colours_in_range(pattern):
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, size=(500, 3))
    colors = tx.paint(points, tx.random_color(rng, "bright"), rng, pattern)
    assert colors.shape == (500, 3) and colors.min() >= 0 and colors.max() <= 1
    if pattern in ("two_tone", "stripes", "noise"):
        assert colors.std(axis=0).max() > 0.05  # two colours really appear


def test_logos_and_color_errors():
    u, v = np.meshgrid(np.linspace(-1.2, 1.2, 41), np.linspace(-1.2, 1.2, 41))
    uv = np.stack([u.ravel(), v.ravel()], -1)
    for shape in tx.LOGO_SHAPES:
        covered = tx.logo_mask(uv, shape).mean()
        assert 0.05 < covered < 0.8, shape
    with pytest.raises(ValueError, match="unknown colour family"):
        tx.random_color(np.random.default_rng(0), "plaid")
    rgba = tx.to_rgba8(np.array([[0.0, 0.5, 1.0]]))
    assert rgba.tolist() == [[0, 128, 255, 255]]


def test_contact_sheet_layout():
    images = [np.full((20, 30, 3), i * 40, np.uint8) for i in range(5)]
    sheet = contact_sheet(images, [f"img {i}" for i in range(5)], columns=2, pad=2)
    assert sheet.dtype == np.uint8 and sheet.ndim == 3
    assert sheet.shape[1] == 2 * (30 + 2) + 2 and sheet.shape[0] > 3 * 20
    grey = contact_sheet([np.zeros((8, 8), bool)], None, columns=3)
    assert grey.shape == (8 + 8, 8 + 8, 3)
    with pytest.raises(ValueError, match="2 images but 1 labels"):
        contact_sheet(images[:2], ["a"], columns=2)


def test_cli_sample_and_list(tmp_path, capsys):
    from activehof.cli import main

    out = tmp_path / "boxes"
    assert main(["shapes", "sample", "--class", "box", "--count", "2", "--out", str(out),
                 "--seed", "4", "--size", "48", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["count"] == 2 and len(result["files"]) == 2
    assert result["seconds_per_object"] > 0
    assert (out / "contact-sheet.png").exists()
    loaded = trimesh.load(out / "box-4.ply")
    assert np.array_equal(loaded.visual.vertex_colors, generate("box", 4).visual.vertex_colors)
    assert main(["shapes", "list"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in CLASSES) and "handle" in listing
    assert main(["shapes", "sample", "--class", "teapot", "--out", str(out)]) == 2
