"""Checks that a planner keeps the planner contract and replays its golden episodes.

:func:`check_planner` is to a planner what scikit-learn's ``check_estimator`` is to an
estimator: give it the :class:`~activehof.planning.registry.PlannerSpec` of your own planner
(registered or not) and it runs the contract every built-in planner passes, then the golden
episodes, small enough for a test::

    from activehof.planning.checks import check_planner
    episodes = check_planner(my_spec)                  # the contract; returns the episodes
    check_planner(my_spec, golden=episodes)            # later: the same choices as recorded

The contract: ``next_view`` before ``reset`` raises RuntimeError; indices lie in the offered
candidates, which stay unchanged; a second ``reset`` with the same first observation replays
the first; the own coverage is None or in [0, 1]; the same seed gives the same episode.

The golden episodes run on a box and a procedural cup, two seeds each, and for a planner that
needs a predictor on two stand-ins that do not depend on the shipped model: the true surface
shrunk towards its centre (:class:`ShrunkSurface`) and a small randomly initialised Multi-HOF
in float64 (:func:`tiny_multihof`). A recorded episode is replayed when its views are the same
and each coverage is within one voxel of X (own estimate) or one surface point (true
coverage). Every step of them is computed so that it does not depend on the CPU (float64
predictions, the float64 hit on Embree's triangle, kernels without fast-math reassociation:
``benchmarks/determinism.py``), so the record holds on any machine.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import trimesh

from activehof.objects.mesh import normalize_mesh, sample_surface
from activehof.planning.base import FixedCandidates, Planner, ResampledCandidates, first_view
from activehof.planning.belief import PredictorLike
from activehof.planning.episode import EpisodeSettings
from activehof.planning.registry import PlannerSpec
from activehof.planning.scene import PlanningScene, plan

GOLDEN_SEEDS = (0, 1)
CONTRACT_STEPS = 3

PredictorFactory = Callable[[PlanningScene], PredictorLike]
"""A fresh predictor for one episode on a scene."""


class PlannerCheckError(AssertionError):
    """A planner broke the contract or did not replay its golden episodes."""


class ShrunkSurface:
    """A stand-in for :class:`activehof.model.Predictor` that needs no model: it samples the
    true surface, shrunk towards its centre until it has seen a few views (so that P changes
    with every view, as a prediction does)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.mesh, self.num_views = mesh, 0

    def reset(self, origin: np.ndarray | None = None) -> None:
        self.num_views = 0

    def add(self, observation: Any) -> None:
        self.num_views += 1

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        points = sample_surface(self.mesh, n, seed=seed)[0]
        center = self.mesh.bounds.mean(axis=0)
        shrunk: np.ndarray = center + (points - center) * min(1.0, 0.7 + 0.1 * self.num_views)
        return shrunk


def tiny_multihof(scene: PlanningScene | None = None, float64: bool = True) -> PredictorLike:
    """A small Multi-HOF, randomly initialised (torch seed 0) and computing in float64, the
    same on every CPU.

    It is built with float64 as torch's default dtype, so that its initialisers draw in
    float64: torch draws float32 normals and uniforms with kernels chosen by the CPU (AVX2 or
    not), which gave weights, and so predictions, that differed between machines.
    ``float64=False`` builds it in float32 as before (``benchmarks/determinism.py`` shows why
    not).
    """
    import torch

    from activehof.model.config import ModelConfig
    from activehof.model.network import MultiHOF
    from activehof.model.predictor import Predictor

    config = ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6, f_hidden=(32,),
                         g2_hidden=(32,))
    default = torch.get_default_dtype()
    torch.manual_seed(0)
    torch.set_default_dtype(torch.float64 if float64 else default)
    try:
        model = MultiHOF(config)
    finally:
        torch.set_default_dtype(default)
    return Predictor(model, device="cpu")


GOLDEN_PREDICTORS: dict[str, PredictorFactory] = {
    "surface": lambda scene: ShrunkSurface(scene.mesh),
    "network": tiny_multihof,
}


def contract_scene() -> PlanningScene:
    """A 10 x 7 x 5 cm box on the table, seen at 40 px (what the contract runs on)."""
    mesh = trimesh.creation.box(extents=(0.10, 0.07, 0.05))
    mesh.apply_translation([0, 0, 0.025])
    return PlanningScene.from_mesh(mesh, size=40, gt_points=1000, gt_reference=64)


