"""The fitted belief: a prediction refined to the masks regains a part they show and the
prediction lacks, and a prediction that already matches them is left as it is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from activehof.capture.camera_sim import SimulatedCamera
from activehof.capture.sensor import Observation
from activehof.geometry.camera import Intrinsics, look_at, project
from activehof.model.config import ModelConfig
from activehof.model.network import MultiHOF
from activehof.model.predictor import Predictor
from activehof.objects.mesh import sample_surface
from activehof.planning.checks import ShrunkSurface
from activehof.planning.fitted_belief import (
    FittedBelief,
    FittedPredictor,
    OutputLayer,
    carried_offset,
    parametrisation,
    turned_offset,
)
from activehof.planning.registry import REGISTRY
from activehof.reconstruction.fitting import FitConfig, fit, fit_loss, view_targets

pytestmark = pytest.mark.usefixtures("one_torch_thread")


HANDLE = ((0.034, 0.062), (-0.007, 0.007), (0.02, 0.06))
"""The handle's box (x, y, z ranges, metres): beside the cup's body, on the +x side."""


def cup(handle: bool) -> trimesh.Trimesh:
    """A 7 cm wide, 8 cm tall solid cup standing on z = 0, with or without a box handle."""
    body = trimesh.creation.cylinder(radius=0.035, height=0.08, sections=32)
    body.apply_translation([0, 0, 0.04])
    if not handle:
        return body
    (x0, x1), (y0, y1), (z0, z1) = HANDLE
    lug = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    lug.apply_translation([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
    merged: trimesh.Trimesh = trimesh.util.concatenate([body, lug])
    return merged


def views(mesh: trimesh.Trimesh, n: int = 6):
    """n observations on a ring 30 degrees up, 48 px."""
    camera = SimulatedCamera(mesh, Intrinsics.square(48))
    azimuth = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3
    eyes = 0.32 * np.stack([np.cos(azimuth) * np.cos(0.5), np.sin(azimuth) * np.cos(0.5),
                            np.full(n, np.sin(0.5))], 1) + [0, 0, 0.04]
    return [camera.capture(pose) for pose in look_at(eyes, np.array([0, 0, 0.04]))]


def predictor_of(mesh: trimesh.Trimesh) -> Predictor:
    """A tiny Multi-HOF that predicts ``mesh`` whatever it sees: g2's output is zeroed and the
    base theta regressed (3D Chamfer) onto the mesh's surface points."""
    torch.manual_seed(0)
    config = ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6, f_hidden=(64,),
                         g2_hidden=(8,), mode="canonical")
    model = MultiHOF(config)
    head = model.g2[-1]
    assert isinstance(head, torch.nn.Linear)
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
    target = torch.as_tensor(sample_surface(mesh, 256, seed=1)[0], dtype=torch.float32)
    x = torch.randn(1, 256, 3)
    x = x / x.norm(dim=-1, keepdim=True) * torch.rand(1, 256, 1) ** (1 / 3)
    optimiser = torch.optim.Adam([model.theta0], lr=1e-2)
    yaw = torch.zeros(1)
    for _ in range(400):
        optimiser.zero_grad()
        pts = model.to_world(model.apply_f(model.theta0[None], x), yaw)[0]
        d = torch.cdist(pts, target)
        (d.amin(0).mean() + d.amin(1).mean()).backward()
        optimiser.step()
    return Predictor(model.eval(), device="cpu")


def in_handle(points: np.ndarray) -> np.ndarray:
    (x0, x1), (y0, y1), (z0, z1) = HANDLE
    return ((points[:, 0] > x0 + 0.005) & (points[:, 0] < x1 + 0.003)
            & (np.abs(points[:, 1]) < 0.012) & (points[:, 2] > z0 - 0.003)
            & (points[:, 2] < z1 + 0.003))


def fitted_points(predictor: Predictor, observations, config: FitConfig
                  ) -> tuple[np.ndarray, np.ndarray, FittedPredictor]:
    fitted = FittedPredictor(predictor, config)
    fitted.reset()
    for observation in observations:
        fitted.add(observation)
    return predictor.sample(2048, seed=3), fitted.sample(2048, seed=3), fitted


