"""Pure geometry on numpy arrays: cameras, the viewing space, visibility and voxels."""

from activehof.geometry.camera import (
    Intrinsics,
    backproject_depth,
    camera_centers,
    invert_rigid,
    look_at,
    project,
    world_to_camera,
)
from activehof.geometry.viewspace import ViewSpace, epsilon_net_count

__all__ = [
    "Intrinsics",
    "ViewSpace",
    "backproject_depth",
    "camera_centers",
    "epsilon_net_count",
    "invert_rigid",
    "look_at",
    "project",
    "world_to_camera",
]
