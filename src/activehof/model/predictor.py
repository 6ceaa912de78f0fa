"""Incremental multi-view reconstruction for planners: add observations, sample the surface.

``Predictor.add`` runs the image encoder once per observation and caches its code; ``sample``
pools the cached codes (max-pooling is cheap) and maps unit-ball points through f_theta.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.model.calibration import CoverageCalibration, calibration_path
from activehof.model.checkpoint import ModelLoadError, load_weights, sha256_file
from activehof.model.config import ModelConfig, model_config_from_dict
from activehof.model.device import resolve_device
from activehof.model.network import MultiHOF, sample_unit_ball
from activehof.model.torch_dataset import to_network_images

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def shipped_models() -> list[str]:
    """Names of the models shipped in ``activehof/model/weights``."""
    return sorted(p.stem for p in WEIGHTS_DIR.glob("*.safetensors"))


def _is_shipped_name(name_or_path: str | Path) -> bool:
    """A bare name (a str without a path separator or a leading dot) of a shipped model.

    Shipped names win over a same-named file or folder in the working directory, so that
    ``--model default`` means the same everywhere; ``./default`` (or a Path) is a path."""
    if not isinstance(name_or_path, str) or not name_or_path or name_or_path.startswith("."):
        return False
    if any(sep in name_or_path for sep in ("/", os.sep, os.altsep) if sep):
        return False
    return (WEIGHTS_DIR / f"{name_or_path}.safetensors").exists()


def _resolve(name_or_path: str | Path) -> tuple[Path, Path | None]:
    """(weights file, sidecar json or None) for a shipped name, a run folder or a file."""
    if _is_shipped_name(name_or_path):
        return (WEIGHTS_DIR / f"{name_or_path}.safetensors",
                WEIGHTS_DIR / f"{name_or_path}.json")
    path = Path(name_or_path)
    if path.is_dir():
        return path / "model.safetensors", None
    if path.suffix == ".json" and path.is_file():
        weights = path.with_suffix(".safetensors")
        hint = (f"pass {weights} (or the model's name)" if weights.exists()
                else "pass its .safetensors weights file or a run folder")
        raise ModelLoadError(f"{path} is a model's JSON sidecar card, not its weights; {hint}")
    if path.suffix == ".safetensors" or path.exists():
        card = path.with_suffix(".json")
        return path, card if card.exists() else None
    names = shipped_models()
    raise ModelLoadError(
        f"no model {str(name_or_path)!r}: not a file or run folder, and not a shipped model "
        f"(shipped: {names or 'none yet'}). Train one with `activehof train --data DIR --out RUN "
        f"--export NAME`, or pass a path to a .safetensors file or a run folder.")


def resolve_weights(name_or_path: str | Path) -> Path:
    """The weights file of a shipped model name, a run folder or a ``.safetensors`` file."""
    return _resolve(name_or_path)[0]


def load_model(name_or_path: str | Path = "default",
               device: str | None = None) -> tuple[MultiHOF, ModelConfig]:
    """A Multi-HOF network in eval mode on ``device`` (None/auto: cuda if available), + config.

    name_or_path: a shipped model name (``default``), a ``.safetensors`` file or a training run
    folder (its ``model.safetensors``). A shipped model's sidecar JSON must match its weights
    (sha256 and config); any mismatch or corruption raises :class:`ModelLoadError`.
    """
    weights, card = _resolve(name_or_path)
    expected = None
    if card is not None:
        try:
            info = json.loads(card.read_text())
            expected = model_config_from_dict(info["model_config"])
        except (ValueError, KeyError, TypeError) as exc:
            raise ModelLoadError(f"{card} is not a valid model card JSON ({exc})") from exc
        if weights.is_file() and info.get("sha256") not in (None, sha256_file(weights)):
            raise ModelLoadError(f"{weights} does not match the checksum in {card}: the file is "
                                 "corrupt or was replaced; re-export the model")
    model = load_weights(weights, expected=expected)
    model.to(resolve_device(device or "auto")).eval()
    return model, model.config


def load_predictor(name_or_path: str | Path = "default", device: str | None = None) -> Predictor:
    """A :class:`Predictor` for :func:`load_model`'s network, with the calibration of its
    planners' coverage estimates when one lies beside the weights
    (:func:`~activehof.model.calibration.calibration_path`; ``Predictor.calibration``)."""
    predictor = Predictor(load_model(name_or_path, device)[0])
    predictor.calibration = load_calibration(resolve_weights(name_or_path))
    return predictor


def model_calibration(name_or_path: str | Path) -> CoverageCalibration | None:
    """The calibration shipped beside a model's weights (None: there is none)."""
    return load_calibration(resolve_weights(name_or_path))


def load_calibration(weights: Path) -> CoverageCalibration | None:
    """The calibration beside a weights file (None: there is none). One fitted for other
    weights is refused: it would state a confidence it does not have."""
    path = calibration_path(weights)
    if not path.is_file():
        return None
    calibration = CoverageCalibration.load(path)
    if calibration.model != sha256_file(weights):
        raise ModelLoadError(f"{path} was fitted for other weights than {weights} (sha256 "
                             f"{calibration.model[:12]}...): refit it with `activehof calibrate "
                             f"--model {weights}`, or delete it to plan without a calibration")
    return calibration