@pytest.fixture(scope="module")
def with_handle():
    return views(cup(True))


@pytest.fixture(scope="module")
def no_handle_prediction():
    return predictor_of(cup(False))


FAST = dict(points=384, mask_pixels=96)
"""Test sizes: fewer points and mask pixels than the defaults."""


@pytest.mark.parametrize("target", ["theta", "output"])
def test_a_missing_handle_that_the_masks_show_is_regained(with_handle, no_handle_prediction,
                                                          target):
    config = FitConfig(target=target, steps=30, lr=5e-3 if target == "theta" else 1e-2, **FAST)
    params = list(no_handle_prediction.model.parameters())
    grads = [None if p.grad is None else p.grad.clone() for p in params]
    before, after, fitted = fitted_points(no_handle_prediction, with_handle, config)
    handle = sample_surface(cup(True), 4000, seed=2)[0]
    handle = handle[in_handle(handle)]
    gap_before = cKDTree(before).query(handle)[0].mean()
    gap_after = cKDTree(after).query(handle)[0].mean()
    # the prediction has no handle (< 1 % of its points stray there, the regression's fuzz);
    # the fit grows one where the masks show it, and the handle's surface is near the points
    assert in_handle(before).mean() < 0.01
    assert in_handle(after).mean() > max(0.04, 4 * in_handle(before).mean())
    assert gap_after < 0.7 * gap_before
    record = fitted.records[-1]
    assert record.views == len(with_handle) and record.loss_after < 0.7 * record.loss_before
    # the shared network (one for every session of `activehof serve`) is left untouched
    assert all(p.requires_grad for p in params)
    assert all((g is None and p.grad is None) or torch.equal(g, p.grad)
               for g, p in zip(grads, params, strict=True))


def silhouettes_of(points: np.ndarray, like) -> list[Observation]:
    """Observations whose masks are exactly the pixels the points project to (the poses and
    cameras of ``like``): masks that the prediction of these points already matches."""
    out = []
    for o in like:
        uv, z = project(points, o.camera_to_world, o.intrinsics)
        mask = np.zeros_like(o.mask)
        mask[uv[:, 1].astype(int), uv[:, 0].astype(int)] = True
        out.append(replace(o, mask=mask))
    return out


def test_a_prediction_that_matches_the_masks_is_left_as_it_is(with_handle,
                                                              no_handle_prediction):
    config = FitConfig(resample=1, **FAST)  # one point set, the one the masks are made of
    predictor = no_handle_prediction
    predictor.reset()
    predictor.add(with_handle[0])  # its g2 is zeroed: any image gives the same theta
    pool = predictor.sample(config.points * config.resample, seed=config.seed)
    matching = silhouettes_of(pool, with_handle)
    before, after, fitted = fitted_points(predictor, matching, config)
    np.testing.assert_array_equal(after, before)
    assert fitted.records[-1].loss_before == 0.0


def test_the_loss_is_zero_only_for_points_inside_and_covering_the_masks(with_handle):
    mesh = cup(True)
    config = FitConfig()
    targets = [view_targets(o, np.zeros(3), config, 2048) for o in with_handle]
    surface = torch.as_tensor(sample_surface(mesh, 2048, seed=0)[0], dtype=torch.float32)
    on = fit_loss(surface, targets)
    assert float(on.inside) < 1e-4 and float(on.cover) < 1e-4
    shrunk = fit_loss(0.5 * (surface - torch.tensor([0, 0, 0.04])) + torch.tensor([0, 0, 0.04]),
                      targets)
    grown = fit_loss(1.5 * (surface - torch.tensor([0, 0, 0.04])) + torch.tensor([0, 0, 0.04]),
                     targets)
    assert float(shrunk.cover) > 1e-3 and float(shrunk.inside) < 1e-4
    assert float(grown.inside) > 1e-3


