"""Multi-HOF: network shapes/frames/pooling, metrics, checkpoints, training, prediction, eval."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from safetensors.torch import load_file

from activehof.capture.sensor import EmptyMaskError, Observation
from activehof.cli import main
from activehof.data.build import BuildConfig, build_dataset
from activehof.data.render import RenderConfig
from activehof.data.sources import ObjectSource
from activehof.data.store import Dataset
from activehof.geometry.camera import Intrinsics, look_at
from activehof.model.checkpoint import ModelLoadError, load_weights, save_weights, sha256_file
from activehof.model.config import get_preset
from activehof.model.export import export_model
from activehof.model.losses import chamfer_loss, chamfer_loss_dense
from activehof.model.metrics import point_metrics
from activehof.model.network import MultiHOF, sample_unit_ball
from activehof.model.predictor import Predictor, load_model
from activehof.model.torch_dataset import KViewSampler, ObjectSamples, to_network_images
from activehof.model.train import prefetched, train

FOV = math.degrees(2 * math.atan(0.5 * 480 / 615.0))  # Intrinsics.square(S): the D435's 480 rows


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_config(mode: str = "pose-aware"):
    cfg = get_preset("tiny").model
    cfg.mode, cfg.fov_x_deg, cfg.fov_y_deg = mode, FOV, FOV
    return cfg


def tiny_model(mode: str = "pose-aware", seed: int = 0) -> MultiHOF:
    torch.manual_seed(seed)
    return MultiHOF(tiny_config(mode)).eval()


def ring_poses(n: int, yaw0: float = 0.0, radius: float = 0.5) -> np.ndarray:
    az = yaw0 + np.linspace(0, 2 * np.pi, n, endpoint=False) * 0.37
    eyes = np.stack([radius * np.cos(az), radius * np.sin(az), np.full(n, 0.3)], 1)
    return look_at(eyes, np.array([0.0, 0.0, 0.08]))


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    """Six trimesh primitives rendered by the dataset builder: 4 train, 2 test, 8 views, 32 px."""
    root = tmp_path_factory.mktemp("mhof")
    meshes = [trimesh.creation.box((0.1, 0.06, 0.12)), trimesh.creation.cylinder(0.04, 0.15),
              trimesh.creation.icosphere(2, 0.06), trimesh.creation.box((0.2, 0.08, 0.08)),
              trimesh.creation.capsule(0.1, 0.03), trimesh.creation.cone(0.05, 0.12)]
    sources = []
    for i, mesh in enumerate(meshes):
        path = root / f"mesh{i}.obj"
        mesh.export(path)
        sources.append(ObjectSource(f"prim{i}", "primitive", "test" if i >= 4 else "train",
                                    path=str(path)))
    out = root / "ds"
    build_dataset(out, sources, BuildConfig(RenderConfig(views=8, size=32, supersample=1),
                                            points=400), progress=False)
    return out


# --- network -------------------------------------------------------------------------------

def _two_view_sets() -> tuple[torch.Tensor, ...]:
    """Images, poses, validity and unit-ball points of 2 view sets of 3 views each."""
    images = torch.rand(2, 3, 3, 32, 32)
    c2w = torch.from_numpy(np.stack([ring_poses(3), ring_poses(3, 1.0)])).float()
    valid = torch.ones(2, 3, dtype=torch.bool)
    return images, c2w, valid, sample_unit_ball(2, 50, torch.Generator().manual_seed(0))


@pytest.mark.parametrize("mode", ["canonical", "pose-aware"])
def test_forward_shapes_world_frame_and_order_invariance(mode):
    model = tiny_model(mode)
    images, c2w, valid, x = _two_view_sets()
    with torch.no_grad():
        out = model(images, c2w, valid, x)
        perm = torch.tensor([2, 0, 1])
        out_perm = model(images[:, perm], c2w[:, perm], valid, x)
    assert out.shape == (2, 50, 3)
    torch.testing.assert_close(out, out_perm)
    # Output scale/offset: an untrained model maps the unit ball to a blob near the object centre.
    centre = out.mean(1)
    assert torch.all(centre[:, 2] > 0.0) and torch.all(centre.norm(dim=1) < 0.3)
    assert float((x.norm(dim=-1) <= 1 + 1e-6).float().mean()) == 1.0


def test_padding_views_do_not_change_the_result():
    model = tiny_model()
    images = torch.rand(1, 2, 3, 32, 32)
    c2w = torch.from_numpy(ring_poses(2)).float()[None]
    x = sample_unit_ball(1, 40)
    padded_imgs = torch.cat([images, torch.rand(1, 1, 3, 32, 32)], 1)
    padded_c2w = torch.cat([c2w, torch.eye(4)[None, None]], 1)
    with torch.no_grad():
        ref = model(images, c2w, torch.ones(1, 2, dtype=torch.bool), x)
        out = model(padded_imgs, padded_c2w, torch.tensor([[True, True, False]]), x)
    torch.testing.assert_close(ref, out)


@settings(max_examples=8, deadline=None)
@given(st.floats(-math.pi, math.pi), st.integers(1, 4))
def test_pose_aware_prediction_rotates_with_the_scene(yaw, k):
    model = _shared_model()
    poses = ring_poses(k)
    rot = np.eye(4)
    rot[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    images = torch.rand(1, k, 3, 32, 32, generator=torch.Generator().manual_seed(k))
    x = sample_unit_ball(1, 30, torch.Generator().manual_seed(1))
    valid = torch.ones(1, k, dtype=torch.bool)
    with torch.no_grad():
        out = model(images, torch.from_numpy(poses).float()[None], valid, x)[0].numpy()
        out_rot = model(images, torch.from_numpy(rot @ poses).float()[None], valid, x)[0].numpy()
    np.testing.assert_allclose(out_rot, out @ rot[:3, :3].T, atol=2e-5)


_MODEL_CACHE: dict[str, MultiHOF] = {}


def _shared_model() -> MultiHOF:
    if "pose" not in _MODEL_CACHE:
        _MODEL_CACHE["pose"] = tiny_model("pose-aware", seed=3)
    return _MODEL_CACHE["pose"]


# --- losses and metrics ----------------------------------------------------------------------

def test_chamfer_and_fscore_hand_computed():
    pred = np.array([[0.0, 0.0, 0.0]])
    true = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    m = point_metrics(pred, true, tau=1.0)
    # pred -> true: 1; true -> pred: 1 and 2.
    assert m.chamfer_l1 == pytest.approx((1 + 1.5) / 2)
    assert m.chamfer_l2 == pytest.approx((1 + 2.5) / 2)
    assert (m.precision, m.recall) == (1.0, 0.5)
    assert m.fscore == pytest.approx(2 / 3)
    # Default threshold: 1% of the true bounding-box diagonal (sqrt(1 + 4)).
    assert point_metrics(pred, true).tau == pytest.approx(0.01 * math.sqrt(5))
    loss = chamfer_loss(torch.tensor(pred)[None], torch.tensor(true)[None])
    assert float(loss) == pytest.approx(1 + 2.5)


@settings(max_examples=20, deadline=None)
@given(arrays(np.float64, (12, 3), elements=st.floats(-1, 1)),
       arrays(np.float64, (7, 3), elements=st.floats(-1, 1)))
def test_metrics_properties(a, b):
    same = point_metrics(a, a.copy())
    assert same.chamfer_l1 == 0 and same.fscore == 1.0
    ab, ba = point_metrics(a, b, tau=0.3), point_metrics(b, a, tau=0.3)
    assert ab.chamfer_l1 == pytest.approx(ba.chamfer_l1)
    assert ab.fscore == pytest.approx(ba.fscore)
    torch_l2 = float(chamfer_loss(torch.tensor(a)[None], torch.tensor(b)[None]))
    assert torch_l2 == pytest.approx(2 * ab.chamfer_l2, rel=1e-6, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 3), st.integers(1, 40), st.integers(1, 40), st.integers(0, 2**31))
def test_matched_pair_chamfer_equals_the_dense_loss_and_gradient(b, n, m, seed):
    gen = torch.Generator().manual_seed(seed)
    pred = torch.randn(b, n, 3, generator=gen, dtype=torch.float64)
    target = torch.randn(b, m, 3, generator=gen, dtype=torch.float64)
    grads = []
    for fn in (chamfer_loss, chamfer_loss_dense):
        p = pred.clone().requires_grad_(True)
        loss = fn(p, target)
        loss.backward()
        grads.append((float(loss.detach()), p.grad))
    assert grads[0][0] == pytest.approx(grads[1][0], rel=1e-9)
    torch.testing.assert_close(grads[0][1], grads[1][1], rtol=1e-9, atol=1e-12)


def test_matched_pair_chamfer_rejects_mismatched_batches():
    with pytest.raises(ValueError, match="2 predictions but 3 targets"):
        chamfer_loss(torch.zeros(2, 4, 3), torch.zeros(3, 4, 3))


def test_channels_last_and_bf16_autocast_keep_the_prediction():
    """channels-last gives the same network output; under bf16 autocast only the encoder runs
    in bf16, so the points stay fp32 and close to the fp32 prediction."""
    model = tiny_model().eval()
    images, poses, valid, x = _two_view_sets()
    with torch.no_grad():
        ref = model(images, poses, valid, x)
        model.use_channels_last(True)
        torch.testing.assert_close(model(images, poses, valid, x), ref, rtol=1e-4, atol=1e-5)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = model(images, poses, valid, x)
    assert low.dtype == torch.float32
    assert float((low - ref).abs().max()) < 0.02 * float(ref.abs().max())


def test_prefetched_batches_are_the_same_as_built_in_turn():
    made = []

    def make(step: int) -> list[int]:
        made.append(step)
        return [step, step * step]

    assert list(prefetched(make, range(3, 8), True)) == [[s, s * s] for s in range(3, 8)]
    assert sorted(made) == list(range(3, 8))
    assert list(prefetched(make, range(2), False)) == [[0, 0], [1, 1]]


# --- images and the predictor ----------------------------------------------------------------

def test_observation_crop_matches_the_dataset_square_image():
    """A 640x480 D435 frame is cropped to its centre 480x480 like the dataset's square images."""
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    cfg = tiny_config()
    from_frame = to_network_images(frame[None], Intrinsics.realsense_d435(), cfg)
    square = frame[:, 80:560]
    from_square = to_network_images(square[None], Intrinsics.square(480), cfg)
    assert from_frame.shape == (1, 3, 32, 32)
    torch.testing.assert_close(from_frame, from_square)


