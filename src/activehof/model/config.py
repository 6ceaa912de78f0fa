"""Configuration of the Multi-HOF network and its training, as plain dataclasses + presets.

Configs are saved as plain JSON (``dataclasses.asdict`` + :data:`SCHEMA_VERSION`) beside every
checkpoint and shipped model, never pickled.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

SCHEMA_VERSION = 1

ENCODERS = ("resnet18", "resnet34")
MODES = ("canonical", "pose-aware")
PRECISIONS = ("auto", "fp32", "bf16")
# Sane bounds, checked before a network is built: a weights file whose metadata asked for a
# 200000-pixel input or a 4e8-unit layer would otherwise make any loader try a giant allocation.
MAX_IMAGE_SIZE = 1024
"""Largest network input side in pixels (the paper's is 128)."""
MAX_LAYER_WIDTH = 16384
"""Widest hidden layer of g2, f_theta and the pose MLP (the shipped ones are 512-1024)."""


@dataclass
class ModelConfig:
    """The network: image encoder g1, max-pooling, hypernetwork g2 and mapping MLP f_theta."""

    encoder: str = "resnet18"
    """torchvision ResNet used as g1 (``resnet18`` or ``resnet34``); its 512-d pooled feature is
    the per-image code. Weights are always trained from scratch (never downloaded)."""
    image_size: int = 128
    """Network input size in pixels (square)."""
    fov_x_deg: float = 0.0
    """Horizontal field of view of the network's input image. 0 = take it from the training
    dataset's intrinsics (set by the trainer); observations are cropped to this field."""
    fov_y_deg: float = 0.0
    """Vertical field of view of the network's input image (see ``fov_x_deg``)."""
    mode: str = "canonical"
    """``canonical``: codes are pooled without poses (the paper; needs objects in a canonical
    orientation). ``pose-aware``: each code is conditioned on its camera pose, expressed in a
    yaw-reference frame of the view set, so that predictions follow the object at any yaw."""
    pose_hidden: int = 512
    """Hidden width of the pose-conditioning MLP (pose-aware mode)."""
    g2_hidden: tuple[int, ...] = (512,)
    """Hidden layer widths of g2 (pooled code -> theta)."""
    f_hidden: tuple[int, ...] = (1024,)
    """Hidden layer widths of f_theta: R^3 -> R^3 (HOF: one hidden layer of 1024)."""
    output_scale_m: float = 0.1
    """f_theta works in units of this many metres (objects are 0.07-0.32 m)."""
    output_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.08)
    """World point (metres) that f_theta's origin maps to at initialisation: objects stand on
    z = 0, centred in x/y, so their centre is near this height."""

    def __post_init__(self) -> None:
        self.g2_hidden = tuple(int(h) for h in self.g2_hidden)
        self.f_hidden = tuple(int(h) for h in self.f_hidden)
        if len(self.output_offset_m) != 3:
            raise ValueError(f"output_offset_m must be a point (x, y, z) in metres, got "
                             f"{self.output_offset_m!r}")
        x, y, z = (float(v) for v in self.output_offset_m)
        self.output_offset_m = (x, y, z)
        if self.encoder not in ENCODERS:
            raise ValueError(f"unknown encoder {self.encoder!r}; choose one of {ENCODERS}")
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; choose one of {MODES}")
        if not 16 <= self.image_size <= MAX_IMAGE_SIZE:
            raise ValueError(f"image_size must be 16 to {MAX_IMAGE_SIZE} pixels, got "
                             f"{self.image_size}")
        if not self.f_hidden or min(self.f_hidden) < 1:
            raise ValueError("f_hidden needs at least one positive layer width")
        for name in ("g2_hidden", "f_hidden"):
            widths = getattr(self, name)
            if len(widths) > 8 or any(not 1 <= w <= MAX_LAYER_WIDTH for w in widths):
                raise ValueError(f"{name} must be at most 8 layers of 1 to {MAX_LAYER_WIDTH} "
                                 f"units, got {widths}")
        if not 1 <= self.pose_hidden <= MAX_LAYER_WIDTH:
            raise ValueError(f"pose_hidden must be 1 to {MAX_LAYER_WIDTH} units, got "
                             f"{self.pose_hidden}")
        if not 0 < self.output_scale_m < float("inf"):
            raise ValueError(f"output_scale_m must be positive, got {self.output_scale_m}")
        if not all(abs(v) < float("inf") for v in self.output_offset_m):
            raise ValueError(f"output_offset_m must be finite, got {self.output_offset_m}")

    @property
    def code_dim(self) -> int:
        """Size c of each image code (the ResNet-18/34 feature)."""
        return 512