def test_depth_pulls_towards_the_measured_surface(with_handle):
    config = FitConfig(use_depth=True)
    targets = [view_targets(o, np.zeros(3), config, 2048) for o in with_handle]
    assert all(t.measured is not None and len(t.measured) > 0 for t in targets)
    surface = torch.as_tensor(sample_surface(cup(True), 2048, seed=0)[0], dtype=torch.float32)
    shifted = surface + torch.tensor([0.0, 0.0, 0.01])
    assert float(fit_loss(surface, targets).depth) < float(fit_loss(shifted, targets).depth)


def test_a_predictor_without_a_network_passes_through(with_handle):
    stand_in = ShrunkSurface(cup(True))
    fitted = FittedPredictor(stand_in)
    fitted.reset()
    fitted.add(with_handle[0])
    assert not fitted.fits
    np.testing.assert_array_equal(fitted.sample(64, seed=1), stand_in.sample(64, seed=1))


def test_fitted_belief_plans_on_the_fitted_prediction(with_handle, no_handle_prediction):
    belief = FittedBelief(no_handle_prediction, np.zeros(3), FitConfig(steps=5), n_points=256)
    belief.reset(with_handle[0])
    assert belief.update(with_handle[1]) and belief.points().shape == (256, 3)
    assert isinstance(belief.predictor, FittedPredictor)
    assert len(belief.predictor.records) == 2
    assert "active-hof-fit" in REGISTRY and REGISTRY["active-hof-fit"].needs_predictor


def test_the_fit_options_reach_the_planner_s_fitted_predictor(no_handle_prediction):
    """The fitted planners' fit settings by name (and so by the CLI's flags): the defaults are
    FitConfig's, a changed prior takes its own default weight times the scale, and the
    planner built plans on a FittedPredictor with exactly that fit."""
    from activehof.geometry.viewspace import ViewSpace
    from activehof.planning.registry import make_planner, planner_spec

    def fit_of(name: str) -> FitConfig | None:
        """The fit of the planner's FittedPredictor (None: it predicts with the network)."""
        planner = make_planner(planner_spec(name), ViewSpace(center=(0, 0, 0.04), radius=0.32),
                               predictor=no_handle_prediction)
        belief = planner.belief
        fitted = getattr(belief, "prediction", belief).predictor
        return fitted.config if isinstance(fitted, FittedPredictor) else None

    default = fit_of("active-hof-fit")
    assert (default.prior, default.weight_of_prior, default.steps, default.warm_steps,
            default.warm_carry) == ("points", 0.01, 30, 20, "offset")
    changed = fit_of("active-hof-hull-fit@fit_prior=parameters@fit_prior_scale=2"
                     "@fit_carry=points@fit_steps=12@fit_warm_steps=5@fit_final_steps=0")
    assert (changed.prior, changed.weight_of_prior, changed.steps, changed.warm_steps,
            changed.warm_carry, changed.final_steps) == ("parameters", 1.0, 12, 5, "points",
                                                         None)
    assert default.final_steps == 60
    # an unfitted planner that fits its reconstruction only: no planning fit; a depth
    # planner's final fit reads the depth, the hull's the masks alone
    depth, hull = (fit_of(f"{name}@fit_reconstruction=true")
                   for name in ("active-hof-depth", "active-hof-hull"))
    assert (depth.steps, depth.use_depth, hull.steps, hull.use_depth) == (0, True, 0, False)
    # by default the planners that read no depth fit their reconstruction, the depth ones not
    assert all(fit_of(name) == hull for name in ("active-hof", "active-hof-static",
                                                 "active-hof-hull", "active-hof-cover",
                                                 "active-hof-hull-cover"))
    assert fit_of("active-hof-depth") is None and fit_of("active-hof-depth-cover") is None
    assert fit_of("active-hof-hull@fit_reconstruction=false") is None
    with pytest.raises(ValueError, match="steps must be at least 0"):
        planner_spec("active-hof-fit@fit_steps=-1")


