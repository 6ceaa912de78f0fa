"""Golden episodes: every planner chooses the same views with the same coverages as recorded.

The record (tests/data/planning_golden.json) was written before the planning layer was
restructured (issue 14) and pins its behaviour: for every registered planner, two meshes and two
seeds, the chosen candidate indices, the planner's own coverage estimates, the true coverages
and the stopping rule. Learned planners run on two predictors that do not depend on the shipped
model: the true surface shrunk towards its centre (changes with every view), and a small
randomly initialised Multi-HOF network (fixed torch seed, fp32).

To re-record after an *intended* change of behaviour::

    ACTIVEHOF_WRITE_GOLDEN=1 python -m pytest tests/test_planning_golden.py
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import ShrunkSurface

from activehof.objects.mesh import normalize_mesh
from activehof.planning.base import UnreachableCoverageError
from activehof.planning.episode import EpisodeSettings
from activehof.planning.scene import PlanningScene, plan

GOLDEN = Path(__file__).parent / "data" / "planning_golden.json"
WRITE = os.environ.get("ACTIVEHOF_WRITE_GOLDEN") == "1"
PLANNER_NAMES = ("active-hof", "active-hof-static", "active-hof-depth", "oracle", "set-cover",
                 "info-gain", "random", "uniform")
LEARNED = ("active-hof", "active-hof-static", "active-hof-depth")
SEEDS = (0, 1)


def tiny_network():
    torch = pytest.importorskip("torch")
    from activehof.model.config import ModelConfig
    from activehof.model.network import MultiHOF
    from activehof.model.predictor import Predictor

    torch.manual_seed(0)
    config = ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6, f_hidden=(32,),
                         g2_hidden=(32,))
    return Predictor(MultiHOF(config), device="cpu")


def meshes() -> dict[str, trimesh.Trimesh]:
    from activehof.objects.procedural import generate

    box = trimesh.creation.box(extents=(0.12, 0.08, 0.06))
    box.apply_translation([0, 0, 0.03])
    return {"box": box, "cup": normalize_mesh(generate("cup", 0))}


@pytest.fixture(scope="module")
def scenes() -> dict[str, PlanningScene]:
    return {name: PlanningScene.from_mesh(mesh, size=48, gt_points=1500, gt_reference=96)
            for name, mesh in meshes().items()}


def cases() -> list[tuple[str, str, str, int]]:
    """(mesh, planner, predictor, seed); predictor "-" for planners that need none."""
    out = []
    for mesh in ("box", "cup"):
        for planner in PLANNER_NAMES:
            for predictor in (("surface", "network") if planner in LEARNED else ("-",)):
                out += [(mesh, planner, predictor, seed) for seed in SEEDS]
    return out


def run_case(scene: PlanningScene, planner: str, predictor: str, seed: int) -> dict:
    net = {"surface": lambda: ShrunkSurface(scene.mesh), "network": tiny_network,
           "-": lambda: None}[predictor]()
    try:
        settings = EpisodeSettings(alpha=0.9, max_views=6, seed=seed, candidates=16, stop="own")
        record, _ = plan(scene, planner, settings, net)
    except UnreachableCoverageError:
        return {"error": "UnreachableCoverageError"}
    return {"indices": [s.index for s in record.steps], "coverage_pred": record.coverage_pred,
            "coverage_true": record.coverage_true, "stopped_by": record.stopped_by}


def key(mesh: str, planner: str, predictor: str, seed: int) -> str:
    return f"{mesh}/{planner}/{predictor}/s{seed}"


@pytest.fixture(scope="module")
def golden() -> dict:
    if WRITE:
        return {}
    if not GOLDEN.exists():
        pytest.fail(f"{GOLDEN} is missing; record it with ACTIVEHOF_WRITE_GOLDEN=1")
    return json.loads(GOLDEN.read_text())


@pytest.fixture(scope="module", autouse=True)
def write_golden(golden):
    yield
    if WRITE:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")


@pytest.mark.parametrize(("mesh", "planner", "predictor", "seed"), cases(),
                         ids=lambda v: str(v))
def test_episode_matches_the_record(scenes, golden, mesh, planner, predictor, seed):
    result = run_case(scenes[mesh], planner, predictor, seed)
    name = key(mesh, planner, predictor, seed)
    if WRITE:
        golden[name] = result
        return
    expected = golden[name]
    if "error" in expected:
        assert result == expected
        return
    assert result["indices"] == expected["indices"]
    assert result["stopped_by"] == expected["stopped_by"]
    for field in ("coverage_pred", "coverage_true"):
        if expected[field] is None:
            assert result[field] is None
        else:
            np.testing.assert_allclose(result[field], expected[field], atol=1e-9)
