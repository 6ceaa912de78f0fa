"""activehof.model: the Multi-HOF multi-view reconstruction network (docs/model.md).

Planners use :class:`Predictor` (``load_predictor("default")``): add observations, sample the
predicted surface in the world frame. Names are imported on first use, so that importing the
configuration (e.g. for the CLI's presets) does not load PyTorch.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "ModelLoadError": "checkpoint",
    "PRESETS": "config", "ModelConfig": "config", "TrainConfig": "config", "get_preset": "config",
    "MultiHOF": "network",
    "Predictor": "predictor", "load_model": "predictor", "load_predictor": "predictor",
    "shipped_models": "predictor",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'activehof.model' has no attribute {name!r}")
    return getattr(importlib.import_module(f"activehof.model.{_WHERE[name]}"), name)
