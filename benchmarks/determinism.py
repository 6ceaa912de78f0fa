"""Determinism benchmark: do the golden planning episodes depend on the CPU they run on?

The golden episodes (tests/test_planning_golden.py, every registered planner) must replay on
any machine. What differs between machines is which kernels the libraries pick for the CPU:
Embree's float32 intersectors (AVX2 or AVX-512), torch's float32 kernels, numba's vector
width, OpenBLAS's and numpy's loops. This script reruns every golden episode once per such
difference, each in a fresh process with the difference forced on this machine, and counts the
episodes whose views or coverages (beyond one voxel) differ from the plain run and from the
record:

* ``embree-ulp``: every Embree hit distance moved by -1, 0 or +1 float32 ulp at random;
* ``torch-default``: torch's kernels for no SIMD (``ATEN_CPU_CAPABILITY=default``), oneDNN
  limited to SSE4.1;
* ``numba-generic``: the numba kernels compiled for baseline x86-64 (another vector width);
* ``openblas-sandybridge``, ``numpy-x86v2``: other BLAS and numpy loops;
* ``float32-network+torch-default``: the tiny network in float32 (as the shipped model runs)
  with torch's other kernels: what the golden test's float64 network avoids.

    python benchmarks/determinism.py            # every variation (~8 min on 2 cores)
    python benchmarks/determinism.py --only embree-ulp

The last line is a JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

GOLDEN = Path(__file__).resolve().parents[1] / "tests" / "data" / "planning_golden.json"
VARIATIONS: dict[str, dict[str, str]] = {
    "host": {},
    "embree-ulp": {"DETERMINISM_EMBREE_ULP": "1"},
    "torch-default": {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41"},
    "numba-generic": {"NUMBA_CPU_NAME": "generic"},
    "openblas-sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "numpy-x86v2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"},
    "float32-network+torch-default": {"DETERMINISM_FLOAT32_NETWORK": "1",
                                      "ATEN_CPU_CAPABILITY": "default"},
}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def perturb_embree() -> None:
    """Move every Embree hit distance by -1, 0 or +1 float32 ulp (seeded)."""
    import numpy as np

    from activehof.geometry import raycast

    original = raycast.MeshRaycaster._run
    rng = np.random.default_rng(123)

    def run(self, origins, directions, output):
        out = dict(original(self, origins, directions, output))
        t = out["tfar"].astype(np.float32)
        step = rng.integers(-1, 2, size=t.shape)
        up, down = np.nextafter(t, np.float32(np.inf)), np.nextafter(t, np.float32(0))
        out["tfar"] = np.where(step > 0, up, np.where(step < 0, down, t))
        return out

    raycast.MeshRaycaster._run = run


def child(out: Path) -> None:
    """Run every golden episode and write them to ``out``."""
    if os.environ.get("DETERMINISM_EMBREE_ULP"):
        perturb_embree()
    from activehof.planning import REGISTRY, checks

    predictors = dict(checks.GOLDEN_PREDICTORS)
    if os.environ.get("DETERMINISM_FLOAT32_NETWORK"):
        predictors["network"] = lambda scene: checks.tiny_multihof(scene, float64=False)
    scenes = checks.golden_scenes()
    episodes = {}
    for spec in REGISTRY.values():
        episodes.update(checks.golden_episodes(spec, predictors, scenes))
    out.write_text(json.dumps(episodes))


def differing(a: dict, b: dict) -> list[str]:
    from activehof.planning.checks import golden_mismatch

    return sorted(k for k in a if k in b and golden_mismatch(a[k], b[k]) is not None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", choices=[v for v in VARIATIONS if v != "host"])
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return
    names = ["host"] + ([args.only] if args.only else [v for v in VARIATIONS if v != "host"])
    print(f"cpu: {cpu_model()}; every golden episode per variation, each in a fresh process",
          file=sys.stderr)
    runs: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            env = {**os.environ, **VARIATIONS[name],
                   "NUMBA_CACHE_DIR": str(Path(tmp) / f"numba-{name}")}
            out = Path(tmp) / f"{name}.json"
            subprocess.run([sys.executable, __file__, "--child", str(out)], env=env, check=True)
            runs[name] = json.loads(out.read_text())
    golden = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    rows = []
    print(f"{'variation':32s} {'episodes':>8s} {'differ from host':>16s} "
          f"{'differ from record':>18s}")
    for name in names:
        vs_host = differing(runs[name], runs["host"])
        vs_record = differing(runs[name], golden)
        rows.append({"variation": name, "episodes": len(runs[name]),
                     "differ_from_host": vs_host, "differ_from_record": vs_record})
        print(f"{name:32s} {len(runs[name]):8d} {len(vs_host):16d} {len(vs_record):18d}"
              + (f"   {', '.join(vs_host[:4])}{' ...' if len(vs_host) > 4 else ''}"
                 if vs_host else ""))
    print(json.dumps({"benchmark": "determinism", "cpu": cpu_model(), "rows": rows}))


if __name__ == "__main__":
    main()