def test_fit_reconstruction_plans_as_the_planner_does_and_fits_the_reconstruction(
        with_handle, no_handle_prediction):
    """``fit_reconstruction`` on an unfitted planner: the same belief points to plan on, a
    FittedPredictor with no planning fit, and the final reconstruction fitted to every image
    (it regains the handle the network leaves out)."""
    from activehof.geometry.viewspace import ViewSpace
    from activehof.planning.registry import make_planner, planner_spec

    def planner(name: str):
        built = make_planner(planner_spec(name), ViewSpace(center=(0, 0, 0.04), radius=0.32),
                             predictor=no_handle_prediction)
        built.reset(with_handle[0])
        for observation in with_handle[1:4]:
            built.update(observation)
        return built

    # the default of a planner that reads no depth; false: the network's prediction (paper)
    plain, fitting = planner("active-hof@fit_reconstruction=false"), planner("active-hof")
    assert isinstance(fitting.belief.predictor, FittedPredictor)
    assert fitting.belief.predictor.config.steps == 0 and not fitting.belief.predictor.records
    np.testing.assert_array_equal(fitting.belief.points(), plain.belief.points())
    before = plain.belief.reconstruction(2048, seed=3)
    after = fitting.belief.reconstruction(2048, seed=3)
    assert in_handle(before).mean() < 0.01 and in_handle(after).mean() > 0.02


@pytest.mark.parametrize("carry", ["offset", "points"])
def test_a_warm_chain_of_fits_regains_the_handle(with_handle, no_handle_prediction, carry):
    """Fitting after every view, as a planner's belief does: the first fit is cold, each later
    one starts from the last fit (its offset, or its move of the points) and takes the warm
    steps."""
    config = FitConfig(steps=30, warm_steps=10, lr=1e-2, warm_carry=carry, **FAST)
    fitted = FittedPredictor(no_handle_prediction, config)
    fitted.reset()
    for observation in with_handle:
        fitted.add(observation)
        after = fitted.sample(2048, seed=3)
    assert [r.warm for r in fitted.records] == [False] + [True] * (len(with_handle) - 1)
    assert [r.steps for r in fitted.records][1:] == [10] * (len(with_handle) - 1)
    assert in_handle(after).mean() > 0.04


def test_the_final_reconstruction_is_one_cold_fit_on_every_image(with_handle,
                                                                  no_handle_prediction):
    """After a chain of warm planning fits, the reconstruction is one cold fit of final_steps
    on all the images (the points of a predictor fitted once, lazily, with that many steps),
    it regains the handle, and it leaves the planning fits as they were: the next planning
    fit is the one a predictor never asked for a reconstruction makes."""
    config = FitConfig(steps=20, warm_steps=5, final_steps=30, lr=1e-2, **FAST)
    chained, untouched = (FittedPredictor(no_handle_prediction, config) for _ in range(2))
    for fitted in (chained, untouched):
        fitted.reset()
        for observation in with_handle[:-1]:
            fitted.add(observation)
            fitted.sample(256, seed=3)
    once = FittedPredictor(no_handle_prediction, replace(config, steps=30))
    once.reset()
    for observation in with_handle[:-1]:
        once.add(observation)
    final = chained.reconstruct(2048, seed=3)
    np.testing.assert_allclose(final, once.sample(2048, seed=3), atol=1e-6)
    assert in_handle(final).mean() > 0.04
    assert len(chained.records) == len(with_handle) - 1  # the final fit is not a planning fit
    for fitted in (chained, untouched):
        fitted.add(with_handle[-1])
    np.testing.assert_array_equal(chained.sample(256, seed=3), untouched.sample(256, seed=3))


def test_without_final_steps_the_reconstruction_is_the_planning_fit_s(with_handle,
                                                                      no_handle_prediction):
    fitted = FittedPredictor(no_handle_prediction, FitConfig(steps=5, final_steps=None, **FAST))
    fitted.reset()
    for observation in with_handle[:2]:
        fitted.add(observation)
    np.testing.assert_array_equal(fitted.reconstruct(512, seed=1), fitted.sample(512, seed=1))
    belief = FittedBelief(no_handle_prediction, np.zeros(3), FitConfig(steps=5, **FAST),
                          n_points=256)
    belief.reset(with_handle[0])
    belief.update(with_handle[1])
    assert isinstance(belief.predictor, FittedPredictor)
    np.testing.assert_array_equal(belief.reconstruction(512, seed=1),
                                  belief.predictor.reconstruct(512, seed=1))


