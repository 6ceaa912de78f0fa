import numpy as np
import pytest
import trimesh

from activehof.objects.mesh import MeshError, load_mesh, normalize_mesh, sample_surface


def test_real_meshes_load_in_metres_with_appearance(real_dev, real_meshes):
    for path in real_meshes:
        mesh = load_mesh(path)
        assert 0.03 < mesh.extents.max() < 0.3, path
        assert isinstance(mesh.visual, trimesh.visual.TextureVisuals)
    banana = load_mesh(real_dev / "fruit-ycb-banana" / "mesh.obj")
    assert banana.visual.material.image is not None  # the texture is kept


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".glb", ".obj"])
def test_formats_round_trip(tmp_path, box_mesh, suffix):
    path = tmp_path / f"box{suffix}"
    box_mesh.export(path)
    mesh = load_mesh(path)
    assert np.allclose(mesh.extents, box_mesh.extents, atol=1e-6)


def test_units_scale_millimetre_files(tmp_path, box_mesh):
    big = box_mesh.copy()
    big.apply_scale(1000.0)
    path = tmp_path / "mm.stl"
    big.export(path)
    with pytest.raises(MeshError, match="units"):
        load_mesh(path)
    assert np.allclose(load_mesh(path, units="mm").extents, box_mesh.extents)


def test_clear_errors(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        load_mesh(tmp_path / "missing.obj")
    bad = tmp_path / "broken.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(MeshError):
        load_mesh(bad)
    other = tmp_path / "notes.txt"
    other.write_text("x")
    with pytest.raises(MeshError, match="unsupported"):
        load_mesh(other)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 0.1 0 0\nv nan 0.1 0\nf 1 2 3\n")
    with pytest.raises(MeshError, match="non-finite"):
        load_mesh(nan)
    tiny = tmp_path / "tiny.obj"
    tiny.write_text("v 0 0 0\nv 0.0001 0 0\nv 0 0.0001 0\nf 1 2 3\n")
    with pytest.raises(MeshError, match="smaller"):
        load_mesh(tiny)


def test_normalize_rests_on_table_centred(box_mesh):
    moved = box_mesh.copy()
    moved.apply_translation((0.3, -0.1, 0.5))
    out = normalize_mesh(moved)
    lo, hi = out.bounds
    assert np.isclose(lo[2], 0.0) and np.allclose((lo[:2] + hi[:2]) / 2, 0.0)


def test_sample_surface_on_surface_and_deterministic(box_mesh):
    p1, n1 = sample_surface(box_mesh, 500, seed=1)
    p2, _ = sample_surface(box_mesh, 500, seed=1)
    assert np.array_equal(p1, p2)
    assert np.allclose(np.linalg.norm(n1, axis=1), 1.0)
    _, dist, _ = trimesh.proximity.closest_point(box_mesh, p1)
    assert dist.max() < 1e-9
