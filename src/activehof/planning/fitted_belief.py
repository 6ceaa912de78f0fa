"""The fitted belief: the Multi-HOF prediction refined to the images after every view.

:class:`FittedPredictor` wraps a :class:`~activehof.model.Predictor` and, when the predictor is
asked for points after a new image, fits the prediction to every image so far for a few dozen
gradient steps (:mod:`activehof.reconstruction.fitting`: projected points inside every mask and
covering it, through the measured depth when read). It keeps the predictor's interface
(:class:`~activehof.planning.belief.PredictorLike`), so every belief built on a predictor
(the prediction of Algorithm 1, the hull and the depth-corrected shape) and so every planner
can plan on the fitted prediction; :class:`FittedBelief` is Algorithm 1's belief on it.

What is moved (``FitConfig.target``):

* ``"code"``: the pooled code z_*, mapped through g2 to theta (the fit stays on the shapes the
  hypernetwork can express);
* ``"theta"``: all of f_theta's parameters;
* ``"output"``: only f_theta's output layer (a linear map of its hidden features).

A predictor that is not a Multi-HOF network (the planner checks' stand-ins) has nothing to fit;
its points pass through unchanged.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree

from activehof.capture.sensor import Observation
from activehof.model.network import MultiHOF, rotation_z
from activehof.model.predictor import Predictor
from activehof.planning.belief import PointVisibility, PredictionBelief, PredictorLike
from activehof.reconstruction.fitting import FitConfig, FitResult, ViewTargets, fit, view_targets


@dataclass
class FitRecord:
    """One fit: after how many views, its loss before and after, its cost, the Adam steps it
    took and whether it was warm-started from the last fit's offset."""

    views: int
    loss_before: float
    loss_after: float
    seconds: float
    steps: int = 0
    warm: bool = False
    cpu_seconds: float = 0.0


