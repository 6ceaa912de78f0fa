"""The regressors of the calibrated stop: maps from named evidence features to a number.

Two kinds, both kept as plain JSON in a calibration file (no pickle: a calibration file is
data, read with :func:`regressor_from_dict`) and evaluated with numpy alone:

* :class:`LinearModel`: an intercept plus one coefficient per feature;
* :class:`TreeEnsemble`: scikit-learn's gradient boosting (:func:`fit_trees`; squared error or
  a quantile loss) flattened into its trees' arrays, which :meth:`TreeEnsemble.predict` walks
  for every tree at once. It lets the estimate bend where a fixed basis cannot: grow with the
  views taken after the own estimate has saturated, say.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TREES = 100
"""Boosting rounds of :func:`fit_trees`."""
TREE_DEPTH = 2
"""Depth of each tree: feature pairs interact, no more (a few hundred steps to fit on)."""
LEARNING_RATE = 0.05
MIN_LEAF = 10
"""Fewest training steps in a leaf, so that no leaf follows one episode."""


def _rows(x: np.ndarray, width: int) -> np.ndarray:
    """x as (n, width) float rows (one row where x is one 1-D row)."""
    rows = np.asarray(x, float)
    rows = rows[None, :] if rows.ndim == 1 else rows
    if rows.ndim != 2 or rows.shape[1] != width:
        raise ValueError(f"expected rows of {width} features, got an array of shape {rows.shape}")
    return rows


@dataclass(frozen=True)
class LinearModel:
    """y = coefficients[0] + sum_i coefficients[i + 1] * x[features[i]]."""

    features: tuple[str, ...]
    coefficients: tuple[float, ...]
    """The intercept, then one per feature."""

    def __post_init__(self) -> None:
        if len(self.coefficients) != len(self.features) + 1:
            raise ValueError(f"a linear model of {len(self.features)} features needs "
                             f"{len(self.features) + 1} coefficients, got {len(self.coefficients)}")

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(n,) predictions for rows x (n, len(features))."""
        coef = np.asarray(self.coefficients, float)
        out: np.ndarray = coef[0] + _rows(x, len(self.features)) @ coef[1:]
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "linear", "features": list(self.features),
                "coefficients": list(self.coefficients)}


