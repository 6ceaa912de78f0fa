"""Golden episodes: every registered planner chooses the same views with the same coverages as
recorded, on any machine.

The record (tests/data/planning_golden.json) pins, for every registered planner, two meshes and
two seeds (and for learned planners two predictors that do not depend on the shipped model),
the chosen candidate indices, the own and true coverages and the stopping rule
(:mod:`activehof.planning.checks`, which a user's own planner can run too). Views must match
exactly, coverages within one voxel of X or one surface point. Every step is computed so that it
does not depend on the CPU (issue 31; ``benchmarks/determinism.py`` perturbs what differs
between CPUs and shows that no episode changes).

To re-record after an *intended* change of behaviour::

    ACTIVEHOF_WRITE_GOLDEN=1 python -m pytest tests/test_planning_golden.py -p no:xdist
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from activehof.planning import REGISTRY
from activehof.planning.checks import (
    GOLDEN_PREDICTORS,
    GOLDEN_SEEDS,
    golden_episode,
    golden_mismatch,
    golden_scenes,
)
from activehof.planning.scene import PlanningScene

GOLDEN = Path(__file__).parent / "data" / "planning_golden.json"
WRITE = os.environ.get("ACTIVEHOF_WRITE_GOLDEN") == "1"


def cases() -> list[tuple[str, str, str, int]]:
    """(mesh, planner, predictor, seed); predictor "-" for planners that need none."""
    out = []
    for mesh in ("box", "cup"):
        for name, spec in REGISTRY.items():
            for predictor in (tuple(GOLDEN_PREDICTORS) if spec.needs_predictor else ("-",)):
                out += [(mesh, name, predictor, seed) for seed in GOLDEN_SEEDS]
    return out


@pytest.fixture(scope="module")
def scenes() -> dict[str, PlanningScene]:
    return golden_scenes()


@pytest.fixture(scope="module")
def golden() -> dict:
    if WRITE:
        if os.environ.get("PYTEST_XDIST_WORKER"):  # each worker would write its share only
            pytest.exit("record the golden episodes in one process: add -p no:xdist", 2)
        return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    if not GOLDEN.exists():
        pytest.fail(f"{GOLDEN} is missing; record it with ACTIVEHOF_WRITE_GOLDEN=1")
    return json.loads(GOLDEN.read_text())


@pytest.fixture(scope="module", autouse=True)
def write_golden(golden):
    yield
    if WRITE:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")


def test_every_registered_planner_has_golden_cases():
    planners = {case[1] for case in cases()}
    assert planners == set(REGISTRY)


@pytest.mark.parametrize(("mesh", "planner", "predictor", "seed"), cases(),
                         ids=lambda v: str(v))
def test_episode_matches_the_record(scenes, golden, mesh, planner, predictor, seed):
    scene = scenes[mesh]
    factory = GOLDEN_PREDICTORS.get(predictor)
    result = golden_episode(scene, REGISTRY[planner], None if factory is None else factory(scene),
                            seed)
    name = f"{mesh}/{planner}/{predictor}/s{seed}"
    if WRITE:
        golden[name] = result
        return
    assert name in golden, f"no recorded episode {name}; record it with ACTIVEHOF_WRITE_GOLDEN=1"
    assert golden_mismatch(result, golden[name]) is None, golden_mismatch(result, golden[name])