class FittedPredictor:
    """A predictor whose samples come from the prediction fitted to every image so far.

    The fit runs once per new image (on the first :meth:`sample` after :meth:`add`) from the
    network's output for all the images. The first fit after :meth:`reset` is cold (a zero
    offset, ``FitConfig.steps`` steps); with ``FitConfig.warm_steps`` each later one starts from
    the last fit's offset (turned with the frame f_theta predicts in, whose yaw follows the
    views) and takes that many steps: what the masks showed before is not fitted again from
    nothing. ``records`` lists every fit made since :meth:`reset` (the benchmark reads it).
    """

    def __init__(self, predictor: PredictorLike, config: FitConfig | None = None):
        self.predictor, self.config = predictor, config or FitConfig()
        self.records: list[FitRecord] = []
        self._views: list[ViewTargets] = []
        self._observations: list[Observation] = []
        self._fitted: tuple[torch.Tensor, torch.Tensor] | None = None
        self._final: tuple[torch.Tensor, torch.Tensor] | None = None  # the final fit's theta, yaw
        self._offset: tuple[torch.Tensor, torch.Tensor] | None = None  # last (delta, yaw)
        self._moments: dict[str, torch.Tensor] = {}  # Adam's state at the end of the last fit
        # The last fit's move in point space: the network's points then (object frame, N x 3)
        # and how the fit moved each (the "points" warm carry starts from it).
        self._moved: tuple[torch.Tensor, torch.Tensor] | None = None

    @property
    def num_views(self) -> int:
        return self.predictor.num_views

    @property
    def offset(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(the offset of the moved parameters, the yaw (1,) of the frame it was fitted in) of
        the last fit (None: no fit since :meth:`reset`); the next fit starts from it."""
        return self._offset

    @property
    def fits(self) -> bool:
        """Whether there is a network to fit (else :meth:`sample` passes points through)."""
        return isinstance(self.predictor, Predictor) and self.config.steps > 0

    def reset(self, origin: np.ndarray | None = None) -> None:
        self.predictor.reset(origin=origin)
        self.records, self._views, self._observations, self._fitted = [], [], [], None
        self._final = None
        self._offset, self._moments, self._moved = None, {}, None

    def add(self, observation: Observation) -> None:
        self.predictor.add(observation)
        self._observations.append(observation)
        self._fitted, self._final = None, None

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        """(n, 3) world points of the fitted prediction (seeded like the predictor's)."""
        return self._planned(n, seed)

    def _planned(self, n: int, seed: int) -> np.ndarray:
        """The planning fit's points (what :meth:`sample` gives, whatever a subclass makes of
        it)."""
        if not self.fits or not isinstance(self.predictor, Predictor):
            return self.predictor.sample(n, seed=seed)
        return _points_of(self.predictor, self.fitted(), n, seed)

    def reconstruct(self, n: int, seed: int = 0) -> np.ndarray:
        """(n, 3) world points of the final reconstruction from every image so far: one cold
        fit of ``FitConfig.final_steps`` steps on all of them, from the network's output (made
        once per image count; the planning fits' warm starts are left as they are, so an
        episode may go on after it). Without ``final_steps``, or with no network to fit: the
        planning fit's prediction (:meth:`sample`)."""
        predictor = self.predictor
        if self.config.final_steps is None or not isinstance(predictor, Predictor) \
                or not self._observations:
            return self._planned(n, seed)
        if self._final is None:
            self._final = self._solve(predictor, final=True)[0]
        return _points_of(predictor, self._final, n, seed)

    def fitted(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(theta (1, |theta|), yaw (1,)) of the prediction fitted to every image so far,
        fitted now if an image came since the last fit (:meth:`sample` calls it)."""
        if not isinstance(self.predictor, Predictor):
            raise TypeError("only a Multi-HOF Predictor's prediction can be fitted")
        if self._fitted is None:
            self._fitted = self._fit(self.predictor)
        return self._fitted

    def _targets(self, predictor: Predictor) -> list[ViewTargets]:
        """The targets of every observation, computed once each (the distance transforms)."""
        origin = predictor.origin
        for observation in self._observations[len(self._views):]:
            self._views.append(view_targets(observation, origin, self.config,
                                            self.config.points, predictor.dtype,
                                            predictor.device))
        return self._views

    def _fit(self, predictor: Predictor) -> tuple[torch.Tensor, torch.Tensor]:
        """(theta (1, |theta|), yaw (1,)) of the prediction fitted to every image."""
        t0 = time.perf_counter()
        fitted, result, warm = self._solve(predictor, final=False)
        self.records.append(FitRecord(len(self._views), result.loss_before, result.loss_after,
                                      time.perf_counter() - t0, result.steps, warm,
                                      result.cpu_seconds))
        return fitted

    def _solve(self, predictor: Predictor, final: bool
               ) -> tuple[tuple[torch.Tensor, torch.Tensor], FitResult, bool]:
        """((theta, yaw) fitted, the fit's result, whether it was warm-started): a planning fit
        (warm from the last one where configured, which it then replaces) or the final
        reconstruction's (``final``: cold, ``FitConfig.final_steps`` steps, changing none of the
        planning fits' state; both share the images' targets, computed once each)."""
        pooled, yaw = predictor.pooled()
        views = self._targets(predictor)
        model = predictor.model
        x = predictor.unit_ball(self.config.points * self.config.resample, self.config.seed)
        with torch.no_grad():
            theta = model.theta(pooled)
        space = parametrisation(self.config.target, pooled, theta, model, x, yaw,
                                 self.config.points)
        warm = not final and self.config.warm_steps is not None and self._offset is not None
        init, moments = None, None
        if self._offset is not None and warm:
            angle = self._offset[1] - yaw
            moments = turned_moments(self._moments, self.config.target, model, angle)
            if self.config.warm_carry == "points" and self._moved is not None:
                init = carried_offset(space, self._moved, model, yaw, self.config.carry_ridge)
            else:
                init = turned_offset(self._offset[0], self.config.target, model, angle)
        steps = self.config.final_steps if final else self.config.warm_steps if warm else None
        result: FitResult = fit(space.decode, space.start, views, self.config, init, steps,
                                moments, space.anchor)
        with torch.no_grad():
            fitted = space.to_theta(space.start + result.delta)
            if not final:
                self._offset, self._moments = (result.delta, yaw), result.moments
                if self.config.warm_carry == "points":
                    before = space.network()
                    self._moved = (before, space.points(space.start + result.delta) - before)
        return (fitted.detach(), yaw), result, warm


def _points_of(predictor: Predictor, fitted: tuple[torch.Tensor, torch.Tensor], n: int,
               seed: int) -> np.ndarray:
    """(n, 3) world points of a fitted (theta, yaw), seeded like the predictor's samples."""
    if n < 1:
        raise ValueError(f"n must be a positive number of points, got {n}")
    return predictor.sample_theta(*fitted, n, seed)


@dataclass
class Parametrisation:
    """What a fit moves and how it makes points of it (:func:`parametrisation`)."""

    start: torch.Tensor
    """The network's parameters the fit starts from (its offset is added to them)."""
    to_theta: Callable[[torch.Tensor], torch.Tensor]
    """Parameters -> theta (1, |theta|)."""
    decode: Callable[[torch.Tensor], torch.Tensor]
    """Parameters -> the object-frame points (chunk, 3) of the next of the R point sets."""
    points: Callable[[torch.Tensor], torch.Tensor]
    """Parameters -> the object-frame points (R * chunk, 3) of all the sets."""
    chunk: int
    """The points of one set."""
    anchor: Callable[[], torch.Tensor]
    """The network's own points (chunk, 3) of the set the last ``decode`` call made (the fit's
    ``"points"`` prior)."""
    network: Callable[[], torch.Tensor]
    """The network's own points (R * chunk, 3) of all the sets, made once on first use."""
    features: torch.Tensor | None = None
    """(hidden, R * chunk) the output layer's input features (target ``"output"`` only)."""


def parametrisation(target: str, pooled: torch.Tensor, theta: torch.Tensor, model: MultiHOF,
                     x: torch.Tensor, yaw: torch.Tensor, chunk: int) -> Parametrisation:
    """The parametrisation of a fit target. x (1, R * chunk, 3): the unit-ball points; each call
    of ``decode`` takes the next of their R sets of ``chunk`` in turn."""
    calls = [0]
    last = [slice(0, chunk)]  # the set the last decode call made

    def part() -> slice:
        sets = x.shape[1] // chunk
        i = calls[0] % sets
        calls[0] += 1
        last[0] = slice(i * chunk, (i + 1) * chunk)
        return last[0]

    made: list[torch.Tensor] = []

    def network(points: Callable[[torch.Tensor], torch.Tensor], start: torch.Tensor
                ) -> torch.Tensor:
        if not made:  # the network's points of every set, made once, on first use
            with torch.no_grad():
                made.append(points(start))
        return made[0]

    if target in ("code", "theta"):
        to_theta = model.theta if target == "code" else _same

        def points_of(params: torch.Tensor, which: slice = slice(None)) -> torch.Tensor:
            return model.to_world(model.apply_f(to_theta(params), x[:, which]), yaw)[0]

        start = pooled if target == "code" else theta
        return Parametrisation(start, to_theta, lambda params: points_of(params, part()),
                               points_of, chunk, lambda: network(points_of, start)[last[0]],
                               lambda: network(points_of, start))
    # Only the output layer moves: the features entering it are fixed, computed once, so a
    # step costs one (N, hidden) x (hidden, 3) product instead of f_theta's whole pass.
    fan_in, fan_out = model.f_shapes[-1]
    head = fan_in * fan_out + fan_out  # the output layer's weights and bias close theta
    body = theta[:, :-head]
    with torch.no_grad():
        features = model.apply_f(theta, x, hidden=True)[0].T.contiguous()

    def output(params: torch.Tensor, which: slice = slice(None)) -> torch.Tensor:
        w = params[0, :fan_in * fan_out].view(fan_in, fan_out)
        out = OutputLayer.apply(w, params[0, fan_in * fan_out:], features[:, which])
        return model.to_world(out[None], yaw)[0]

    start = theta[:, -head:]
    return Parametrisation(start, lambda params: torch.cat([body, params], 1),
                           lambda params: output(params, part()), output, chunk,
                           lambda: network(output, start)[last[0]],
                           lambda: network(output, start), features)


class OutputLayer(torch.autograd.Function):
    """f_theta's output layer on fixed features, ``features.T @ w + b`` ((N, 3) from w
    (hidden, 3), b (3,) and features (hidden, N)), with its products laid out for BLAS.

    The features are stored (hidden, N): (3, hidden) x (hidden, N) was 4x faster than
    (N, hidden) x (hidden, 3), whose inner or outer size of 3 BLAS handles badly. Autograd's own
    backward of ``(w.T @ features).T`` multiplies the *transposed view* of the (N, 3) gradient,
    for which MKL takes a slow path (the layer's forward and backward pass 2.3 ms against 1.1 ms
    with the gradient made contiguous first, at N = hidden = 1024, one core, AMD EPYC: ``python
    benchmarks/fit_belief.py products``); this backward makes it contiguous. No gradient flows
    to the features (they are fixed)."""

    @staticmethod
    def forward(ctx: Any, w: torch.Tensor, b: torch.Tensor, features: torch.Tensor
                ) -> torch.Tensor:
        ctx.save_for_backward(features)
        return (w.T @ features).T + b

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, None]:
        (features,) = ctx.saved_tensors
        rows = grad.T.contiguous()  # (3, N)
        return (rows @ features.T).T, grad.sum(0), None


def carried_offset(space: Parametrisation, moved: tuple[torch.Tensor, torch.Tensor],
                   model: MultiHOF, yaw: torch.Tensor, ridge: float) -> torch.Tensor:
    """The output-layer offset that moves the new prediction's points as the last fit moved the
    last prediction's nearest ones (``FitConfig(warm_carry="points")``).

    ``moved``: (the last network points (N, 3), how the last fit moved each (N, 3)), object
    frame. Each new point takes the move of the nearest last point, turned into the frame and
    units f_theta predicts in; the offset (weights and bias, (hidden + 1) x 3) is the ridge
    solution on the first point set's features, solved in the dual (chunk x chunk: 1024 x 1024
    instead of the features' 1025 x 1025 over all 4096 points)."""
    if space.features is None:
        raise ValueError("a points carry needs the fit target 'output'")
    last, shift = moved
    new = space.network()
    nearest = cKDTree(last.double().cpu().numpy()).query(new.double().cpu().numpy())[1]
    # to_world maps outputs o to scale * R(yaw) o + offset, so a move d is R(yaw)^T d / scale.
    turn = rotation_z(yaw.to(shift.dtype))[0]
    wanted = shift[torch.as_tensor(nearest, device=shift.device)] @ turn \
        / model.config.output_scale_m
    chunk = space.chunk
    h = torch.cat([space.features[:, :chunk].T, space.features.new_ones(chunk, 1)], 1).double()
    gram = h @ h.T
    gram.diagonal().add_(ridge * float(gram.diagonal().mean()))
    delta = (h.T @ torch.linalg.solve(gram, wanted[:chunk].double())).to(space.start.dtype)
    fan_in, fan_out = model.f_shapes[-1]
    out = torch.zeros_like(space.start)
    out[0, :fan_in * fan_out] = delta[:fan_in].reshape(-1)
    out[0, fan_in * fan_out:] = delta[fan_in]
    return out


def _same(params: torch.Tensor) -> torch.Tensor:
    return params


def turned_offset(delta: torch.Tensor, target: str, model: MultiHOF, angle: torch.Tensor
                  ) -> torch.Tensor:
    """An offset of the fit ``target`` whose output-layer part moves the world points as that of
    ``delta`` did in a frame turned by ``angle`` (1,) about z from the new one.

    f_theta's outputs are rotated by the yaw of the frame it predicts in, which follows the
    views (``reference_yaw``): to carry a correction of the surface into the next fit, the 3
    output columns of the output layer's offset (weights and bias) are turned. Exact for
    ``"output"``; for ``"theta"`` the hidden layers' offset is kept as it is (it moves the
    features, not the frame); a code offset (``"code"``) cannot be turned and is kept."""
    if target == "code":
        return delta
    fan_in, fan_out = model.f_shapes[-1]
    head = fan_in * fan_out + fan_out
    turn = rotation_z(angle.to(delta.dtype))[0]  # new-frame outputs = turn @ old-frame outputs
    out = delta.clone()
    w = delta[0, -head:-fan_out].view(fan_in, fan_out)  # row i: feature i's 3 outputs
    out[0, -head:-fan_out] = (w @ turn.T).reshape(-1)
    out[0, -fan_out:] = delta[0, -fan_out:] @ turn.T
    return out


def turned_moments(moments: dict[str, torch.Tensor], target: str, model: MultiHOF,
                   angle: torch.Tensor) -> dict[str, torch.Tensor]:
    """Adam's state of a fit carried into a frame turned by ``angle`` like
    :func:`turned_offset`: the first moment turns as the offset does; the second (squares, which
    do not turn) takes the mean of each x and y output column pair, the same either way."""
    if target == "code" or not moments:
        return moments
    fan_in, fan_out = model.f_shapes[-1]
    head = fan_in * fan_out + fan_out
    out = dict(moments)
    out["exp_avg"] = turned_offset(moments["exp_avg"], target, model, angle)
    square = moments["exp_avg_sq"].clone()
    part = square[0, -head:].view(fan_in + 1, fan_out)  # weight rows, then the bias
    part[:, :2] = part[:, :2].mean(1, keepdim=True)
    out["exp_avg_sq"] = square
    return out


class FittedBelief(PredictionBelief):
    """Algorithm 1's belief on the fitted prediction (``active-hof-fit``): P = ``n_points``
    points of the prediction fitted to every image so far, point-set visibility."""

    def __init__(self, predictor: PredictorLike, origin: np.ndarray,
                 fit_config: FitConfig | None = None, dynamic: bool = True,
                 n_points: int = 4096, seed: int = 0, visibility: PointVisibility = "fast"):
        super().__init__(FittedPredictor(predictor, fit_config), origin, dynamic, n_points,
                         seed, visibility)
