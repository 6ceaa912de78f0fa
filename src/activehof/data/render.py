"""Render one object over the viewing space: shared by `activehof capture` and `data build`."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from activehof.capture.camera_sim import Lighting, SimulatedCamera
from activehof.capture.noise import DepthNoise
from activehof.data.store import ObjectViews
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.objects.mesh import viewspace_around

SAMPLERS = ("grid", "fibonacci", "uniform")
GRID_ELEVATIONS_DEG = (15.0, 35.0, 55.0, 75.0)


@dataclass(frozen=True)
class RenderConfig:
    """How the views of one object are rendered."""

    views: int = 48
    """Number of views (the grid sampler needs a multiple of 4: 4 rings)."""
    size: int = 128
    """Square image side in pixels (a D435 centre crop resized, Intrinsics.square)."""
    sampler: str = "grid"
    """Where on the hemisphere: grid (the paper's fixed rings), fibonacci or uniform."""
    radius: float | None = None
    """Camera distance in metres; None = fit the object with a margin (fit_radius)."""
    supersample: int = 2
    """Rays per pixel along each axis, averaged (anti-aliasing)."""
    table: bool = False
    """Render the table plane z = 0 around the object."""
    depth_noise: bool = False
    """Apply the RealSense-like depth noise model."""
    random_lighting: bool = True
    """A different random light per view (appearance augmentation)."""
    seed: int = 0
    """Seed for uniform sampling, lighting and noise."""

    def to_dict(self) -> dict:
        return asdict(self)


def view_centers(space: ViewSpace, config: RenderConfig) -> np.ndarray:
    """Camera centres (V, 3) for the configured sampler."""
    if config.sampler == "grid":
        if config.views % len(GRID_ELEVATIONS_DEG):
            raise ValueError(f"the grid sampler needs a multiple of {len(GRID_ELEVATIONS_DEG)} "
                             f"views (rings of equal size), got {config.views}; use "
                             "--sampler fibonacci for any count")
        return space.grid(config.views // len(GRID_ELEVATIONS_DEG), GRID_ELEVATIONS_DEG)
    if config.sampler == "fibonacci":
        return space.fibonacci(config.views)
    if config.sampler == "uniform":
        return space.sample_uniform(config.views, np.random.default_rng(config.seed))
    raise ValueError(f"unknown sampler {config.sampler!r}; use one of {', '.join(SAMPLERS)}")


def render_object(mesh: trimesh.Trimesh, config: RenderConfig, progress=None
                  ) -> tuple[ObjectViews, ViewSpace]:
    """Render every view of ``mesh``; returns the views and the view space used.

    ``progress``: optional callable invoked once per rendered view (e.g. a tqdm ``update``).
    """
    intrinsics = Intrinsics.square(config.size)
    space = viewspace_around(mesh, intrinsics, config.radius)
    poses = space.poses(view_centers(space, config))
    rng = np.random.default_rng(config.seed)
    camera = SimulatedCamera(mesh, intrinsics, supersample=config.supersample, table=config.table,
                             depth_noise=DepthNoise() if config.depth_noise else None,
                             seed=config.seed)
    rgb, mask, depth = [], [], []
    for pose in poses:
        if config.random_lighting:
            camera.lighting = Lighting.random(rng)
        obs = camera.capture(pose)
        rgb.append(obs.rgb)
        mask.append(obs.mask)
        depth.append(obs.depth)
        if progress is not None:
            progress()
    views = ObjectViews(rgb=np.stack(rgb), mask=np.stack(mask), depth=np.stack(depth),
                        camera_to_world=poses)
    return views, space
