import json

import numpy as np
import pytest
import trimesh

from activehof.data.build import BuildConfig, build_dataset
from activehof.data.render import RenderConfig
from activehof.data.sources import mesh_folder_sources, pybullet_sources, split_indices
from activehof.data.store import Dataset, DatasetError
from activehof.io import LockedError, folder_lock

CONFIG = BuildConfig(render=RenderConfig(views=8, size=24, supersample=1), points=200)


@pytest.fixture()
def mesh_folder(tmp_path):
    folder = tmp_path / "meshes"
    folder.mkdir()
    shapes = {
        "box-a": trimesh.creation.box((0.1, 0.06, 0.04)),
        "ball-b": trimesh.creation.icosphere(2, 0.05),
        "can-c": trimesh.creation.cylinder(0.03, 0.1),
        "cone-d": trimesh.creation.cone(0.04, 0.08),
    }
    for name, mesh in shapes.items():
        mesh.export(folder / f"{name}.ply")
    return folder


def _arrays(ds: Dataset) -> dict:
    out = {}
    for oid in ds.object_ids():
        v = ds.views(oid)
        out[oid] = (v.rgb, v.mask, v.depth, v.camera_to_world, ds.points(oid)[0])
    return out


def test_build_writes_the_format(tmp_path, mesh_folder):
    sources = mesh_folder_sources(mesh_folder, split="auto", test_fraction=0.25, seed=1)
    summary = build_dataset(tmp_path / "ds", sources, CONFIG, workers=1, progress=False)
    assert summary["objects"] == 4 and summary["test"] == 1
    ds = Dataset(tmp_path / "ds")
    oid = ds.object_ids("train")[0]
    views = ds.views(oid)
    assert views.rgb.shape == (8, 24, 24, 3) and views.rgb.dtype == np.uint8
    assert views.mask.any(axis=(1, 2)).all()  # the object is in every view
    assert views.camera_to_world.shape == (8, 4, 4)
    points, normals = ds.points(oid)
    assert points.shape == (200, 3) and np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-3)
    assert points[:, 2].min() >= -1e-6  # normalised onto the table
    meta = ds.meta(oid)
    assert meta["views"] == 8 and len(meta["mask_fraction"]) == 8
    assert ds.mesh_path(oid).exists()
    assert ds.intrinsics.width == 24


def test_resumed_build_equals_uninterrupted(tmp_path, mesh_folder):
    sources = mesh_folder_sources(mesh_folder, split="auto", seed=2)
    build_dataset(tmp_path / "full", sources, CONFIG, workers=1, progress=False)
    # "interrupted": only half the objects finished, plus a stray temporary file
    build_dataset(tmp_path / "resumed", sources[:2], CONFIG, workers=1, progress=False)
    stray = tmp_path / "resumed" / "objects" / sources[2].object_id / ".views.npz.123.tmp"
    stray.parent.mkdir(parents=True)
    stray.write_bytes(b"half-written")
    first_meta = (tmp_path / "resumed" / "objects" / sources[0].object_id / "meta.json").read_text()
    build_dataset(tmp_path / "resumed", sources, CONFIG, workers=2, progress=False)
    # finished objects were skipped, not rebuilt
    assert (tmp_path / "resumed" / "objects" / sources[0].object_id / "meta.json").read_text() \
        == first_meta
    full, resumed = _arrays(Dataset(tmp_path / "full")), _arrays(Dataset(tmp_path / "resumed"))
    assert full.keys() == resumed.keys()
    for oid in full:
        for a, b in zip(full[oid], resumed[oid], strict=True):
            assert np.array_equal(a, b), oid
    m1 = json.loads((tmp_path / "full" / "manifest.json").read_text())
    m2 = json.loads((tmp_path / "resumed" / "manifest.json").read_text())
    assert m1["objects"] == m2["objects"]


def test_other_config_is_refused(tmp_path, mesh_folder):
    sources = mesh_folder_sources(mesh_folder)
    build_dataset(tmp_path / "ds", sources[:1], CONFIG, progress=False)
    other = BuildConfig(render=RenderConfig(views=4, size=24, supersample=1), points=200)
    with pytest.raises(ValueError, match="another configuration"):
        build_dataset(tmp_path / "ds", sources[:1], other, progress=False)


def test_split_is_by_object_and_seeded():
    a, b = split_indices(50, 0.2, 0), split_indices(50, 0.2, 0)
    assert np.array_equal(a, b) and a.sum() == 10
    assert not np.array_equal(a, split_indices(50, 0.2, 1))


