"""Renderer throughput: RGB + mask + depth images per second at 128^2 and 224^2.

Ours (activehof.capture.SimulatedCamera: Embree ray casting + texture lookup) beside a reference
in the same run: the same images (flat shading, mask, z-depth) rendered through trimesh's own
ray path (`trimesh.ray.ray_pyembree.RayMeshIntersector`, the route trimesh users take).
pyrender/OSMesa was not used: it needs system OSMesa, which a pip install does not bring.

    python benchmarks/capture.py [--quick]

The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import trimesh

from activehof.capture.camera_sim import SimulatedCamera
from activehof.geometry.camera import Intrinsics
from activehof.objects.mesh import load_mesh, viewspace_around

REAL_DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-dev"


def ours_rate(mesh, poses, size: int, supersample: int) -> float:
    camera = SimulatedCamera(mesh, Intrinsics.square(size), supersample=supersample)
    camera.capture(poses[0])
    t0 = time.perf_counter()
    for pose in poses:
        camera.capture(pose)
    return len(poses) / (time.perf_counter() - t0)


def trimesh_reference_rate(mesh, poses, size: int) -> float:
    """RGB (flat shading), mask and depth through trimesh's own Embree ray intersector."""
    k = Intrinsics.square(size)
    dirs = k.ray_directions().reshape(-1, 3)
    intersector = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh)
    t0 = time.perf_counter()
    for pose in poses:
        world_dirs = dirs @ pose[:3, :3].T
        origins = np.broadcast_to(pose[:3, 3], world_dirs.shape)
        tri, ray, loc = intersector.intersects_id(origins, world_dirs, multiple_hits=False,
                                                  return_locations=True)
        depth = np.zeros(len(dirs))
        depth[ray] = (loc - pose[:3, 3]) @ pose[:3, 2]
        shade = np.abs(np.einsum("rd,rd->r", mesh.face_normals[tri], world_dirs[ray]))
        rgb = np.zeros((len(dirs), 3))
        rgb[ray] = shade[:, None]
    return len(poses) / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one mesh, fewer views")
    args = parser.parse_args()
    paths = sorted(REAL_DEV.glob("*/mesh.obj"))[: 1 if args.quick else 3]
    if not paths:
        raise SystemExit(f"no meshes under {REAL_DEV}")
    n_views = 12 if args.quick else 48
    rows = []
    for path in paths:
        mesh = load_mesh(path)
        for size in (128, 224):
            space = viewspace_around(mesh, Intrinsics.square(size))
            poses = space.poses(space.fibonacci(n_views))
            rows.append({
                "mesh": path.parent.name, "faces": len(mesh.faces), "size": size,
                "ours_img_s": ours_rate(mesh, poses, size, 1),
                "ours_ss2_img_s": ours_rate(mesh, poses, size, 2),
                "trimesh_ref_img_s": trimesh_reference_rate(mesh, poses, size),
            })
    print(f"{'mesh':28s} {'faces':>6s} {'size':>5s} {'ours':>9s} {'ours ss2':>9s} "
          f"{'trimesh':>9s} {'speedup':>8s}")
    for r in rows:
        print(f"{r['mesh']:28s} {r['faces']:6d} {r['size']:5d} {r['ours_img_s']:9.1f} "
              f"{r['ours_ss2_img_s']:9.1f} {r['trimesh_ref_img_s']:9.2f} "
              f"{r['ours_img_s'] / r['trimesh_ref_img_s']:7.0f}x")
    summary = {size: float(np.median([r["ours_img_s"] for r in rows if r["size"] == size]))
               for size in (128, 224)}
    print(json.dumps({"img_s_128": summary[128], "img_s_224": summary[224],
                      "reference_img_s_128": float(np.median(
                          [r["trimesh_ref_img_s"] for r in rows if r["size"] == 128])),
                      "rows": rows}))


if __name__ == "__main__":
    main()
