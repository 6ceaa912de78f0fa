"""activehof.model: the Multi-HOF multi-view reconstruction network (docs/model.md).

Planners use :class:`Predictor` (``load_predictor("default")``): add observations, sample the
predicted surface in the world frame.
"""

from activehof.model.checkpoint import ModelLoadError
from activehof.model.config import PRESETS, ModelConfig, TrainConfig, get_preset
from activehof.model.network import MultiHOF
from activehof.model.predictor import Predictor, load_model, load_predictor, shipped_models

__all__ = [
    "PRESETS",
    "ModelConfig",
    "ModelLoadError",
    "MultiHOF",
    "Predictor",
    "TrainConfig",
    "get_preset",
    "load_model",
    "load_predictor",
    "shipped_models",
]