def test_reader_errors(tmp_path):
    with pytest.raises(DatasetError, match="manifest"):
        Dataset(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other", "version": 9}))
    with pytest.raises(DatasetError, match="format"):
        Dataset(tmp_path)


def test_round_robin_spans_the_classes():
    from activehof.data.sources import round_robin

    ids = ["mug-0", "mug-1", "mug-2", "shoe-0", "box-0", "box-1"]
    assert round_robin(ids, lambda s: s.split("-")[0]) == [
        "mug-0", "shoe-0", "box-0", "mug-1", "box-1", "mug-2"]
    assert round_robin([], len) == []


def test_pybullet_random_objects_are_scaled_by_their_urdf_and_train_only():
    pytest.importorskip("pybullet_data")
    sources = pybullet_sources(3)
    assert [s.object_id for s in sources] == [f"pybullet-random-{i:03d}" for i in range(3)]
    assert {s.split for s in sources} == {"train"} and {s.scale for s in sources} == {0.015}
    for source in sources:
        extent = float(np.max(source.make_mesh().extents))
        assert 0.03 < extent < 0.3, extent  # a tabletop object in metres (the file is ~8 units)
    with pytest.raises(ValueError, match="1 to 1000"):
        pybullet_sources(1001)


def test_an_unusable_mesh_is_skipped_and_reported_not_fatal(tmp_path, mesh_folder):
    (mesh_folder / "nan-e.obj").write_text("v nan 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n")
    sources = mesh_folder_sources(mesh_folder, split="train")
    summary = build_dataset(tmp_path / "ds", sources, CONFIG, workers=1, progress=False)
    assert summary["objects"] == 4
    assert [s["id"] for s in summary["skipped"]] == ["nan-e"]
    assert "non-finite" in summary["skipped"][0]["skipped"]
    assert "nan-e" not in Dataset(tmp_path / "ds").object_ids()


@pytest.mark.parametrize("damage", ["delete views", "truncate points", "corrupt meta",
                                    "flip a byte"])
def test_a_rerun_repairs_a_damaged_object_and_readers_name_the_file(tmp_path, mesh_folder,
                                                                     damage):
    sources = mesh_folder_sources(mesh_folder, split="train")
    out = tmp_path / "ds"
    build_dataset(out, sources, CONFIG, workers=1, progress=False)
    reference = _arrays(Dataset(out))
    obj = out / "objects" / sources[1].object_id
    if damage == "delete views":
        (obj / "views.npz").unlink()
    elif damage == "truncate points":
        data = (obj / "points.npz").read_bytes()
        (obj / "points.npz").write_bytes(data[: len(data) // 2])
        with pytest.raises(DatasetError, match=r"points\.npz is damaged.*rerun"):
            Dataset(out).points(sources[1].object_id)
    elif damage == "corrupt meta":
        (obj / "meta.json").write_text("{not json")
    else:  # same size, other content: only the checksum sees it
        data = bytearray((obj / "mesh.glb").read_bytes())
        data[len(data) // 2] ^= 0xFF
        (obj / "mesh.glb").write_bytes(bytes(data))
    if damage == "delete views":
        with pytest.raises(DatasetError, match=r"views\.npz is missing"):
            Dataset(out).views(sources[1].object_id)
    build_dataset(out, sources, CONFIG, workers=1, progress=False)
    repaired = _arrays(Dataset(out))
    for oid in reference:
        for a, b in zip(reference[oid], repaired[oid], strict=True):
            assert np.array_equal(a, b), oid


def test_a_changed_test_fraction_is_refused_on_a_rerun(tmp_path, mesh_folder):
    out = tmp_path / "ds"
    build_dataset(out, mesh_folder_sources(mesh_folder, "auto", 0.5, seed=0), CONFIG,
                  progress=False)
    with pytest.raises(ValueError, match="--test-fraction"):
        build_dataset(out, mesh_folder_sources(mesh_folder, "auto", 0.0, seed=0), CONFIG,
                      progress=False)


def test_a_second_writer_of_a_dataset_folder_is_refused(tmp_path, mesh_folder):
    out = tmp_path / "ds"
    with folder_lock(out, "a test"), pytest.raises(LockedError, match="being written by"):
        build_dataset(out, mesh_folder_sources(mesh_folder), CONFIG, progress=False)
    # once the holder is gone the build goes ahead
    assert build_dataset(out, mesh_folder_sources(mesh_folder), CONFIG,
                         progress=False)["objects"] == 4
