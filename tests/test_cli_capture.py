import json

import numpy as np
from PIL import Image

from activehof.cli import main


def test_capture_cli_writes_views_and_json(tmp_path, capsys, real_dev):
    mesh = real_dev / "mug-pybullet-mug" / "mesh.obj"
    out = tmp_path / "cap"
    assert main(["capture", str(mesh), "--views", "8", "--size", "32", "--supersample", "1",
                 "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["views"] == 8 and len(summary["mask_fraction"]) == 8
    assert min(summary["mask_fraction"]) > 0 and summary["empty_views"] == []
    assert summary["seconds"] > 0
    depth = np.asarray(Image.open(out / "depth_003.png"))
    mask = np.asarray(Image.open(out / "mask_003.png")) > 0
    assert depth.dtype == np.uint16 and np.all(depth[mask] > 0)  # millimetres where masked
    assert (out / "contact-sheet.png").is_file() and (out / "capture.json").is_file()


def test_capture_cli_clear_errors(tmp_path, capsys, real_dev):
    assert main(["capture", str(tmp_path / "nope.obj"), "--out", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err
    mesh = real_dev / "mug-pybullet-mug" / "mesh.obj"
    assert main(["capture", str(mesh), "--views", "10", "--out", str(tmp_path)]) == 2
    assert "multiple of 4" in capsys.readouterr().err


def test_data_build_and_show_cli(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["data", "build", "--classes", "mug,box", "--count", "2", "--views", "4",
                 "--size", "24", "--supersample", "1", "--points", "100", "--workers", "1",
                 "--test-fraction", "0.5", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == {**summary, "objects": 4, "train": 2, "test": 2}
    sheet = tmp_path / "sheet.png"
    assert main(["data", "show", str(out), "--out", str(sheet), "--views-per-object", "4"]) == 0
    assert Image.open(sheet).size[0] > 4 * 24
    assert main(["data", "build", "--out", str(out)]) == 2  # neither --classes nor --meshes
    assert main(["data", "build", "--classes", "spaceship", "--out", str(out)]) == 2
