"""The Multi-HOF network: per-image codes, max-pooling, a hypernetwork and the mapping MLP.

g1 (a ResNet) maps each masked RGB image to a code z_i (512); the codes of a view set are
max-pooled element-wise into z_*; g2 maps z_* to the parameters theta of a small MLP
f_theta: R^3 -> R^3; the reconstruction is {f_theta(x) : x uniform in the unit ball}.

In ``pose-aware`` mode each z_i is first conditioned on its camera pose, expressed relative to
a yaw-reference frame of the view set (:func:`reference_yaw`), and f_theta predicts in that
frame; the points are rotated back to the world. Rotating a whole scene about world z thus
rotates the prediction exactly (yaw equivariance by construction), and pooling stays
order-invariant.
"""

from __future__ import annotations

import math

import torch
import torchvision
from torch import nn

from activehof.model.config import ModelConfig

# ImageNet statistics: a conventional input normalisation, even though g1 is trained from scratch.
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)
POSE_FEATURES = 12  # rotation (9) + camera centre in output units (3)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _output_layer(mlp: nn.Sequential) -> nn.Linear:
    """The last layer of an :func:`_mlp` (a Linear layer: the ReLUs are between layers)."""
    layer = mlp[-1]
    if not isinstance(layer, nn.Linear):
        raise TypeError(f"the MLP ends in {type(layer).__name__}, not a Linear layer")
    return layer


def rotation_z(yaw: torch.Tensor) -> torch.Tensor:
    """(...,) angles in radians -> (..., 3, 3) rotations about +z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    return torch.stack([c, -s, zero, s, c, zero, zero, zero, one], -1).reshape(*yaw.shape, 3, 3)


def reference_yaw(camera_to_world: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Yaw of the reference frame of each view set, (B,).

    camera_to_world: (B, K, 4, 4); valid: (B, K) bool. Each camera's yaw is the heading of its
    image x axis (horizontal for every look-at camera); the reference is their circular mean,
    so it rotates with the scene and ignores the order of the views. Where the mean is undefined
    (headings that cancel, e.g. two opposite cameras) the first valid view's heading is used.
    """
    x_axis = camera_to_world[..., :2, 0]  # (B, K, 2)
    heading = x_axis / x_axis.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    heading = heading * valid[..., None]
    total = heading.sum(1)  # (B, 2)
    first = heading[torch.arange(len(valid)), valid.float().argmax(1)]
    weak = total.norm(dim=-1) < 1e-4 * valid.sum(1).clamp_min(1)
    total = torch.where(weak[:, None], first, total)
    return torch.atan2(total[:, 1], total[:, 0])