@dataclass(frozen=True)
class TreeEnsemble:
    """offset + the sum of the trees' leaf values (learning rate included) for each row.

    Tree t's node i splits on feature ``feature[t][i]`` (-1: a leaf): rows with
    x <= ``threshold[t][i]`` go to node ``left[t][i]``, the others to ``right[t][i]``; inputs are
    compared in float32, as scikit-learn's trees do, so the predictions are the fitted model's.
    """

    features: tuple[str, ...]
    offset: float
    left: tuple[tuple[int, ...], ...]
    right: tuple[tuple[int, ...], ...]
    feature: tuple[tuple[int, ...], ...]
    threshold: tuple[tuple[float, ...], ...]
    value: tuple[tuple[float, ...], ...]
    _arrays: tuple[np.ndarray, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lists = (self.left, self.right, self.feature, self.threshold, self.value)
        if len({len(x) for x in lists}) != 1 or not self.left:
            raise ValueError("a tree ensemble needs as many trees (at least one) in each of "
                             "left, right, feature, threshold and value")
        width = max(len(t) for t in self.left)
        for t, tree in enumerate(zip(*lists, strict=True)):
            if len({len(x) for x in tree}) != 1:
                raise ValueError(f"tree {t}: its node arrays differ in length")
            nodes, feats = len(tree[0]), np.asarray(tree[2])
            children = np.asarray(tree[:2])
            if np.any(feats >= len(self.features)) or np.any(
                    (feats >= 0) & ((children.min(axis=0) <= 0) | (children.max(axis=0) >= nodes))):
                raise ValueError(f"tree {t}: a split names a feature or a node that is not there")

        def padded(rows: Sequence[Sequence[float]], dtype: type, fill: float) -> np.ndarray:
            out: np.ndarray = np.full((len(rows), width), fill, dtype)
            for i, row in enumerate(rows):
                out[i, :len(row)] = row
            return out

        object.__setattr__(self, "_arrays", (
            padded(self.left, np.int64, 0), padded(self.right, np.int64, 0),
            padded(self.feature, np.int64, -1), padded(self.threshold, np.float64, 0.0),
            padded(self.value, np.float64, 0.0)))

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(n,) predictions for rows x (n, len(features))."""
        left, right, feature, threshold, value = self._arrays
        rows = _rows(x, len(self.features)).astype(np.float32).astype(np.float64)
        trees = np.arange(len(left))[None, :]
        node = np.zeros((len(rows), len(left)), np.int64)
        index = np.arange(len(rows))[:, None]
        for _ in range(left.shape[1]):  # a tree is at most as deep as it has nodes
            split = feature[trees, node]
            if np.all(split < 0):
                break
            goes_left = rows[index, np.maximum(split, 0)] <= threshold[trees, node]
            child = np.where(goes_left, left[trees, node], right[trees, node])
            node = np.where(split < 0, node, child)
        out: np.ndarray = self.offset + value[trees, node].sum(axis=1)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "trees", "features": list(self.features), "offset": self.offset,
                "left": [list(t) for t in self.left], "right": [list(t) for t in self.right],
                "feature": [list(t) for t in self.feature],
                "threshold": [list(t) for t in self.threshold],
                "value": [list(t) for t in self.value]}


Regressor = LinearModel | TreeEnsemble


def regressor_from_dict(data: Mapping[str, Any]) -> Regressor:
    """The regressor a calibration file stores (ValueError/KeyError/TypeError: damaged)."""
    features = tuple(str(f) for f in data["features"])
    if data["kind"] == "linear":
        return LinearModel(features, tuple(float(v) for v in data["coefficients"]))
    if data["kind"] == "trees":
        def ints(key: str) -> tuple[tuple[int, ...], ...]:
            return tuple(tuple(int(v) for v in t) for t in data[key])

        def floats(key: str) -> tuple[tuple[float, ...], ...]:
            return tuple(tuple(float(v) for v in t) for t in data[key])

        return TreeEnsemble(features, float(data["offset"]), ints("left"), ints("right"),
                            ints("feature"), floats("threshold"), floats("value"))
    raise ValueError(f"unknown regressor kind {data['kind']!r} (linear, trees)")


def fit_trees(x: np.ndarray, y: np.ndarray, features: Sequence[str],
              quantile: float | None = None) -> TreeEnsemble:
    """Gradient-boosted trees (:data:`TREES` rounds of depth :data:`TREE_DEPTH`, fixed seed:
    the same data give the same model) of y (n,) on rows x (n, len(features)); the squared
    error, or with ``quantile`` in (0, 1) the pinball loss of that quantile."""
    from sklearn.ensemble import GradientBoostingRegressor

    loss: dict[str, Any] = ({"loss": "squared_error"} if quantile is None
                            else {"loss": "quantile", "alpha": quantile})
    model = GradientBoostingRegressor(n_estimators=TREES, max_depth=TREE_DEPTH,
                                      learning_rate=LEARNING_RATE, min_samples_leaf=MIN_LEAF,
                                      random_state=0, **loss).fit(x, y)
    trees = [est.tree_ for est in model.estimators_[:, 0]]
    rate = float(model.learning_rate)
    first = np.asarray(x[:1], float)
    offset = float(model.predict(first)[0]
                   - rate * sum(float(t.predict(first.astype(np.float32))[0, 0]) for t in trees))
    return TreeEnsemble(
        tuple(features), offset,
        tuple(tuple(int(v) for v in t.children_left) for t in trees),
        tuple(tuple(int(v) for v in t.children_right) for t in trees),
        tuple(tuple(int(v) if v >= 0 else -1 for v in t.feature) for t in trees),
        tuple(tuple(float(v) for v in t.threshold) for t in trees),
        tuple(tuple(rate * float(v) for v in t.value[:, 0, 0]) for t in trees))
