"""Shared fixtures: the real development meshes beside the repository, and small primitives."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

REAL_DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-dev"


@pytest.fixture(scope="session")
def real_dev() -> Path:
    if not REAL_DEV.exists():
        pytest.skip("shared/data/real-dev is not beside the repository")
    return REAL_DEV


@pytest.fixture()
def box_mesh() -> trimesh.Trimesh:
    """A 10 x 6 x 4 cm box resting on z = 0, centred in x/y."""
    box = trimesh.creation.box((0.10, 0.06, 0.04))
    box.apply_translation((0, 0, 0.02))
    return box


@pytest.fixture(scope="session")
def real_meshes(real_dev) -> list[Path]:
    """The mesh.obj of every real development object."""
    return sorted(real_dev.glob("*/mesh.obj"))


class ShrunkSurface:
    """A perfect stand-in for activehof.model.Predictor: samples the true surface, shrunk
    towards the centre until it has seen a few views (so that P changes with every view)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.mesh, self.num_views = mesh, 0

    def reset(self, origin=None) -> None:
        self.num_views = 0

    def add(self, observation) -> None:
        self.num_views += 1

    def sample(self, n: int, seed: int = 0):
        from activehof.objects.mesh import sample_surface

        points = sample_surface(self.mesh, n, seed=seed)[0]
        center = self.mesh.bounds.mean(axis=0)
        return center + (points - center) * min(1.0, 0.7 + 0.1 * self.num_views)