class Predictor:
    """Multi-HOF reconstruction from a growing set of observations.

    >>> p = load_predictor("default"); p.add(obs); points = p.sample(2048)  # (2048, 3) metres

    The predictor computes in the model's dtype: float32 as loaded; a ``model.double()`` gives
    predictions that agree across CPUs to ~1e-15 (float32 kernels are chosen by the CPU, so
    their results differ by ~1e-7, which can move a point across a voxel boundary). The golden
    planning test uses that (issue 31).
    """

    def __init__(self, model: MultiHOF, device: str | None = None):
        self.model = model
        if device is not None:
            self.model.to(resolve_device(device))
        self.model.eval()
        first = next(model.parameters())
        self.device, self.dtype = first.device, first.dtype
        self.calibration: CoverageCalibration | None = None
        """The calibration of the planners' coverage estimates on this model (set by
        :func:`load_predictor` from the file beside the weights; None: none)."""
        self.reset()

    def reset(self, origin: np.ndarray | None = None) -> None:
        """Forget every observation; ``origin`` (3,): where in the world the object frame's
        origin lies (the point on the ground plane below the object's centre, see
        :attr:`~activehof.geometry.viewspace.ViewSpace.object_origin`; default the world
        origin, as for the training objects). Poses and predictions are translated by it, so
        the prediction follows the object anywhere in the world."""
        self._origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
        if self._origin.shape != (3,) or not np.all(np.isfinite(self._origin)):
            raise ValueError(f"origin must be 3 finite numbers, got {origin!r}")
        self._codes: list[torch.Tensor] = []
        self._poses: list[torch.Tensor] = []
        self._theta: tuple[torch.Tensor, torch.Tensor] | None = None

    @property
    def num_views(self) -> int:
        return len(self._codes)

    def add(self, obs: Observation) -> None:
        """Encode one observation (its masked RGB, cropped/resized like the training images).

        Raises :class:`~activehof.capture.sensor.EmptyMaskError` if the object is not in view.
        """
        require_object_in_view(obs)
        img = to_network_images(obs.masked_rgb[None], obs.intrinsics, self.model.config)
        with torch.no_grad():
            code = self.model.encode(img.to(self.device, self.dtype).div(255))[0]
        self._codes.append(code)
        pose = np.array(obs.camera_to_world, dtype=np.float64)
        pose[:3, 3] -= self._origin  # in float64 first: world coordinates may be large
        self._poses.append(torch.as_tensor(pose, dtype=self.dtype, device=self.device))
        self._theta = None

    @property
    def origin(self) -> np.ndarray:
        """(3,) where in the world the object frame's origin lies (set by :meth:`reset`)."""
        return self._origin.copy()

    @property
    def poses(self) -> list[torch.Tensor]:
        """The (4, 4) camera_to_world pose of every view added, object frame (origin removed)."""
        return list(self._poses)

    def pooled(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(z_* (1, C), yaw (1,)): the pooled code of the views so far and the yaw of the
        frame f_theta predicts in (what a test-time fit starts from, planning/fitted_belief)."""
        if not self._codes:
            raise ValueError("Predictor.sample needs at least one observation; call add() first")
        codes = torch.stack(self._codes)[None]
        poses = torch.stack(self._poses)[None]
        valid = torch.ones(1, len(self._codes), dtype=torch.bool, device=self.device)
        with torch.no_grad():
            return self.model.pooled_code(codes, poses, valid)

    def _pooled_theta(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self._theta is None:
            pooled, yaw = self.pooled()
            with torch.no_grad():
                self._theta = (self.model.theta(pooled), yaw)
        return self._theta

    def unit_ball(self, n: int, seed: int | None = 0) -> torch.Tensor:
        """(1, n, 3) the unit-ball points :meth:`sample` maps (same seed = same points)."""
        if n < 1:
            raise ValueError(f"n must be a positive number of points, got {n}")
        gen = torch.Generator()
        if seed is None:
            gen.seed()
        else:
            gen.manual_seed(int(seed))
        return sample_unit_ball(1, n, gen, self.device, self.dtype)

    def sample_theta(self, theta: torch.Tensor, yaw: torch.Tensor, n: int,
                     seed: int | None = 0) -> np.ndarray:
        """(n, 3) float64 world points of f_theta for a given theta (1, |theta|) and yaw (1,):
        :meth:`sample` with the network's theta, or a fitted one."""
        x = self.unit_ball(n, seed)
        with torch.no_grad():
            pts = self.model.to_world(self.model.apply_f(theta, x), yaw)[0]
        return pts.double().cpu().numpy() + self._origin

    def sample(self, n: int, seed: int | None = 0) -> np.ndarray:
        """(n, 3) float64 points on the predicted surface, world frame, metres.

        seed: seeds the unit-ball samples (same seed + same views = same points); None = random.
        """
        if n < 1:
            raise ValueError(f"n must be a positive number of points, got {n}")
        theta, yaw = self._pooled_theta()
        return self.sample_theta(theta, yaw, n, seed)

