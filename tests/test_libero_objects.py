"""benchmarks/libero_objects.py: LIBERO's asset tree into an evaluation mesh folder.

Run on a small synthetic asset tree in LIBERO's layout (MuJoCo XML + binary .msh), so the test
needs none of the 350 MB of asset wheels.
"""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from activehof.objects.mesh import load_mesh

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "libero_objects.py"
spec = importlib.util.spec_from_file_location("libero_objects", SCRIPT)
assert spec is not None and spec.loader is not None
libero = importlib.util.module_from_spec(spec)
spec.loader.exec_module(libero)


def write_msh(path: Path, mesh: trimesh.Trimesh) -> None:
    """A triangle soup with texture coordinates, as MuJoCo writes .msh files."""
    vertices = mesh.vertices[mesh.faces].reshape(-1, 3).astype(np.float32)
    uv = np.tile([[0.1, 0.2], [0.9, 0.2], [0.5, 0.8]], (len(mesh.faces), 1)).astype(np.float32)
    faces = np.arange(len(vertices), dtype=np.int32).reshape(-1, 3)
    counts = np.array([len(vertices), 0, len(uv), len(faces)], np.int32)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(counts.tobytes() + vertices.tobytes() + uv.tobytes() + faces.tobytes())


def write_object(root: Path, group: str, name: str, geoms: list[tuple[str, float, str]],
                 msh: dict[str, trimesh.Trimesh]) -> None:
    """``root/group/name/name.xml`` with one visual geom per (mesh file, scale, pos)."""
    folder = root / group / name
    for file, mesh in msh.items():
        write_msh(folder / file, mesh)
    Image.fromarray(np.full((4, 4, 3), (200, 30, 30), np.uint8)).save(folder / "tex.png")
    assets = "".join(f'<mesh file="{file}" name="m{i}" scale="{s} {s} {s}"/>'
                     for i, (file, s, _) in enumerate(geoms))
    bodies = "".join(f'<geom type="mesh" mesh="m{i}" group="1" material="paint" pos="{pos}"/>'
                     for i, (_, _, pos) in enumerate(geoms))
    (folder / f"{name}.xml").write_text(
        f'<mujoco model="{name}"><asset><texture file="tex.png" name="t" type="2d"/>'
        f'<material name="paint" texture="t"/>{assets}</asset><worldbody><body>'
        f'<body name="object">{bodies}<geom type="box" size="1 1 1" group="0"/></body>'
        f'</body></worldbody></mujoco>')


@pytest.fixture
def assets(tmp_path: Path) -> Path:
    root = tmp_path / "assets"
    cube = {"visual/cube_vis.msh": trimesh.creation.box((10.0, 10.0, 10.0))}
    write_object(root, "stable_hope_objects", "cookies", [("visual/cube_vis.msh", 0.01, "0 0 0")],
                 cube)
    # LIBERO's rescaled copy of the same mesh file: left out as the same shape
    write_object(root, "stable_hope_objects", "bigger_cookies",
                 [("visual/cube_vis.msh", 0.02, "0 0 0")], cube)
    write_object(root, "stable_scanned_objects", "two_part_bowl",
                 [("visual/a.msh", 0.01, "0 0 0"), ("visual/b.msh", 0.01, "0.2 0 0")],
                 {"visual/a.msh": trimesh.creation.box((10.0, 10.0, 10.0)),
                  "visual/b.msh": trimesh.creation.icosphere(2, 5.0)})
    write_object(root, "turbosquid_objects", "wooden_shelf",
                 [("visual/s.msh", 0.01, "0 0 0")], {"visual/s.msh": trimesh.creation.box()})
    broken = root / "turbosquid_objects" / "broken_mug"
    write_object(root, "turbosquid_objects", "broken_mug", [("visual/m.msh", 0.01, "0 0 0")],
                 {"visual/m.msh": trimesh.creation.box((10.0, 10.0, 10.0))})
    data = (broken / "visual/m.msh").read_bytes()
    (broken / "visual/m.msh").write_bytes(data[:-20])  # truncated
    return root


def test_read_msh_round_trip(tmp_path: Path) -> None:
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    write_msh(tmp_path / "box.msh", box)
    vertices, faces, uv = libero.read_msh(tmp_path / "box.msh")
    assert faces.shape == (12, 3) and uv is not None and uv.shape == (36, 2)
    np.testing.assert_allclose(vertices[faces].reshape(-1, 3),
                               box.vertices[box.faces].reshape(-1, 3), atol=1e-6)


def test_export_scales_poses_dedupes_and_skips(assets: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval"
    rows = libero.export(assets, out)
    ids = [r["id"] for r in rows]
    assert ids == ["box-libero-cookies", "bowl-libero-two-part-bowl"]  # no copy, shelf or broken
    assert "broken_mug" in capsys.readouterr().err
    cube = load_mesh(out / "box-libero-cookies" / "mesh.ply")
    np.testing.assert_allclose(cube.extents, [0.1, 0.1, 0.1], atol=1e-6)  # the XML's scale
    assert cube.visual.kind == "vertex"  # the texture's red sampled onto the vertices
    assert np.allclose(cube.visual.vertex_colors[:, :3], (200, 30, 30), atol=2)
    two = load_mesh(out / "bowl-libero-two-part-bowl" / "mesh.ply")
    # the box from -0.05 to 0.05 and the sphere, moved by its geom's pos, to 0.25
    np.testing.assert_allclose(two.extents[0], 0.3, atol=2e-3)
    assert {r["source"] for r in rows} == {"HOPE (NVIDIA)", "Google Scanned Objects"}


def test_manifest_is_read_by_the_mesh_folder_loader(assets: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from activehof.data.sources import mesh_folder_sources

    out = tmp_path / "eval"
    monkeypatch.setattr("sys.argv", ["libero_objects.py", "--assets", str(assets),
                                     "--out", str(out)])
    libero.main()
    with (out / "manifest.csv").open() as fh:
        manifest = list(csv.DictReader(fh))
    assert [r["category"] for r in manifest] == ["box", "bowl"]
    sources = mesh_folder_sources(out)
    assert sorted(s.object_id for s in sources) == sorted(r["id"] for r in manifest)


def test_missing_assets_say_how_to_install(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="no such folder"):
        libero.assets_root(tmp_path / "nowhere")