def _observation(seed: int, pose: np.ndarray, size: int = 48) -> Observation:
    rng = np.random.default_rng(seed)
    mask = np.zeros((size, size), bool)
    mask[size // 4: 3 * size // 4, size // 3: 2 * size // 3] = True
    return Observation(rng.integers(0, 255, (size, size, 3), dtype=np.uint8), mask,
                       np.where(mask, 0.5, 0).astype(np.float32), Intrinsics.square(size), pose)


def test_predictor_caches_one_encoder_pass_per_view_and_matches_the_network():
    model = tiny_model()
    calls = []
    model.encoder.register_forward_hook(lambda *a: calls.append(1))
    pred = Predictor(model)
    with pytest.raises(ValueError, match="add"):
        pred.sample(10)
    poses = ring_poses(3)
    obs = [_observation(i, poses[i]) for i in range(3)]
    for o in obs:
        pred.add(o)
    assert pred.num_views == 3 and len(calls) == 3
    a, b = pred.sample(64, seed=5), pred.sample(64, seed=5)
    assert a.shape == (64, 3) and a.dtype == np.float64 and len(calls) == 3
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, pred.sample(64, seed=6))
    # The same views through the batched network give the same points.
    imgs = torch.cat([to_network_images(o.masked_rgb[None], o.intrinsics, model.config)
                      for o in obs]).float()[None] / 255
    x = sample_unit_ball(1, 64, torch.Generator().manual_seed(5))
    with torch.no_grad():
        ref = model(imgs, torch.from_numpy(poses).float()[None],
                    torch.ones(1, 3, dtype=torch.bool), x)[0].numpy()
    np.testing.assert_allclose(a, ref, atol=1e-5)
    pred.reset()
    assert pred.num_views == 0
    empty = _observation(0, poses[0])
    empty.mask[:] = False
    with pytest.raises(EmptyMaskError):
        pred.add(empty)