def golden_scenes() -> dict[str, PlanningScene]:
    """The golden episodes' scenes: a 12 x 8 x 6 cm box and procedural cup 0, at 48 px."""
    from activehof.objects.procedural import generate

    box = trimesh.creation.box(extents=(0.12, 0.08, 0.06))
    box.apply_translation([0, 0, 0.03])
    meshes = {"box": box, "cup": normalize_mesh(generate("cup", 0))}
    return {name: PlanningScene.from_mesh(mesh, size=48, gt_points=1500, gt_reference=96)
            for name, mesh in meshes.items()}


def _fail(spec: PlannerSpec, rule: str) -> PlannerCheckError:
    return PlannerCheckError(f"planner {spec.name!r}: {rule}")


def _build(scene: PlanningScene, spec: PlannerSpec, predictor: PredictorFactory | None,
           seed: int = 0) -> Planner:
    return spec.make(scene.viewspace, EpisodeSettings(alpha=0.9, seed=seed),
                     None if predictor is None else predictor(scene), scene.ground_truth)


def _drive(scene: PlanningScene, spec: PlannerSpec, planner: Planner) -> list[int]:
    """reset + CONTRACT_STEPS x (next_view, update), checking every index and the candidates."""
    source = ResampledCandidates(scene.viewspace, 12, seed=3)
    candidates_of = FixedCandidates(source(1)) if spec.fixed_candidates else source
    planner.reset(scene.sensor.capture(first_view(scene.viewspace, 0)))
    chosen = []
    for k in range(1, CONTRACT_STEPS + 1):
        candidates = candidates_of(k)
        offered = candidates.copy()
        index = planner.next_view(candidates)
        if not isinstance(index, int) or not 0 <= index < len(candidates):
            raise _fail(spec, f"next_view returned {index!r}, not an int index into the "
                              f"{len(candidates)} candidates")
        if not np.array_equal(candidates, offered):
            raise _fail(spec, "next_view changed the candidate poses it was given")
        planner.update(scene.sensor.capture(candidates[index]))
        chosen.append(index)
    return chosen


def check_contract(spec: PlannerSpec, predictor: PredictorFactory | None = None,
                   scene: PlanningScene | None = None) -> None:
    """Raise :class:`PlannerCheckError` naming the first rule of the contract the planner
    breaks (see the module docstring); ``predictor``: for planners that need one (default
    :class:`ShrunkSurface`)."""
    scene = scene or contract_scene()
    if predictor is None and spec.needs_predictor:
        predictor = GOLDEN_PREDICTORS["surface"]
    probe = _build(scene, spec, predictor)
    try:
        probe.next_view(ResampledCandidates(scene.viewspace, 12, seed=3)(1))
    except RuntimeError as exc:
        if "reset" not in str(exc):
            raise _fail(spec, f"next_view before reset raised {exc!r}, which does not say to "
                              "call reset") from exc
    else:
        raise _fail(spec, "next_view before reset did not raise RuntimeError")
    planner = _build(scene, spec, predictor)
    first = _drive(scene, spec, planner)
    again = _drive(scene, spec, planner)
    if again != first:
        raise _fail(spec, f"a second reset chose {again}, the first {first}: reset must clear "
                          "every state of the last episode")
    coverage = planner.predicted_coverage()
    if coverage is not None and not 0.0 <= coverage <= 1.0:
        raise _fail(spec, f"predicted_coverage() is {coverage}, not None or in [0, 1]")
    settings = EpisodeSettings(alpha=0.9, max_views=CONTRACT_STEPS + 1, seed=2, candidates=12)
    runs = [plan(scene, spec, settings, None if predictor is None else predictor(scene))[0]
            for _ in range(2)]
    if ([s.index for s in runs[0].steps] != [s.index for s in runs[1].steps]
            or runs[0].coverage_true != runs[1].coverage_true):
        raise _fail(spec, "two episodes with the same seed differ: draw every random choice "
                          "from the settings' seed")


