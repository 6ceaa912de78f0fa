"""Test-time fitting of a predicted surface to the images it came from (analysis by synthesis).

Multi-HOF maps the images to a surface once, and carving (:mod:`.carving`) can only remove
from it: a handle, a head or a grip the prediction never had stays missing although every mask
shows it. Here the prediction is *refined* for a few dozen gradient steps so that its points,
projected into every image taken,

* lie **inside** every mask: the mean distance transform of the (grown) mask at each point's
  projection, in metres at the point's depth (a silhouette holds the projection of the whole
  solid, so this needs no visibility reasoning: front and back points alike must project
  inside);
* **cover** every mask: a one-sided 2D Chamfer distance from a seeded sample of mask pixels to
  the nearest projected point, less the spacing the points would have if they filled the mask
  (so a prediction that already covers its silhouette feels no pull);
* with depth, **pass through** the measured surface (a one-sided 3D Chamfer from measured points
  to the predicted ones) and leave the free space in front of it empty.

What is moved (the pooled code, theta, or an offset of f_theta's output layer) and how the
points are made from it is the caller's (``planning/fitted_belief.py``: this layer knows no
network); here are the targets, the loss and the optimiser loop. A prior term keeps the points
near the network's own (their mean squared move, relative to the prediction's size; or the
moved parameters near the network's, ``FitConfig.prior``). A fit may start from an
earlier fit's offset and Adam state (a warm start: the belief's fit after each new image takes
``FitConfig.warm_steps`` steps from the last one), and may stop when its loss stops falling.

Shapes: N points, M mask pixels (or measured points) per view, K views, (H, W) images.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import cKDTree

from activehof.capture.sensor import Observation
from activehof.configs import check_choices
from activehof.geometry.camera import backproject_depth, world_to_camera

FitTarget = Literal["code", "theta", "output"]
"""What the fit moves: the pooled code z_* (through g2), all of theta, or only the parameters
of f_theta's output layer (a small offset of a linear map of fixed hidden features)."""

FitPrior = Literal["parameters", "points"]
"""What the prior keeps near the network's output: the moved parameters (their relative
squared change) or the points they make (their mean squared move, relative to the
prediction's own squared size)."""

PRIOR_WEIGHTS: dict[str, float] = {"points": 0.01, "parameters": 0.5}
"""Each prior's default weight (``FitConfig.prior_weight=None``)."""

WarmCarry = Literal["offset", "points"]
"""What a warm fit carries from the last one: the moved parameters' offset, or the way the last
fit moved the points (planning/fitted_belief.py)."""


