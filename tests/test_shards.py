"""Sharded fp16 weights (model/shards.py): the round trip, the size and count limits, and a
damaged shard refused by name."""

from __future__ import annotations

import json

import pytest
import torch

from activehof.model.checkpoint import ModelLoadError, load_weights
from activehof.model.config import ModelConfig
from activehof.model.network import MultiHOF
from activehof.model.shards import MANIFEST, join_shards, load_sharded, save_shards


@pytest.fixture(scope="module")
def model() -> MultiHOF:
    torch.manual_seed(0)
    config = ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6, f_hidden=(32,),
                         g2_hidden=(32,))
    return MultiHOF(config).eval()


def test_shards_round_trip_in_fp16_within_the_limits(model, tmp_path):
    limit = 8 * 2**20  # resnet18 in fp16 is ~22 MiB: three or four shards
    manifest = save_shards(model, tmp_path / "w", max_bytes=limit, max_files=8)
    files = sorted((tmp_path / "w").iterdir())
    assert len(manifest["shards"]) >= 3 and len(files) == len(manifest["shards"]) + 1
    assert all(f.stat().st_size <= limit for f in files)
    loaded = load_sharded(tmp_path / "w")
    assert loaded.config == model.config
    for name, tensor in model.state_dict().items():
        expected = tensor.half().float() if tensor.is_floating_point() else tensor
        assert torch.equal(loaded.state_dict()[name].float(), expected.float()), name
    joined = load_weights(join_shards(tmp_path / "w", tmp_path / "model.safetensors"))
    x = torch.rand(1, 5, 3)
    theta = joined.theta(torch.zeros(1, model.config.code_dim))
    assert torch.allclose(joined.apply_f(theta, x), loaded.apply_f(loaded.theta(
        torch.zeros(1, model.config.code_dim)), x))


def test_too_many_shards_or_a_tensor_over_the_size_are_refused(model, tmp_path):
    with pytest.raises(ValueError, match="over the 3 files"):
        save_shards(model, tmp_path / "a", max_bytes=6 * 2**20, max_files=3)
    with pytest.raises(ValueError, match="over the shard size"):
        save_shards(model, tmp_path / "b", max_bytes=2**20)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_damaged_or_missing_shard_is_named(model, tmp_path):
    manifest = save_shards(model, tmp_path / "w", max_bytes=8 * 2**20)
    first = tmp_path / "w" / manifest["shards"][0]["file"]
    data = bytearray(first.read_bytes())
    data[-1] ^= 1
    first.write_bytes(bytes(data))
    with pytest.raises(ModelLoadError, match=first.name):
        load_sharded(tmp_path / "w")
    first.unlink()
    with pytest.raises(ModelLoadError, match="missing"):
        load_sharded(tmp_path / "w")
    (tmp_path / "w" / MANIFEST).write_text(json.dumps({"format": "other"}))
    with pytest.raises(ModelLoadError, match="manifest"):
        load_sharded(tmp_path / "w")
    with pytest.raises(FileExistsError):
        save_shards(model, tmp_path / "w")