def golden_episode(scene: PlanningScene, spec: PlannerSpec,
                   predictor: PredictorLike | None, seed: int) -> dict[str, Any]:
    """One golden episode as plain data: the chosen candidates, the own and true coverages,
    the stopping rule and |X| per step (None for planners without a voxel belief); or the
    error that ended it (a ValueError, such as masks that carve away the whole prediction of
    an untrained network, is an outcome to replay too)."""
    settings = EpisodeSettings(alpha=0.9, max_views=6, seed=seed, candidates=16, stop="own",
                               snapshots=True)
    try:
        record, _ = plan(scene, spec, settings, predictor)
    except ValueError as exc:  # UnreachableCoverageError among them
        return {"error": type(exc).__name__, "message": str(exc)}
    voxels = [None if s.snapshot is None
              else len(s.snapshot.covered_voxels) + len(s.snapshot.uncovered_voxels)
              for s in record.steps]
    return {"indices": [s.index for s in record.steps], "coverage_pred": record.coverage_pred,
            "coverage_true": record.coverage_true, "stopped_by": record.stopped_by,
            "voxels": None if None in voxels else voxels,
            "surface_points": len(scene.ground_truth.points)}


def golden_episodes(spec: PlannerSpec, predictors: Mapping[str, PredictorFactory] | None = None,
                    scenes: Mapping[str, PlanningScene] | None = None) -> dict[str, Any]:
    """Every golden episode of a planner, keyed "mesh/planner/predictor/s<seed>" (predictor
    "-" for planners that need none); ``predictors`` default to :data:`GOLDEN_PREDICTORS`."""
    scenes = scenes or golden_scenes()
    if not spec.needs_predictor:
        chosen: Mapping[str, PredictorFactory | None] = {"-": None}
    else:
        chosen = predictors or GOLDEN_PREDICTORS
    out = {}
    for mesh, scene in scenes.items():
        for label, factory in chosen.items():
            for seed in GOLDEN_SEEDS:
                predictor = None if factory is None else factory(scene)
                out[f"{mesh}/{spec.name}/{label}/s{seed}"] = golden_episode(scene, spec,
                                                                            predictor, seed)
    return out


def golden_mismatch(result: Mapping[str, Any], expected: Mapping[str, Any]) -> str | None:
    """What differs between an episode and its record (None: it replays): the views exactly,
    the own coverage within one voxel of X, the true coverage within one surface point."""
    if "error" in expected or "error" in result:
        return None if dict(result) == dict(expected) else f"{result} against {expected}"
    for field in ("indices", "stopped_by"):
        if result[field] != expected[field]:
            return f"{field} {result[field]} against the recorded {expected[field]}"
    voxels = expected.get("voxels")
    tolerances = {"coverage_pred": None if voxels is None else 1.0 / np.asarray(voxels),
                  "coverage_true": 1.0 / expected["surface_points"]}
    for field, tol in tolerances.items():
        got, want = result[field], expected[field]
        if (got is None) != (want is None):
            return f"{field} {got} against the recorded {want}"
        if want is None:
            continue
        limit = 1e-9 if tol is None else tol + 1e-12
        off = np.abs(np.asarray(got) - np.asarray(want))
        if np.any(off > limit):
            return f"{field} {np.round(got, 4).tolist()} against the recorded " \
                   f"{np.round(want, 4).tolist()} (more than one voxel or point apart)"
    return None


def check_planner(spec: PlannerSpec, predictors: Mapping[str, PredictorFactory] | None = None,
                  golden: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run the contract, then the golden episodes; return the episodes (save them as the
    planner's record). With ``golden`` (an earlier return value) every episode must replay
    it; a :class:`PlannerCheckError` lists those that do not."""
    predictor = None
    if spec.needs_predictor:
        predictor = (predictors or GOLDEN_PREDICTORS).get("surface") or next(
            iter((predictors or GOLDEN_PREDICTORS).values()))
    check_contract(spec, predictor)
    episodes = golden_episodes(spec, predictors)
    if golden is not None:
        problems = [f"{key}: {why}" for key, result in episodes.items()
                    if (why := golden_mismatch(result, golden[key]) if key in golden
                        else "no recorded episode") is not None]
        if problems:
            raise _fail(spec, "does not replay its golden episodes:\n  " + "\n  ".join(problems))
    return episodes