@dataclass(frozen=True)
class FitConfig:
    """Settings of the test-time fit (docs/planning.md, "The fitted belief")."""

    steps: int = 30
    """Adam steps of a cold fit, from the network's output (0: no planning fit; the final
    reconstruction still fits, :attr:`final_steps`)."""
    warm_steps: int | None = 20
    """Adam steps of a fit warm-started from the last fit's offset (the belief's fit after each
    new image, planning/fitted_belief.py; None: every fit starts cold, from a zero offset)."""
    final_steps: int | None = 60
    """Adam steps of the final reconstruction's fit: one cold fit on every image, from the
    network's output, made when the reconstruction is asked for (the planning fits keep their
    warm starts; None: the reconstruction is the last planning fit's prediction). One fit on
    all the images was better than the warm starts chained over them on the temple, real-dev
    and the procedural objects (docs/planning.md, "The final reconstruction")."""
    warm_carry: WarmCarry = "offset"
    """How a warm fit starts from the last one (:data:`WarmCarry`): ``"offset"`` adds the last
    fit's offset of the moved parameters (turned with the frame f_theta predicts in);
    ``"points"`` (target ``"output"`` only) starts from the offset that moves the new
    prediction's points as the last fit moved the old prediction's nearest points (a ridge
    solve on the new hidden features: the offset's meaning moves with the features)."""
    carry_ridge: float = 1e-3
    """The ridge of the ``"points"`` carry, relative to the mean squared norm of a point's
    features (larger: a smaller offset that follows the last fit's moves less closely)."""
    patience: int = 0
    """Stop early when the lowest loss has not fallen by ``tolerance`` (relative) for this many
    steps (0: always take every step)."""
    tolerance: float = 0.005
    """The relative fall of the lowest loss that counts as progress for ``patience``."""
    target: FitTarget = "output"
    """What is moved (:data:`FitTarget`)."""
    lr: float = 1e-3
    """Adam's learning rate on the moved parameters."""
    points: int = 1024
    """Unit-ball points the fit moves (the belief then samples as many as it needs)."""
    resample: int = 4
    """Point sets the steps take turns with: ``points * resample`` unit-ball points are drawn
    and each step moves one set of ``points`` (more points than the moved parameters, so the
    fit cannot move each point on its own; 1 = one fixed set)."""
    mask_pixels: int = 256
    """Mask pixels per image the cover term is computed on (seeded sample)."""
    depth_points: int = 256
    """Measured surface points per image the depth term is computed on (seeded sample)."""
    inside_weight: float = 1.0
    """Weight of the inside-the-masks term."""
    cover_weight: float = 1.0
    """Weight of the cover-the-masks term."""
    depth_weight: float = 1.0
    """Weight of the depth terms (measured surface and free space); used only with depth."""
    prior_weight: float | None = None
    """Weight of the prior (:attr:`prior`; None: its own default, :data:`PRIOR_WEIGHTS`: 0.01
    on the points, 0.5 on the parameters, each chosen in its round, docs/planning.md)."""
    prior: FitPrior = "points"
    """``"parameters"``: ``|delta|^2 / |start|^2``, the relative change of the moved parameters;
    ``"points"``: ``mean |p - p0|^2 / mean |p0 - mean p0|^2``, how far the points moved from
    the network's own points p0 of the same unit-ball points, relative to the prediction's
    squared size (a move the masks do not ask for costs the same in every direction of the
    parameters)."""
    mask_margin: int = 1
    """Pixels the masks are grown by before the inside term (as in carving)."""
    use_depth: bool = False
    """Read the depth images (the fitted belief of an RGB-D camera)."""
    seed: int = 0
    """Seeds the mask-pixel and measured-point samples."""

    def __post_init__(self) -> None:
        check_choices(self)
        if self.resample < 1:
            raise ValueError(f"fit resample must be >= 1 point sets, got {self.resample}")
        if self.steps < 0 or self.points < 16 or self.mask_pixels < 1 or self.depth_points < 1:
            raise ValueError("fit steps must be >= 0, points >= 16 and mask pixels / depth "
                             f"points >= 1 (got {self.steps}, {self.points}, {self.mask_pixels}, "
                             f"{self.depth_points})")
        if self.final_steps is not None and self.final_steps < 1:
            raise ValueError(f"fit final steps must be >= 1 or None, got {self.final_steps}")
        if (self.warm_steps is not None and self.warm_steps < 0) or self.patience < 0:
            raise ValueError("fit warm steps and patience must be >= 0, got "
                             f"{self.warm_steps} and {self.patience}")
        if self.warm_carry == "points" and self.target != "output":
            raise ValueError("a warm carry of 'points' needs the fit target 'output' (the "
                             f"offset solved for is the output layer's), got {self.target!r}")
        if min(self.lr, self.inside_weight, self.cover_weight, self.depth_weight,
               self.weight_of_prior, self.tolerance, self.carry_ridge) < 0 or self.mask_margin < 0:
            raise ValueError("fit learning rate, weights, tolerance, carry ridge and mask margin "
                             "must be >= 0")

    @property
    def weight_of_prior(self) -> float:
        """:attr:`prior_weight`, or its prior's default weight when None (resolved here, not
        stored, so that ``replace(config, prior=...)`` takes the other prior's default)."""
        return PRIOR_WEIGHTS[self.prior] if self.prior_weight is None else self.prior_weight


@dataclass
class ViewTargets:
    """What one image says about the surface, as tensors in the object frame."""

    rotation: torch.Tensor
    """(3, 3) world_to_camera rotation."""
    translation: torch.Tensor
    """(3,) world_to_camera translation (object frame: the origin removed)."""
    camera: torch.Tensor
    """(6,) fx, fy, cx, cy, width, height."""
    outside: torch.Tensor
    """(1, H, W) pixels from each pixel to the grown mask (0 on it)."""
    mask_pixels: torch.Tensor
    """(M, 2) pixel centres (u, v) drawn from the mask (M = ``FitConfig.mask_pixels``)."""
    spacing: float
    """Pixels between points that filled the mask, at least one: the cover term's tolerance
    (a mask pixel with a projected point within a pixel is covered)."""
    measured: torch.Tensor | None = None
    """(M, 3) measured surface points, object frame (None: no depth read)."""
    readings: torch.Tensor | None = None
    """(H, W) nearest object reading within the mask margin (inf: none)."""


