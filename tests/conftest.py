"""Shared fixtures: the real development meshes beside the repository, and small primitives."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from activehof.planning.checks import ShrunkSurface  # noqa: F401 (the tests' stand-in)

REAL_DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-dev"


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a module of tiny tensors: on a loaded 2-core machine OpenMP's
    spinning made two threads 7-15x slower. Use it with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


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