def test_a_warm_fit_from_a_fitted_offset_stays_put(with_handle, no_handle_prediction):
    """Warm-started from the offset a long fit reached on the same images, a fit has little
    left to do: it moves the points far less than the fit did, and never raises the loss."""
    config = FitConfig(steps=60, lr=1e-2, **FAST)
    predictor = no_handle_prediction
    cold = FittedPredictor(predictor, config)
    cold.reset()
    for observation in with_handle:
        cold.add(observation)
    cold.sample(16)
    start_offset = cold.offset
    assert start_offset is not None
    pooled, yaw = predictor.pooled()
    model = predictor.model
    x = predictor.unit_ball(config.points, seed=5)
    with torch.no_grad():
        theta = model.theta(pooled)
        features = model.apply_f(theta, x, hidden=True)[0]
    fan_in, fan_out = model.f_shapes[-1]
    head = theta[:, -(fan_in * fan_out + fan_out):]

    def decode(params: torch.Tensor) -> torch.Tensor:
        w = params[0, :fan_in * fan_out].view(fan_in, fan_out)
        return model.to_world((features @ w + params[0, fan_in * fan_out:])[None], yaw)[0]

    views = [view_targets(o, predictor.origin, config, config.points) for o in with_handle]
    warm = fit(decode, head, views, config, init=start_offset[0], steps=10)
    moved_by_warm = (decode(head + warm.delta) - decode(head + start_offset[0])).norm(dim=1)
    moved_by_cold = (decode(head + start_offset[0]) - decode(head)).norm(dim=1)
    assert warm.loss_after <= warm.loss_before
    assert float(moved_by_warm.mean()) < 0.2 * float(moved_by_cold.mean())


def test_early_stop_ends_a_fit_whose_loss_stops_falling(with_handle):
    """With a patience, a fit whose loss does not fall (here: a zero learning rate) stops after
    that many steps, keeping its start; without one it takes every step."""
    surface = sample_surface(cup(True), 256, seed=0)[0]
    start = torch.as_tensor(0.5 * surface, dtype=torch.float32)  # shrunk: the cover term pulls
    targets = [view_targets(o, np.zeros(3), FitConfig(), 256) for o in with_handle[:2]]

    def decode(params: torch.Tensor) -> torch.Tensor:
        return params.view(-1, 3)

    stalled = fit(decode, start, targets, FitConfig(lr=0.0, steps=20, patience=3))
    assert stalled.steps == 3 and stalled.loss_before > 0
    assert torch.equal(stalled.delta, torch.zeros_like(start))
    assert fit(decode, start, targets, FitConfig(lr=0.0, steps=20)).steps == 20


def test_the_points_prior_is_the_points_relative_squared_move(with_handle):
    """The loss a fit starts from is the data terms plus the weight times the points' mean
    squared move from the network's points over the prediction's squared size: the same for a
    move however it is parametrised (here the points themselves, then ten times smaller
    parameters of the same points)."""
    surface = sample_surface(cup(True), 256, seed=0)[0]
    start = torch.as_tensor(surface, dtype=torch.float32)
    targets = [view_targets(o, np.zeros(3), FitConfig(), 256) for o in with_handle[:2]]
    move = 0.003 * torch.randn(256, 3, generator=torch.Generator().manual_seed(1))
    config = FitConfig(steps=0, prior_weight=0.7)
    size = (start - start.mean(0)).pow(2).sum(1).mean()
    expected = (fit_loss(start + move, targets).total(config)
                + 0.7 * move.pow(2).sum(1).mean() / size)
    for scale in (1.0, 0.1):
        result = fit(lambda params, s=scale: params.view(-1, 3) / s, start * scale, targets,
                     config, init=move * scale)
        assert result.loss_before == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.parametrize("target", ["code", "theta", "output"])