# --- checkpoints -----------------------------------------------------------------------------

def test_weights_round_trip_and_clear_errors(tmp_path):
    model = tiny_model()
    path = tmp_path / "m.safetensors"
    save_weights(path, model)
    loaded = load_weights(path)
    for name, t in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], t)
    with pytest.raises(ModelLoadError, match="differs from the expected"):
        load_weights(path, expected=tiny_config("canonical"))
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ModelLoadError, match="corrupt"):
        load_weights(corrupt)
    with pytest.raises(ModelLoadError, match="no model"):
        load_model("no-such-model")
    # Metadata that claims another architecture than the tensors hold.
    other = MultiHOF(tiny_config("canonical"))
    tensors = load_file(str(path))
    from safetensors.torch import save_file

    meta = {"format": "activehof-multihof", "schema_version": "1",
            "model_config": json.dumps({**json.loads(json.dumps(other.config.__dict__)),
                                        "f_hidden": [64]})}
    save_file(tensors, str(tmp_path / "bad.safetensors"), metadata=meta)
    with pytest.raises(ModelLoadError, match="do not fit their model config"):
        load_weights(tmp_path / "bad.safetensors")


# --- training, export, evaluation ------------------------------------------------------------

def _tensors(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(run / "model.safetensors"))


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(dataset_dir, tmp_path):
    # A constant learning rate: with the cosine schedule, extending a run changes its lr curve.
    const = {"lr_schedule": "constant"}
    full = train(dataset_dir, tmp_path / "full", "tiny", steps=3, overrides=const, progress=False)
    assert full.step == 3
    train(dataset_dir, tmp_path / "part", "tiny", steps=2, overrides=const, progress=False)
    resumed = train(dataset_dir, tmp_path / "part", steps=3, resume=True, progress=False)
    assert resumed.step == 3
    a, b = _tensors(tmp_path / "full"), _tensors(tmp_path / "part")
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name
    rows = [json.loads(r) for r in (tmp_path / "part" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 1, 2]
    with pytest.raises(ValueError, match="--resume"):
        train(dataset_dir, tmp_path / "full", preset="tiny", steps=1, progress=False)


def test_warm_start_begins_from_the_init_weights_and_keeps_their_architecture(dataset_dir,
                                                                              tmp_path):
    base = train(dataset_dir, tmp_path / "base", "tiny", steps=2, progress=False).run
    # The `fast` preset's network is larger: a warm start keeps the init model's architecture
    # and takes only the training recipe (and here a new image size) from the preset.
    tuned = train(dataset_dir, tmp_path / "tuned", "fast", steps=1, progress=False, init=base,
                  overrides={"lr": 1e-9, "batch_size": 2, "image_size": 40}).run
    saved = json.loads((tuned / "config.json").read_text())
    assert saved["model"]["f_hidden"] == [32] and saved["model"]["image_size"] == 40
    assert saved["train"]["n_points"] == 512  # fast's recipe
    assert saved["init"]["sha256"] == sha256_file(base / "model.safetensors")
    (tmp_path / "weights").mkdir()
    info = export_model(tuned, "tuned", weights_dir=tmp_path / "weights", card_dir=tmp_path)
    assert info["init"] == saved["init"]
    assert "fine-tuned from" in (tmp_path / "model-card-tuned.md").read_text()
    a, b = _tensors(base), _tensors(tuned)
    assert a.keys() == b.keys()
    for name in a:
        if "running_" not in name and "num_batches" not in name:  # BatchNorm statistics move
            torch.testing.assert_close(a[name], b[name], atol=1e-6, rtol=0, msg=name)
    with pytest.raises(ValueError, match="--encoder resnet34 cannot change a warm-started"):
        train(dataset_dir, tmp_path / "bad", "tiny", steps=1, progress=False, init=base,
              overrides={"encoder": "resnet34"})
    with pytest.raises(ModelLoadError, match="no model"):
        train(dataset_dir, tmp_path / "bad", "tiny", steps=1, progress=False,
              init=tmp_path / "missing")


def test_train_and_eval_cli(dataset_dir, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--data", str(dataset_dir), "--out", str(run), "--config", "tiny",
                 "--steps", "2", "--points", "96", "--max-views", "3", "--no-progress",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["step"] == 2 and summary["samples_per_s"] > 0
    recipe = json.loads((run / "config.json").read_text())["train"]
    assert recipe["n_points"] == recipe["n_target"] == 96  # --points sets both
    assert recipe["max_views"] == 3
    for name in ("config.json", "log.jsonl", "loss.png", "state.json", "model.safetensors"):
        assert (run / name).is_file(), name
    assert main(["eval", "recon", "--model", str(run), "--data", str(dataset_dir),
                 "--views", "1..2", "--points", "200", "--out", str(tmp_path / "ev"),
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result["per_k"]) == {"1", "2"} and result["objects"] == 2
    for stats in result["per_k"].values():
        assert {"iou", "iou_std", "chamfer_l1", "chamfer_l2", "fscore"} <= set(stats)
        assert 0 <= stats["iou"] <= 1 and stats["chamfer_l1"] > 0
    # A perfect reconstruction (the true surface resampled) bounds what a model can score.
    ceiling = result["ceiling"]
    assert ceiling["n"] == 2 and ceiling["chamfer_l1"] < min(
        stats["chamfer_l1"] for stats in result["per_k"].values())
    assert ceiling["fscore"] > max(stats["fscore"] for stats in result["per_k"].values())
    assert (tmp_path / "ev" / "summary.md").read_text().startswith("| k |")
    assert "ceiling" in (tmp_path / "ev" / "summary.md").read_text()
    # Corrected by the views' depth, the (barely trained) prediction gets much closer; kept
    # inside the masks' visual hull, the blob loses its points off the object.
    for correction in ("depth", "hull"):
        assert main(["eval", "recon", "--model", str(run), "--data", str(dataset_dir),
                     "--views", "1..2", "--points", "200", f"--{correction}", "--json"]) == 0
        fused = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert fused["correction"] == correction
        for k in ("1", "2"):
            assert fused["per_k"][k]["chamfer_l1"] < result["per_k"][k]["chamfer_l1"]
    assert main(["eval", "recon", "--model", str(run), "--data", str(dataset_dir),
                 "--hull", "--depth"]) == 2  # one correction at a time
    figure = tmp_path / "recon.png"
    assert main(["eval", "figure", "--model", str(run), "--data", str(dataset_dir),
                 "--objects", "2", "--views", "2", "--out", str(figure)]) == 0
    from PIL import Image

    assert Image.open(figure).size[0] > 400  # 2 inputs + predicted + true, per row
    assert main(["eval", "figure", "--model", str(run), "--data", str(dataset_dir),
                 "--objects", "1", "--views", "2", "--depth", "--out", str(figure)]) == 0
    assert main(["eval", "figure", "--data", str(dataset_dir)]) == 2  # --out is required

    info = export_model(run, "unit", weights_dir=tmp_path / "weights", card_dir=tmp_path)
    shipped = tmp_path / "weights" / "unit.safetensors"
    assert info["sha256"] and (tmp_path / "model-card-unit.md").is_file()
    assert all(t.dtype in (torch.float16, torch.int64) for t in load_file(str(shipped)).values())
    model, cfg = load_model(shipped, device="cpu")
    assert cfg.mode == "pose-aware" and Dataset(dataset_dir).intrinsics.width == 32
    data = bytearray(shipped.read_bytes())
    data[-10] ^= 0xFF  # flip a bit inside a tensor: only the checksum notices
    shipped.write_bytes(bytes(data))
    with pytest.raises(ModelLoadError, match="checksum"):
        load_model(shipped)


def _train_losses(dataset_dir: Path, run: Path, launcher: list[str]) -> list[float]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([*launcher, "-m", "activehof.cli", "train", "--data", str(dataset_dir),
                    "--out", str(run), "--config", "tiny", "--steps", "6", "--batch-size", "4",
                    "--threads", "1", "--no-progress"], check=True, env=env, timeout=300,
                   capture_output=True)
    rows = [json.loads(r) for r in (run / "log.jsonl").read_text().splitlines()]
    return [r["loss"] for r in rows if "loss" in r]


def test_two_process_ddp_on_gloo_follows_the_single_process_loss_curve(dataset_dir, tmp_path):
    """torchrun with 2 CPU processes (gloo): each rank takes half of every batch and DDP
    averages the gradients, so the logged loss (averaged over the ranks) follows the 1-process
    run; only BatchNorm's per-rank batch statistics differ."""
    with socket.socket() as s:  # a free port for the rendezvous
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    one = _train_losses(dataset_dir, tmp_path / "one", [sys.executable])
    two = _train_losses(dataset_dir, tmp_path / "two", [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
        "--master_addr", "127.0.0.1", "--master_port", str(port)])
    assert len(one) == len(two) == 6
    rel = np.abs(np.array(two) - np.array(one)) / np.array(one)
    print("relative loss difference per step:", np.round(rel, 4))
    assert rel.max() < 0.05, rel  # measured: at most 0.020 over these 6 steps


def test_sampler_draws_k_in_one_to_max_views():
    preset = get_preset("tiny")
    train = replace(preset.train, max_views=6, n_points=8, n_target=8)
    objects = [ObjectSamples(f"o{i}", torch.zeros(10, 3, 8, 8, dtype=torch.uint8),
                             np.repeat(np.eye(4)[None], 10, axis=0),
                             np.zeros((20, 3), np.float32)) for i in range(2)]
    sampler = KViewSampler(objects, train, preset.model, augment=False)
    rng = np.random.default_rng(0)
    ks = [int(sampler.batch([0, 1], rng).valid.sum(1).max()) for _ in range(60)]
    assert set(ks) <= set(range(1, 7)) and max(ks) == 6