@dataclass
class TrainConfig:
    """Optimisation, sampling and augmentation."""

    batch_size: int = 16
    """Objects per step; each gets its own random k."""
    max_views: int = 4
    """k is drawn uniformly from 1..max_views per sample (the paper trains with k <= 4)."""
    n_points: int = 1024
    """Points sampled in the unit ball per sample (prediction size during training)."""
    n_target: int = 1024
    """Ground-truth surface points per sample for the Chamfer loss."""
    lr: float = 3e-4
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    lr_schedule: str = "cosine"
    """``cosine`` (to 10% of lr at the last step) or ``constant``."""
    warmup_steps: int = 0
    """Linear learning-rate warm-up over the first steps (Adam's first updates from a fresh
    state are large: without it the loss rises tenfold at step 2)."""
    steps: int = 2000
    """Optimisation steps (an epoch = ceil(train objects / batch_size) steps)."""
    val_every: int = 200
    """Validate (and checkpoint) every this many steps, and at the end."""
    val_fraction: float = 0.1
    """Fraction of the train split held out for validation (at least one object when >= 5)."""
    color_jitter: float = 0.2
    """Brightness/contrast/saturation jitter amplitude (0 = off)."""
    scale_jitter: float = 0.05
    """Random zoom of each image by a factor in [1 - s, 1 + s] (0 = off)."""
    shift_jitter: float = 0.03
    """Random image shift by up to this fraction of the image size (0 = off)."""
    real_augment: float = 0.0
    """Strength in [0, 1] of the augmentation toward real photographs: exposure, white balance,
    shading, blur, noise and mask errors (:mod:`activehof.model.photo_augment`); 0 = off."""
    yaw_augment: bool | None = None
    """Rotate whole scenes (points and poses) about world z by a random angle. None = on in
    pose-aware mode, off in canonical mode (where it would destroy the canonical frame)."""
    seed: int = 0
    """Seed of every random choice; a run is a deterministic function of it."""
    precision: str = "auto"
    """``bf16``: the network runs under bfloat16 autocast (the loss and the optimizer stay in
    fp32); ``fp32``: no autocast; ``auto``: bf16 where the hardware has native bf16 (a CPU with
    AMX/AVX-512 bf16, a CUDA GPU that supports it), else fp32."""
    channels_last: bool = True
    """Run the image encoder in the channels-last memory format (faster convolutions on CPUs
    with oneDNN and on tensor-core GPUs; the result is the same)."""
    prefetch: bool = True
    """Build the next batch in a background thread while the current step computes."""

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(f"unknown precision {self.precision!r}; choose one of {PRECISIONS}")
        if not 0.0 <= self.real_augment <= 1.0:
            raise ValueError(f"real_augment must be a strength in [0, 1], got "
                             f"{self.real_augment}")


@dataclass
class Preset:
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def _preset(model: dict, train: dict) -> Preset:
    return Preset(ModelConfig(**model), TrainConfig(**train))


