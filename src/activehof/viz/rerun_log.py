"""Planning episodes as a Rerun recording (``.rrd``), for the Rerun viewer (``rerun FILE.rrd``).

Timeline ``view`` (1, 2, ...). Entities, per planner NAME (world frame, metres, z up):

- ``world/mesh``: the true mesh (static);
- ``world/NAME/view_K``: the K-th camera, ``Transform3D`` (camera_to_world) + ``Pinhole``
  (OpenCV axes: x right, y down, z forward) with its ``rgb``, ``mask`` and ``depth`` images;
- ``world/NAME/belief``: the planner's point set P after view K (``Points3D``), with
  ``covered`` and ``uncovered`` voxel centres and the ``candidates`` it chose from;
- ``coverage/NAME/true`` and ``coverage/NAME/own``: the coverage after view K (``Scalars``).

Needs the optional ``rerun-sdk`` package (``pip install 'activehof[viz]'``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from activehof.geometry.camera import Intrinsics
from activehof.viz.episode_page import PageEpisode

TIMELINE = "view"


def require_rerun_sdk():
    """The ``rerun`` module, or ValueError saying how to install it (checked before any work)."""
    try:
        import rerun as rr
    except ImportError:
        raise ValueError("--rerun needs the Rerun SDK: pip install 'activehof[viz]' "
                         "(or pip install rerun-sdk)") from None
    return rr


def write_rerun(path: str | Path, episodes: list[PageEpisode], mesh: trimesh.Trimesh | None,
                intrinsics: Intrinsics, application_id: str = "activehof") -> Path:
    """Write the episodes to ``path`` (a temporary file renamed into place)."""
    rr = require_rerun_sdk()
    path = Path(path)
    if not episodes:
        raise ValueError("a Rerun recording needs at least one episode")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    rec = rr.RecordingStream(application_id)
    rec.save(tmp)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if mesh is not None:
        rec.log("world/mesh", rr.Mesh3D(vertex_positions=np.asarray(mesh.vertices, np.float32),
                                        triangle_indices=np.asarray(mesh.faces, np.uint32),
                                        albedo_factor=[0.7, 0.7, 0.7, 0.5]), static=True)
    k = intrinsics.matrix
    for ep in episodes:
        root = f"world/{ep.name}"
        for i, (step, obs) in enumerate(zip(ep.record.steps, ep.record.observations,
                                            strict=True), start=1):
            rec.set_time(TIMELINE, sequence=i)
            cam = f"{root}/view_{i}"
            rec.log(cam, rr.Transform3D(translation=step.pose[:3, 3], mat3x3=step.pose[:3, :3]))
            rec.log(cam, rr.Pinhole(image_from_camera=k, width=intrinsics.width,
                                    height=intrinsics.height,
                                    camera_xyz=rr.ViewCoordinates.RDF))
            rec.log(f"{cam}/rgb", rr.Image(obs.rgb))
            rec.log(f"{cam}/mask", rr.SegmentationImage(obs.mask.astype(np.uint8)))
            rec.log(f"{cam}/depth", rr.DepthImage(np.nan_to_num(obs.depth).astype(np.float32),
                                                  meter=1.0))
            snap = step.snapshot
            if snap is not None:
                rec.log(f"{root}/belief", rr.Points3D(snap.points, colors=[148, 103, 189],
                                                      radii=0.002))
                rec.log(f"{root}/covered", rr.Points3D(snap.covered_voxels, colors=[44, 160, 44],
                                                       radii=snap.voxel_size / 2))
                rec.log(f"{root}/uncovered", rr.Points3D(snap.uncovered_voxels,
                                                         colors=[255, 127, 14],
                                                         radii=snap.voxel_size / 2))
                if snap.candidates is not None:
                    rec.log(f"{root}/candidates", rr.Points3D(snap.candidates, radii=0.005))
            if step.coverage_true is not None:
                rec.log(f"coverage/{ep.name}/true", rr.Scalars(step.coverage_true))
            if step.coverage_pred is not None:
                rec.log(f"coverage/{ep.name}/own", rr.Scalars(step.coverage_pred))
    rec.flush()
    rec.disconnect()
    tmp.replace(path)
    return path