def test_the_anchor_is_the_network_s_points_of_the_set_just_decoded(with_handle, target):
    """Taking turns with point sets, each decode call's anchor is the network's own points
    (no offset) of that same set, for every fit target."""
    predictor = predictor_of(cup(False))
    predictor.reset()
    predictor.add(with_handle[0])
    pooled, yaw = predictor.pooled()
    chunk, sets = 64, 3
    x = predictor.unit_ball(chunk * sets, seed=1)
    with torch.no_grad():
        theta = predictor.model.theta(pooled)
        space = parametrisation(target, pooled, theta, predictor.model, x, yaw, chunk)
        everything = space.points(space.start)
        for call in range(7):
            decoded = space.decode(space.start)
            which = slice((call % sets) * chunk, (call % sets + 1) * chunk)
            torch.testing.assert_close(space.anchor(), everything[which])
            torch.testing.assert_close(decoded, everything[which])


def test_a_stronger_points_prior_holds_the_prediction_closer(with_handle, no_handle_prediction):
    """The handle the masks show is regained under the default prior; a prior a thousand
    times as strong keeps the points where the network put them."""
    moves = []
    for weight in (0.01, 10.0):
        config = FitConfig(steps=30, lr=1e-2, prior_weight=weight, **FAST)
        before, after, _ = fitted_points(no_handle_prediction, with_handle, config)
        moves.append(float(np.linalg.norm(after - before, axis=1).mean()))
        if weight == 0.01:
            assert in_handle(after).mean() > max(0.04, 4 * in_handle(before).mean())
    assert moves[1] < 0.2 * moves[0]


@pytest.fixture(scope="module")
def small_model() -> MultiHOF:
    return MultiHOF(ModelConfig(image_size=32, f_hidden=(16,), g2_hidden=(8,), mode="canonical"))


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.integers(0, 2**16))
def test_a_turned_offset_moves_the_world_points_as_before(small_model, yaw_old, yaw_new, seed):
    """The output layer's offset, turned by the change of the frame's yaw, corrects the world
    points exactly as it did in the old frame (for the same hidden features)."""
    gen = torch.Generator().manual_seed(seed)
    model = small_model
    fan_in, fan_out = model.f_shapes[-1]
    features = torch.rand(64, fan_in, generator=gen, dtype=torch.float64)
    delta = torch.randn(1, fan_in * fan_out + fan_out, generator=gen, dtype=torch.float64)

    def correction(offset: torch.Tensor, yaw: float) -> torch.Tensor:
        w = offset[0, :fan_in * fan_out].view(fan_in, fan_out)
        out = features @ w + offset[0, fan_in * fan_out:]
        angle = torch.tensor([yaw], dtype=torch.float64)
        return model.to_world(out[None], angle)[0] - model.to_world(0 * out[None], angle)[0]

    turned = turned_offset(delta, "output", model,
                           torch.tensor([yaw_old - yaw_new], dtype=torch.float64))
    torch.testing.assert_close(correction(turned, yaw_new), correction(delta, yaw_old))
    assert turned_offset(delta, "code", model, torch.tensor([1.0])) is delta


