"""The wide variety of the procedural classes: the standard objects are untouched and the shapes
it adds (open shoes, lids, no or two handles) are really there. Placement, watertightness and
sizes of both varieties: test_procedural.py."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from activehof.data.sources import procedural_sources
from activehof.objects.procedural import CLASSES, VARIETIES, generate

# Face count, volume (m^3) and extents (m) of seed 0 of every class in the standard variety,
# recorded before the wide variety existed (the assembled classes: when they were added): the
# shipped datasets and models rest on them.
STANDARD_SEED_0 = {
    "shoe": (25296, 0.000604481176, (0.255429467, 0.101654391, 0.095074831)),
    "mug": (21856, 0.000444664835, (0.147028922, 0.122173076, 0.138045553)),
    "cup": (25896, 0.000165816914, (0.084420838, 0.084420838, 0.224649771)),
    "bowl": (26236, 0.000254850934, (0.177001209, 0.177001209, 0.060154313)),
    "bottle": (20912, 0.000735598226, (0.077763906, 0.077763906, 0.164965708)),
    "box": (12060, 0.000298162861, (0.054734323, 0.054734323, 0.132535495)),
    # recorded when the assembled classes were added (2026-12-21)
    "fruit": (16352, 0.000223882014, (0.250100337, 0.047269179, 0.045114806)),
    "tool": (14860, 0.000333141731, (0.091252997, 0.058777471, 0.153992039)),
    "toy": (17224, 0.000218152861, (0.103563230, 0.073317181, 0.085581676)),
}


def _hits_down(mesh: trimesh.Trimesh, x: float, y: float) -> np.ndarray:
    """Heights where a vertical ray at (x, y) crosses the surface, highest first."""
    locations, _, _ = mesh.ray.intersects_location([[x, y, 1.0]], [[0.0, 0.0, -1.0]])
    return np.sort(locations[:, 2])[::-1]


@pytest.mark.parametrize("name", CLASSES)
def test_the_standard_variety_is_unchanged(name):
    faces, volume, extents = STANDARD_SEED_0[name]
    mesh = generate(name, 0)
    assert len(mesh.faces) == faces
    assert mesh.volume == pytest.approx(volume, rel=1e-6)
    assert np.allclose(mesh.extents, extents, atol=1e-7)
    assert mesh.metadata["variety"] == "standard"
    assert np.array_equal(generate(name, 0, "standard").vertices, mesh.vertices)


def test_the_wide_variety_reaches_further_than_the_standard():
    seeds = range(10)
    mug_heights = [generate("mug", s, variety="wide").metadata["height"] for s in seeds]
    assert min(mug_heights) < 0.07 or max(mug_heights) > 0.14  # shallower or deeper mugs
    shoe_types = {generate("shoe", s, variety="wide").metadata["type"] for s in range(16)}
    assert shoe_types & {"slide", "mule"}  # open shoes are drawn
    assert shoe_types - {"slide", "mule"}  # and closed ones still are
    standard = {generate("shoe", s).metadata["type"] for s in range(16)}
    assert not standard & {"slide", "mule"}


def test_a_slide_is_open_at_toe_and_heel_and_a_mule_at_the_heel():
    slide = generate("shoe", 2, type="slide", side="right")
    length, _, height = slide.extents
    lo, _ = slide.bounds
    assert slide.metadata["type"] == "slide" and slide.is_watertight
    toe = _hits_down(slide, lo[0] + 0.9 * length, 0.0)
    assert len(toe) == 2 and toe[0] < 0.6 * height  # only the sole under the toes
    heel = _hits_down(slide, lo[0] + 0.12 * length, 0.0)
    assert len(heel) == 2
    across = [len(_hits_down(slide, lo[0] + u * length, 0.0)) for u in np.linspace(0.4, 0.8, 9)]
    assert max(across) >= 4  # strap outside, strap inside, sole top, sole bottom
    mule = generate("shoe", 2, type="mule", side="right")
    length = mule.extents[0]
    lo, _ = mule.bounds
    assert len(_hits_down(mule, lo[0] + 0.8 * length, 0.0)) >= 4  # a closed toe
    derby = generate("shoe", 2, type="derby", side="right", length=float(length))

    def back_height(shoe: trimesh.Trimesh) -> float:
        v = shoe.vertices
        return float(v[v[:, 0] < shoe.bounds[0][0] + 0.12 * shoe.extents[0], 2].max())

    assert back_height(mule) < 0.65 * back_height(derby)  # no collar: the heel is open


def test_mugs_with_no_or_two_handles():
    one = generate("mug", 7, height=0.1, diameter=0.08, profile="cylinder", handles="one")
    none = generate("mug", 7, height=0.1, diameter=0.08, profile="cylinder", handles="none")
    two = generate("mug", 7, height=0.1, diameter=0.08, profile="cylinder", handles="two")
    assert none.extents[0] == pytest.approx(none.extents[1], rel=0.02)  # round: no handle
    assert one.extents[0] > none.extents[0] + 0.015
    assert two.extents[0] > one.extents[0] + 0.015  # a second handle at -x
    assert none.metadata["handle"] == "none" and two.metadata["handles"] == 2
    assert all(m.is_watertight for m in (one, none, two))


def test_lids_close_a_cup_and_overhang_a_box():
    cup = generate("cup", 4, type="paper", height=0.12, lid="yes")
    open_cup = generate("cup", 4, type="paper", height=0.12, lid="no")
    assert _hits_down(cup, 0.0, 0.0)[0] > 0.11  # the first surface down the middle is the lid
    assert _hits_down(open_cup, 0.0, 0.0)[0] < 0.02  # the inside bottom
    box = generate("box", 3, type="cuboid", height=0.1, lid="yes")
    v = box.vertices
    top, middle = v[v[:, 2] > 0.095], v[np.abs(v[:, 2] - 0.03) < 0.005]
    assert np.ptp(top[:, 0]) > np.ptp(middle[:, 0]) + 0.003  # the lid overhangs the body
    with pytest.raises(ValueError, match="lid='yes' applies to type='cuboid'"):
        generate("box", 3, type="can", lid="yes")
    with pytest.raises(ValueError, match="not 'stemmed'"):
        generate("cup", 3, type="stemmed", lid="yes")


def test_a_bad_variety_is_named():
    assert VARIETIES == ("standard", "wide")
    with pytest.raises(ValueError, match="unknown variety 'huge'.*standard, wide"):
        generate("mug", 0, variety="huge")
    with pytest.raises(ValueError, match="unknown variety 'huge' in 'mug:huge'"):
        procedural_sources({"mug:huge": 2}, 0.0, 0)


def test_one_dataset_holds_both_varieties_under_distinct_names_and_seeds():
    sources = procedural_sources({"mug": 3, "mug:wide": 3}, 0.0, 1)
    standard, wide = sources[:3], sources[3:]
    assert [s.object_id for s in wide] == ["mug-wide-0000", "mug-wide-0001", "mug-wide-0002"]
    assert {s.variety for s in standard} == {"standard"} and {s.variety for s in wide} == {"wide"}
    assert not {s.seed for s in standard} & {s.seed for s in wide}
    assert all(s.class_name == "mug" for s in sources)
    assert "(wide)" in wide[0].description
    assert wide[0].make_mesh().metadata["variety"] == "wide"
    # the standard sources are those of a dataset built without the wide variety
    assert standard == procedural_sources({"mug": 3}, 0.0, 1)


def test_experiment_units_carry_the_variety():
    from activehof.data.sources import ObjectSource
    from activehof.experiments.records import from_plain, to_plain

    standard, wide = procedural_sources({"box": 1, "box:wide": 1}, 0.0, 0)
    assert to_plain(standard)["variety"] == "standard" and to_plain(wide)["variety"] == "wide"
    assert from_plain(ObjectSource, to_plain(wide)) == wide
    assert from_plain(ObjectSource, to_plain(standard)) == standard
