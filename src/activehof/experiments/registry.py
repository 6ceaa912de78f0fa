"""The experiments, by name: what ``activehof experiment NAME``, the report and the tests read.

An :class:`ExperimentSpec` names an experiment's config type (a frozen dataclass whose
:func:`~activehof.configs.option` fields are its CLI options: flag, default and help in one
place), its ``default_config(quick)``, its ``run(ctx, cfg)``, the report's heading and the line
on why ours differs from the paper. A new experiment is one module in ``experiments/`` and one
:func:`register_experiment` call below (docs/architecture.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from activehof.experiments import coverage, entropy, multiview, novel_class, robot, stopping
from activehof.experiments.common import Context
from activehof.registries import Registry


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment: how the CLI builds its config and runs it, how the report heads it."""

    name: str
    """The CLI's NAME (``activehof experiment NAME``) and results.json's ``experiment``."""
    config: type
    """Its config dataclass: the :func:`~activehof.configs.option` fields are CLI options."""
    default_config: Callable[[bool], Any]
    """``default_config(quick)``: the paper's settings, or CI-size ones for ``--quick``."""
    run: Callable[[Context, Any], dict]
    """``run(ctx, cfg)``: writes results.csv/json, tables.md, figures; returns results.json's
    data."""
    title: str
    """The report's heading and the CLI's help line."""
    why: str
    """The report's line on why our numbers differ from the paper's."""
    needs_data: bool = True
    """False: it makes its objects itself (no default dataset is built for it)."""
    reads_meshes: bool = True
    """False: its objects are its own, and the CLI refuses ``--meshes`` rather than ignore it."""


EXPERIMENTS: Registry[ExperimentSpec] = Registry("experiment")
"""Name -> spec, in the report's order (the paper's)."""


def register_experiment(spec: ExperimentSpec) -> ExperimentSpec:
    """Add ``spec`` to :data:`EXPERIMENTS` (a name is registered once)."""
    return EXPERIMENTS.add(spec.name, spec)


def experiment_spec(name: str) -> ExperimentSpec:
    """The spec of ``name``; a clear error lists the registered experiments."""
    return EXPERIMENTS.spec(name)


register_experiment(ExperimentSpec(
    "entropy", entropy.EntropyConfig, entropy.default_config, entropy.run,
    "Experiment 1: visibility and reconstruction quality (Table I, Fig. 3)",
    "The paper reconstructs photographs of real shoes with its trained ResNet-34 network; ours "
    "are simulated renders of held-out procedural objects through our model, and we average "
    "entropy over occupied voxels rather than (as the paper's magnitudes suggest) the whole "
    "grid."))
register_experiment(ExperimentSpec(
    "coverage", coverage.CoverageConfig, coverage.default_config, coverage.run,
    "Experiment 2: visibility-based coverage (Table II, Fig. 4)",
    "Our objects are procedural and scanned meshes rendered by the simulator, the ground truth "
    "is exact ray casting on the true mesh, and Active-HOF plans on our model's predictions; "
    "the paper used its real-shoe dataset and fixed captured views."))
register_experiment(ExperimentSpec(
    "multiview", multiview.MultiviewConfig, multiview.default_config, multiview.run,
    "Experiment 3: single vs multi-view reconstruction (Tables III-V)",
    "IoU depends on the voxel grid (ours: 32^3 over the true bounding cube) and on how well the "
    "model is trained; the paper's grid size is not stated."))
register_experiment(ExperimentSpec(
    "novel-class", novel_class.NovelClassConfig, novel_class.default_config, novel_class.run,
    "Experiment 4: generalisation to a novel class (Tables VI-VII)",
    "Our mug and shoe models are trained here from scratch with the same trainer and budget "
    "(--train-config, --train-steps) on procedural mugs and shoes (--train-data, none of them "
    "a test object), not on ShapeNet mugs and real shoes; their IoU is on our 32^3 grid."))
register_experiment(ExperimentSpec(
    "robot", robot.RobotConfig, robot.default_config, robot.run,
    "Experiment 5: the robot system (Table VIII)",
    "Ours is the simulated Jaco2 cell (IK reachability, noisy simulated depth, table-plane "
    "segmentation) on procedural shoes, not the physical robot.", reads_meshes=False))
register_experiment(ExperimentSpec(
    "stopping", stopping.StoppingConfig, stopping.default_config, stopping.run,
    "Stopping at a coverage target: the calibrated stop (Table IX, Fig. 9; ours)",
    "The paper stops on its own estimate and reports no stopping figure; the calibration is "
    "ours, fitted on procedural training objects.",
    # Without --data the evaluation recipe's procedural objects are made on the fly.
    needs_data=False))