class MultiHOF(nn.Module):
    """Multi-view Higher Order Function network (see the module docstring)."""

    mean: torch.Tensor
    """(1, 3, 1, 1) input normalisation mean (a non-persistent buffer)."""
    std: torch.Tensor
    """(1, 3, 1, 1) input normalisation std (a non-persistent buffer)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        c = config.code_dim
        backbone = getattr(torchvision.models, config.encoder)(weights=None)
        backbone.fc = nn.Identity()
        self.encoder = backbone
        self._memory_format = torch.contiguous_format
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)
        if config.mode == "pose-aware":
            self.pose_mlp = _mlp([c + POSE_FEATURES, config.pose_hidden, c])
        sizes = [3, *config.f_hidden, 3]
        self.f_shapes = [(sizes[i], sizes[i + 1]) for i in range(len(sizes) - 1)]
        self.n_theta = sum(i * o + o for i, o in self.f_shapes)
        self.g2 = _mlp([c, *config.g2_hidden, self.n_theta])
        # theta = theta0 + g2(z): theta0 is a learned base function (nn.Linear's default init);
        # g2 starts small so that training begins from one shared smooth blob.
        self.theta0 = nn.Parameter(self._init_theta())
        head = _output_layer(self.g2)
        with torch.no_grad():
            head.weight.mul_(0.1)
            head.bias.zero_()

    def _init_theta(self) -> torch.Tensor:
        parts = []
        for fan_in, fan_out in self.f_shapes:
            bound = 1.0 / math.sqrt(fan_in)
            parts.append(torch.empty(fan_in * fan_out).uniform_(-bound, bound))
            parts.append(torch.empty(fan_out).uniform_(-bound, bound))
        return torch.cat(parts)

    def use_channels_last(self, enabled: bool = True) -> MultiHOF:
        """Run g1 in the channels-last memory format (same result, faster convolutions with
        oneDNN on CPUs and on tensor-core GPUs)."""
        fmt = torch.channels_last if enabled else torch.contiguous_format
        self.encoder.to(memory_format=fmt)
        self._memory_format = fmt
        return self

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """g1: (M, 3, S, S) float images in [0, 1] (masked, black background) -> (M, 512)."""
        x = (images - self.mean) / self.std
        return self.encoder(x.contiguous(memory_format=self._memory_format))

    def _condition(self, codes: torch.Tensor, camera_to_world: torch.Tensor,
                   yaw: torch.Tensor) -> torch.Tensor:
        """Pose-conditioned codes (B, K, C) from codes (B, K, C) and poses (B, K, 4, 4)."""
        r_inv = rotation_z(-yaw)[:, None]  # (B, 1, 3, 3)
        rot = r_inv @ camera_to_world[..., :3, :3]
        centre = (r_inv @ camera_to_world[..., :3, 3:])[..., 0] / self.config.output_scale_m
        pose = torch.cat([rot.flatten(-2), centre], -1)
        return self.pose_mlp(torch.cat([codes, pose], -1))

    def pooled_code(self, codes: torch.Tensor, camera_to_world: torch.Tensor,
                    valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Max-pool per-view codes into one code per view set.

        codes: (B, K, C); camera_to_world: (B, K, 4, 4); valid: (B, K) bool (False = padding).
        Returns (z_* (B, C), yaw (B,) of the frame f_theta predicts in; zeros in canonical mode).
        """
        if not bool(valid.any(1).all()):
            raise ValueError("every view set needs at least one valid view")
        camera_to_world = camera_to_world.to(codes.dtype)
        if self.config.mode == "pose-aware":
            yaw = reference_yaw(camera_to_world, valid)
            codes = self._condition(codes, camera_to_world, yaw)
        else:
            yaw = torch.zeros(len(codes), dtype=codes.dtype, device=codes.device)
        pooled = codes.masked_fill(~valid[..., None], float("-inf")).amax(1)
        return pooled, yaw

    def theta(self, pooled: torch.Tensor) -> torch.Tensor:
        """g2: (B, C) -> (B, |theta|)."""
        return self.theta0 + self.g2(pooled)

    def apply_f(self, theta: torch.Tensor, x: torch.Tensor, chunk: int = 2048,
                hidden: bool = False) -> torch.Tensor:
        """f_theta batched with bmm: theta (B, |theta|), x (B, N, 3) -> (B, N, 3) output units.

        Points go through in chunks of ``chunk``: the (B, chunk, hidden) activations stay in
        cache (8192 points: 17-30 ms instead of 31-43 ms on 2 CPU cores). hidden: return the
        features (B, N, f_hidden[-1]) that enter the output layer instead (a fit that moves
        only that layer computes them once, planning/fitted_belief.py).
        """
        if x.shape[1] > chunk:
            return torch.cat([self.apply_f(theta, x[:, i:i + chunk], chunk, hidden)
                              for i in range(0, x.shape[1], chunk)], dim=1)
        h, offset = x, 0
        for li, (fan_in, fan_out) in enumerate(self.f_shapes):
            if hidden and li == len(self.f_shapes) - 1:
                return h
            w = theta[:, offset:offset + fan_in * fan_out].view(-1, fan_in, fan_out)
            offset += fan_in * fan_out
            b = theta[:, offset:offset + fan_out].unsqueeze(1)
            offset += fan_out
            h = torch.baddbmm(b, h, w)
            if li < len(self.f_shapes) - 1:
                h = torch.relu(h)
        return h

    def to_world(self, points: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        """f_theta outputs (B, N, 3) in its frame and units -> world frame, metres."""
        offset = torch.tensor(self.config.output_offset_m, dtype=points.dtype,
                              device=points.device)
        rot = rotation_z(yaw.to(points.dtype))  # (B, 3, 3)
        return (points * self.config.output_scale_m) @ rot.transpose(1, 2) + offset

    def decode(self, codes: torch.Tensor, camera_to_world: torch.Tensor, valid: torch.Tensor,
               x: torch.Tensor) -> torch.Tensor:
        """Codes (B, K, C) of view sets + unit-ball points x (B, N, 3) -> world points (B, N, 3).

        Always computed in fp32, also under autocast: theta and the points are the output, bf16's
        8-bit mantissa would quantise them (~1 mm), and bf16 was no faster here (measured in
        `benchmarks/train_step.py`: the decoder is memory-bound).
        """
        if torch.is_autocast_enabled(codes.device.type):
            with torch.autocast(codes.device.type, enabled=False):
                return self.decode(codes.float(), camera_to_world, valid, x)
        pooled, yaw = self.pooled_code(codes, camera_to_world, valid)
        return self.to_world(self.apply_f(self.theta(pooled), x), yaw)

    def forward(self, images: torch.Tensor, camera_to_world: torch.Tensor, valid: torch.Tensor,
                x: torch.Tensor) -> torch.Tensor:
        """Reconstruct view sets.

        images: (B, K, 3, S, S) float in [0, 1]; camera_to_world: (B, K, 4, 4); valid: (B, K)
        bool, False for padding views (only valid views go through the encoder); x: (B, N, 3)
        points in the unit ball. Returns (B, N, 3) world points in metres.
        """
        b, k = valid.shape
        flat = self.encode(images[valid])
        codes = flat.new_zeros(b, k, flat.shape[-1])
        codes[valid] = flat
        return self.decode(codes, camera_to_world, valid, x)


def sample_unit_ball(batch: int, n: int, generator: torch.Generator | None = None,
                     device: torch.device | str = "cpu",
                     dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(batch, n, 3) points uniform in the unit ball, drawn on the CPU in ``dtype``.

    float64 draws are the same on every CPU; float32 ones differ by an ulp between CPU kernels
    (AVX2, AVX-512), since torch vectorises float32 randn, norm and pow by the CPU found.
    """
    d = torch.randn(batch, n, 3, generator=generator, dtype=dtype)
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    r = torch.rand(batch, n, 1, generator=generator, dtype=dtype) ** (1.0 / 3.0)
    return (d * r).to(device)