@settings(max_examples=20, deadline=None)
@given(st.integers(1, 40), st.integers(1, 70), st.integers(0, 2**16))
def test_the_output_layer_has_the_plain_products_values_and_gradients(hidden, n, seed):
    """OutputLayer (its own backward, for BLAS's sake) is ``features.T @ w + b`` with the
    gradients autograd gives that expression, on any sizes and a strided slice of features as
    the fit passes them."""
    gen = torch.Generator().manual_seed(seed)
    features = torch.randn(hidden, 2 * n, generator=gen, dtype=torch.float64)[:, n:]
    w = torch.randn(hidden, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    b = torch.randn(3, generator=gen, dtype=torch.float64, requires_grad=True)
    weights = torch.randn(n, 3, generator=gen, dtype=torch.float64)
    out = OutputLayer.apply(w, b, features)
    plain = features.T @ w + b
    torch.testing.assert_close(out, plain)
    grads = torch.autograd.grad((out * weights).sum(), (w, b))
    expected = torch.autograd.grad((plain * weights).sum(), (w, b))
    for got, want in zip(grads, expected, strict=True):
        torch.testing.assert_close(got, want)
    assert torch.autograd.gradcheck(lambda w_, b_: OutputLayer.apply(w_, b_, features), (w, b))


def test_resampled_point_sets_also_regain_the_handle(with_handle, no_handle_prediction):
    config = FitConfig(steps=30, lr=1e-2, resample=3, **FAST)
    before, after, _ = fitted_points(no_handle_prediction, with_handle, config)
    assert in_handle(after).mean() > max(0.04, 4 * in_handle(before).mean())


def test_a_points_carry_moves_the_new_prediction_as_the_last_fit_moved_the_old(with_handle):
    """When the hidden features move (a new view moved theta; here: theta's hidden layers
    perturbed), the carried offset moves each new point as the last fit moved the nearest old
    point, closer than the last offset itself does; on unchanged features it gives back
    the last fit's points. (The parameter prior keeps this offset small enough for the ridge's
    shrinkage to stay under the tolerance; the points prior lets the fit move further.)"""
    config = FitConfig(steps=30, lr=1e-2, warm_carry="points", resample=2,
                       prior="parameters", prior_weight=0.5, **FAST)
    predictor = predictor_of(cup(False))
    fitted = FittedPredictor(predictor, config)
    fitted.reset()
    for observation in with_handle[:3]:
        fitted.add(observation)
    fitted.sample(16)
    last, moved = fitted.offset, fitted._moved
    assert last is not None and moved is not None
    model = predictor.model
    pooled, yaw = predictor.pooled()
    x = predictor.unit_ball(config.points * config.resample, config.seed)
    with torch.no_grad():
        theta = model.theta(pooled)
        same = parametrisation("output", pooled, theta, model, x, yaw, config.points)
        torch.testing.assert_close(
            same.points(same.start + carried_offset(same, moved, model, yaw, config.carry_ridge)),
            same.points(same.start + last[0]), atol=2e-4, rtol=0)
        fan_in, fan_out = model.f_shapes[-1]
        head = fan_in * fan_out + fan_out  # the output layer's parameters close theta
        torch.manual_seed(2)
        moved_theta = theta.clone()
        moved_theta[:, :-head] *= 1 + 0.3 * torch.randn_like(theta[:, :-head])
        new = parametrisation("output", pooled, moved_theta, model, x, yaw, config.points)
        base = new.points(new.start)
        wanted = moved[1][cKDTree(moved[0].numpy()).query(base.numpy())[1]]
        carried = carried_offset(new, moved, model, yaw, config.carry_ridge)
        carry_error = (new.points(new.start + carried) - base - wanted).norm(dim=1).mean()
        offset_error = (new.points(new.start + last[0]) - base - wanted).norm(dim=1).mean()
    # measured: 0.29 mm against the offset's 0.59 mm, for moves of 3.9 mm
    assert float(carry_error) < min(0.75 * float(offset_error),
                                    0.1 * float(wanted.norm(dim=1).mean()))


@pytest.mark.parametrize("bad", [dict(steps=-1), dict(points=4), dict(final_steps=0),
                                 dict(resample=0), dict(warm_steps=-1), dict(patience=-2),
                                 dict(tolerance=-0.1),
                                 dict(warm_carry="points", target="code"),
                                 dict(carry_ridge=-1.0),
                                 dict(lr=-1.0), dict(mask_margin=-1)])
def test_bad_fit_settings_are_refused(bad):
    with pytest.raises(ValueError, match="fit"):
        FitConfig(**bad)


@pytest.mark.parametrize("field, value", [("target", "z"), ("warm_carry", "both"),
                                          ("prior", "pts")])
def test_a_fit_choice_not_allowed_is_refused_naming_the_field_and_the_choices(field, value):
    with pytest.raises(ValueError, match=f"FitConfig.{field} = '{value}' is not allowed; "
                                         "choose one of '"):
        FitConfig(**{field: value})