def _draw(rng: np.random.Generator, n: int, m: int) -> np.ndarray:
    """m indices of n items: without replacement when there are enough (a fixed m stacks the
    views into one batch)."""
    return rng.choice(n, m, replace=n < m)


def view_targets(observation: Observation, origin: np.ndarray, config: FitConfig,
                 n_points: int, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu") -> ViewTargets:
    """The targets of one observation; ``origin`` (3,): the object frame's origin in the world
    (the predictor's), ``n_points``: how many points will be projected (the cover tolerance)."""
    pose = np.array(observation.camera_to_world, dtype=np.float64)
    pose[:3, 3] -= origin
    w2c = world_to_camera(pose)
    k = observation.intrinsics
    mask = observation.mask
    grown = mask
    if config.mask_margin:
        size = 2 * config.mask_margin + 1
        grown = ndimage.binary_dilation(mask, np.ones((size, size), bool))
    rng = np.random.default_rng(config.seed)
    v, u = np.nonzero(mask)
    pick = _draw(rng, len(u), config.mask_pixels)

    def tensor(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=device)

    targets = ViewTargets(tensor(w2c[:3, :3]), tensor(w2c[:3, 3]),
                          tensor(np.array([k.fx, k.fy, k.cx, k.cy, k.width, k.height])),
                          tensor(ndimage.distance_transform_edt(~grown))[None],
                          tensor(np.stack([u[pick] + 0.5, v[pick] + 0.5], 1)),
                          max(1.0, float(np.sqrt(len(u) / n_points))))
    if config.use_depth:
        measured = backproject_depth(observation.depth, pose, k, mask)
        if len(measured):
            readings = np.where(mask & (observation.depth > 0), observation.depth, np.inf)
            if config.mask_margin:
                readings = ndimage.minimum_filter(readings, size=2 * config.mask_margin + 1)
            targets.measured = tensor(measured[_draw(rng, len(measured), config.depth_points)])
            targets.readings = tensor(readings)
    return targets


@dataclass
class ViewBatch:
    """Views of one image size, stacked (the loss is one batched pass over them): the fields of
    :class:`ViewTargets` with a leading K, depth fields only when every view has depth."""

    rotation: torch.Tensor
    translation: torch.Tensor
    camera: torch.Tensor
    outside: torch.Tensor
    mask_pixels: torch.Tensor
    spacing: torch.Tensor
    measured: torch.Tensor | None
    readings: torch.Tensor | None


def stack_views(views: Sequence[ViewTargets]) -> list[ViewBatch]:
    """The views grouped by image size and by whether they read depth, each group stacked."""
    groups: dict[tuple[int, int, bool], list[ViewTargets]] = {}
    for view in views:
        key = (*view.outside.shape[1:], view.measured is not None)
        groups.setdefault(key, []).append(view)
    batches = []
    for (_, _, depth), group in groups.items():
        stacked = {name: torch.stack([getattr(v, name) for v in group])
                   for name in ("rotation", "translation", "camera", "outside", "mask_pixels",
                                *(("measured", "readings") if depth else ()))}
        batches.append(ViewBatch(
            stacked["rotation"], stacked["translation"], stacked["camera"], stacked["outside"],
            stacked["mask_pixels"], group[0].camera.new_tensor([v.spacing for v in group]),
            stacked.get("measured"), stacked.get("readings")))
    return batches


def _nearest_index(queries: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(K, M) index of the nearest of the points (K, N, D) to each query (K, M, D), by a k-d
    tree per view: 2-3x faster than torch.cdist + argmin at M = 256, N = 1024 (the full
    distance matrix and its arg-min were a third of a fit step)."""
    q = queries.detach().cpu().double().numpy()
    p = points.detach().cpu().double().numpy()
    # Each tree answers one query set: an unbalanced one without node shrinking builds faster.
    index = np.stack([cKDTree(p[k], balanced_tree=False, compact_nodes=False).query(q[k])[1]
                      for k in range(len(p))])
    return torch.as_tensor(index, device=points.device)


def _nearest_distance(queries: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(K, M) distance from each query (K, M, D) to its nearest point (K, N, D), differentiable
    in the points. The nearest one is found without gradients: the backward pass of a full
    (M, N) distance matrix cost 3x the rest of the step, and only the nearest pair gets one."""
    nearest = _nearest_index(queries, points)
    picked = torch.gather(points, 1, nearest[..., None].expand(-1, -1, points.shape[2]))
    # + 1e-12: a query on a point would give norm's gradient 0 / 0
    return ((queries - picked).pow(2).sum(2) + 1e-12).sqrt()


@dataclass
class FitLoss:
    """The loss terms of one evaluation (metres, averaged over the views)."""

    inside: torch.Tensor
    cover: torch.Tensor
    depth: torch.Tensor

    def total(self, config: FitConfig) -> torch.Tensor:
        return (config.inside_weight * self.inside + config.cover_weight * self.cover
                + config.depth_weight * self.depth)


def _batch_loss(points: torch.Tensor, batch: ViewBatch) -> tuple[torch.Tensor, ...]:
    """(inside, cover, depth) summed over the batch's views, for object-frame points (N, 3)."""
    r = batch.rotation
    # Three broadcast multiply-adds: a matmul with an inner size of 3 was slower (camera.py).
    cam = (points[None, :, None, 0] * r[:, None, :, 0] + points[None, :, None, 1]
           * r[:, None, :, 1] + points[None, :, None, 2] * r[:, None, :, 2]
           + batch.translation[:, None])  # (K, N, 3)
    z = cam[..., 2].clamp_min(1e-4)
    f, c, size = batch.camera[:, None, 0:2], batch.camera[:, None, 2:4], batch.camera[:, None, 4:6]
    uv = f * cam[..., :2] / z[..., None] + c  # (K, N, 2)
    grid = (2 * uv / size - 1)[:, None]  # align_corners=False: pixel centres at i + 0.5
    outside = torch.nn.functional.grid_sample(batch.outside, grid, mode="bilinear",
                                              padding_mode="border", align_corners=False)
    off = (torch.relu(-uv) + torch.relu(uv - size)).sum(2)  # projections off the image
    fx = batch.camera[:, 0]
    inside = ((outside[:, 0, 0] + off) * z).mean(1) / fx
    depth_scale = z.detach().mean(1) / fx  # metres per pixel at the points' depth
    gap = _nearest_distance(batch.mask_pixels, uv)
    cover = torch.relu(gap - batch.spacing[:, None]).mean(1) * depth_scale
    depth = torch.zeros_like(inside)
    if batch.measured is not None and batch.readings is not None:
        tolerance = batch.spacing * depth_scale
        near = _nearest_distance(batch.measured, points[None].expand(len(r), -1, -1))
        width, height = batch.readings.shape[2], batch.readings.shape[1]
        u = uv[..., 0].detach().long().clamp(0, width - 1)
        v = uv[..., 1].detach().long().clamp(0, height - 1)
        reading = batch.readings[torch.arange(len(r))[:, None], v, u]  # (K, N)
        reading = torch.where(torch.isfinite(reading), reading, z)
        depth = (torch.relu(near - tolerance[:, None]).mean(1)
                 + torch.relu(reading - tolerance[:, None] - z).mean(1))
    return inside.sum(), cover.sum(), depth.sum()


def fit_loss(points: torch.Tensor, views: Sequence[ViewTargets] | Sequence[ViewBatch]
             ) -> FitLoss:
    """The data terms for object-frame points (N, 3) against every view's targets (or their
    :func:`stack_views`): inside and cover in metres at the points' depth, and (views with
    depth) the measured surface's distance to the points plus the free space they occupy in
    front of it, each the mean over the views."""
    batches = [b for b in views if isinstance(b, ViewBatch)]
    if len(batches) != len(views):
        batches = stack_views([v for v in views if isinstance(v, ViewTargets)])
    terms = [_batch_loss(points, b) for b in batches]
    k = max(sum(len(b.rotation) for b in batches), 1)
    return FitLoss(*(sum(t[i] for t in terms) / k for i in range(3)))  # type: ignore[arg-type]


@dataclass
class FitResult:
    """The outcome of :func:`fit`: the moved parameters' offset and how the loss went."""

    delta: torch.Tensor
    """The offset to add to the start parameters (the initial offset, zeros for a cold fit,
    when no step lowered the loss: a prediction that already fits is left as it is)."""
    loss_before: float
    loss_after: float
    seconds: float
    history: list[float] = field(default_factory=list)
    moments: dict[str, torch.Tensor] = field(default_factory=dict)
    """Adam's state at the end (``step``, ``exp_avg``, ``exp_avg_sq``): a warm-started fit
    continues from it (:func:`fit`'s ``moments``)."""
    cpu_seconds: float = 0.0
    """The process's CPU time the fit took (on a loaded machine a steadier figure than
    ``seconds``)."""

    @property
    def steps(self) -> int:
        """The Adam steps taken (fewer than asked when the loss stopped falling)."""
        return max(len(self.history) - 1, 0)


def fit(decode: Callable[[torch.Tensor], torch.Tensor], start: torch.Tensor,
        views: Sequence[ViewTargets], config: FitConfig, init: torch.Tensor | None = None,
        steps: int | None = None, moments: dict[str, torch.Tensor] | None = None,
        anchor: Callable[[], torch.Tensor] | None = None) -> FitResult:
    """Adam on ``delta`` (shaped like ``start``, from ``init``, default zeros) for ``steps``
    steps (default ``config.steps``; fewer with ``config.patience``), minimising
    :func:`fit_loss` of ``decode(start + delta)`` (object-frame points (N, 3)) plus
    ``config.weight_of_prior`` times the prior (``config.prior``). Returns the offset with the
    lowest total loss (``init`` when no step lowered it: a prediction that already fits is left
    as it is).

    ``anchor``: the network's own points (N, 3) for the unit-ball points of the last
    ``decode`` call (the ``"points"`` prior). Default: ``decode(start)``, made once before the
    first step, right for a ``decode`` that always makes the same points; one that takes turns
    with point sets (:func:`~activehof.planning.fitted_belief.parametrisation`) must pass its
    own (that first call moves its turn on by one).

    ``moments``: Adam's state to continue from (a warm start's, :attr:`FitResult.moments` of
    the last fit). Without it Adam's first steps move every parameter by about ``lr`` (its
    normalised step), which from an offset that already fits undoes the fit for several
    steps."""
    t0, c0 = time.perf_counter(), time.process_time()
    steps = config.steps if steps is None else steps
    batches = stack_views(views)
    start = start.detach()
    first = torch.zeros_like(start) if init is None else init.detach().to(start).clone()
    delta = first.clone().requires_grad_(True)
    scale = start.pow(2).sum().clamp_min(1e-12)
    optimiser = torch.optim.Adam([delta], lr=config.lr)
    if moments:
        optimiser.state[delta] = {name: value.detach().clone() for name, value in moments.items()}

    weight = config.weight_of_prior
    if config.prior == "points" and anchor is None:
        with torch.no_grad():
            network_points = decode(start)
        anchor = network_points.detach  # the same points every step

    def prior(points: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        if config.prior == "parameters" or anchor is None:  # (None only for "parameters")
            return offset.pow(2).sum() / scale
        with torch.no_grad():
            base = anchor()
            size = (base - base.mean(0)).pow(2).sum(1).mean().clamp_min(1e-12)
        return (points - base).pow(2).sum(1).mean() / size

    best, best_loss, history = first, float("inf"), []
    progress = float("inf")  # the lowest loss when it last fell by the tolerance
    since = 0  # steps since then
    with torch.enable_grad():
        for _ in range(steps + 1):
            optimiser.zero_grad()
            points = decode(start + delta)
            data = fit_loss(points, batches).total(config)
            loss = data + weight * prior(points, delta)
            history.append(loss.item())
            if history[-1] < best_loss:
                best, best_loss = delta.detach().clone(), history[-1]
            since += 1
            if best_loss < progress * (1 - config.tolerance):
                progress, since = best_loss, 0
            if (len(history) > steps or data.item() == 0.0
                    or (config.patience and since >= config.patience)):
                break
            # The gradient of the offset alone: the network's own parameters are shared (by
            # every session of `activehof serve`) and must neither gain gradients nor have
            # their requires_grad flags toggled.
            delta.grad = torch.autograd.grad(loss, delta)[0]
            optimiser.step()
    state = {name: value.detach().clone() for name, value in optimiser.state[delta].items()} \
        if delta in optimiser.state else dict(moments or {})
    return FitResult(best, history[0], best_loss, time.perf_counter() - t0, history, state,
                     time.process_time() - c0)