PRESETS: dict[str, dict[str, dict]] = {
    # CPU-practical default: ResNet-18 at 96 px, pose-aware (works at any yaw).
    "default": {"model": {"encoder": "resnet18", "image_size": 96, "mode": "pose-aware"},
                "train": {}},
    # As in the paper: ResNet-34, 128 px, canonical pooling, HOF's 1x1024 mapping MLP.
    "paper": {"model": {"encoder": "resnet34", "image_size": 128, "mode": "canonical"},
              "train": {}},
    # The paper's network with pose-aware pooling (for a GPU).
    "paper-pose": {"model": {"encoder": "resnet34", "image_size": 128, "mode": "pose-aware"},
                   "train": {}},
    # The shipped model's recipe (docs/model.md): the `fast` network, larger batches of fewer
    # points (the optimizer step and the encoder's fixed cost amortised), a warm-up; CPU-sized.
    "cpu-long": {"model": {"encoder": "resnet18", "image_size": 64, "mode": "pose-aware"},
                 "train": {"batch_size": 32, "n_points": 512, "n_target": 512,
                           "warmup_steps": 300, "val_every": 500, "val_fraction": 0.05}},
    # Fine-tuning `cpu-long` to sharper surfaces (`--init default`): 4x the points per sample.
    # With 512 points the Chamfer loss cannot place points more precisely than their spacing:
    # theta fitted directly reaches IoU 0.60 / F-score 0.53 with 512 points per step and
    # 0.69 / 0.72 with 2048 (benchmarks/f_theta_capacity.py, docs/model.md). The peak lr is a
    # fine-tune's: from `default`, the loss rose by half once the lr passed ~6e-5.
    "cpu-dense": {"model": {"encoder": "resnet18", "image_size": 64, "mode": "pose-aware"},
                  "train": {"batch_size": 16, "n_points": 2048, "n_target": 2048, "lr": 5e-5,
                            "warmup_steps": 100, "val_every": 500, "val_fraction": 0.05}},
    # Fast CPU runs and experiments: 64 px, smaller batches.
    "fast": {"model": {"encoder": "resnet18", "image_size": 64, "mode": "pose-aware"},
             "train": {"batch_size": 8, "n_points": 512, "n_target": 512}},
    # Unit tests: tiny images and MLPs.
    "tiny": {"model": {"encoder": "resnet18", "image_size": 32, "mode": "pose-aware",
                       "pose_hidden": 32, "g2_hidden": (32,), "f_hidden": (32,)},
             "train": {"batch_size": 2, "n_points": 64, "n_target": 64, "steps": 2,
                       "val_every": 1}},
}


def get_preset(name: str) -> Preset:
    """A fresh copy of the named preset (see :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    p = PRESETS[name]
    return _preset(p["model"], p["train"])


def model_config_from_dict(data: dict) -> ModelConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`ModelConfig`, rejecting unknown fields."""
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"model config has unknown fields {sorted(unknown)} (written by a newer "
                         "activehof?)")
    return ModelConfig(**data)


def train_config_from_dict(data: dict) -> TrainConfig:
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"train config has unknown fields {sorted(unknown)}")
    return TrainConfig(**data)


def read_run_config(run: str | Path) -> dict:
    """A training run's ``config.json`` with its structure checked — ``model`` and ``train``
    objects, and ``init``, ``preset``, ``data``, ``train_ids``, ``val_ids`` of the right kinds
    where present — so that a damaged file raises ``CorruptFileError`` naming the file and the
    field, not a KeyError."""
    from activehof.io import CorruptFileError, read_json
    from activehof.schema import Node

    path = Path(run) / "config.json"
    doc = Node(read_json(path, "training run config"), path, "", CorruptFileError,
               "the training run config is damaged: restore it, or train into a new --out")
    doc.field("model").mapping()
    doc.field("train").mapping()
    if doc.has("init"):
        doc.field("init").mapping()
    for name in ("preset", "data"):
        if doc.has(name):
            doc.field(name).text()
    for name in ("train_ids", "val_ids"):
        if doc.has(name):
            doc.field(name).items(min_len=0)
    return doc.mapping()
