"""Load benchmark of the planner service (``activehof serve``) against the in-process API.

Three measurements in one run, on one scene (a 10 x 7 x 5 cm box seen by the simulated camera)
and one model:

* **overhead at 1 session**: the same episodes (seeds 0..E-1, ``--views`` views each, to the
  cap) stepped in-process (:class:`activehof.serve.sessions.SessionManager`, no gRPC) and
  through the real server process over loopback, interleaved episode by episode so that the
  machine's load hits both alike. A step is one ``observe``: the planner takes in the view and
  chooses the next; rendering the view is outside both timings. The difference is (service -
  in-process) / in-process of the median step; on a loaded machine it is within the noise of
  the planner's own time, so the transport is also measured alone: the same calls with the
  uniform planner (next to no computation), service minus in-process, as a share of the
  in-process step of ``--planner``.
* **load**: 1, 4 and 16 concurrent sessions (threads, one client each), steps per second and
  p50 / p99 step latency, through the service and in-process (threads on one model).
* **memory**: 200 sessions opened, stepped once and closed one after another; the server's
  resident memory every 20 sessions (flat: the last reading within ``--flat-mb`` of the one
  after the first 20).

    OMP_WAIT_POLICY=PASSIVE python benchmarks/serve_load.py            # default model, 128 px
    OMP_WAIT_POLICY=PASSIVE python benchmarks/serve_load.py --quick    # fewer episodes

Both sides run torch with ``--threads`` threads. The last line is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts its OpenMP pool

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def resident_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def make_scene(size: int):
    import trimesh

    from activehof.planning.scene import PlanningScene

    mesh = trimesh.creation.box(extents=(0.10, 0.07, 0.05))
    mesh.apply_translation([0, 0, 0.025])
    return PlanningScene.from_mesh(mesh, size=size, gt_points=1000, gt_reference=64)


def episode(start, observe, scene, seed: int, options: dict) -> list[float]:
    """One episode to the cap; the seconds of each observe call."""
    first, handle = start(seed, options)
    pose, times = first, []
    while pose is not None:
        obs = scene.sensor.capture(pose)
        t0 = time.perf_counter()
        pose = observe(handle, obs)
        times.append(time.perf_counter() - t0)
    return times


def in_process(manager, planner: str, scene):
    """start/observe on a SessionManager in this process (what the server runs per call)."""
    def start(seed: int, options: dict):
        session = manager.start(planner, scene.viewspace, scene.intrinsics,
                                {**options, "seed": seed})
        return session.next_view, session

    def observe(session, obs):
        with session.busy():
            step = session.observe(session.observation(obs.rgb, obs.mask, None,
                                                       obs.camera_to_world))
        if step.done:
            manager.end(session.id)
        return step.next_view

    return start, observe


def remote(target: str, planner: str, scene):
    from activehof.client import PlannerClient

    client = PlannerClient(target, timeout=600)

    def start(seed: int, options: dict):
        session = client.start_session(planner, scene.viewspace, scene.intrinsics,
                                       **{**options, "seed": seed})
        return session.first_view, session

    def observe(session, obs):
        step = session.observe(obs.rgb, obs.mask, obs.camera_to_world)
        if step.done:
            session.end()
        return step.next_view

    return start, observe, client


def concurrent(make, scene, sessions: int, episodes: int, options: dict) -> dict:
    """``sessions`` threads, each running ``episodes`` episodes; throughput and latency."""
    times: list[float] = []
    lock = threading.Lock()

    def worker(i: int) -> None:
        start, observe = make()[:2]
        for e in range(episodes):
            got = episode(start, observe, scene, 1000 * i + e, options)
            with lock:
                times.extend(got)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(sessions)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    return {"sessions": sessions, "steps": len(times), "steps_per_s": len(times) / wall,
            "p50_ms": 1e3 * float(np.percentile(times, 50)),
            "p99_ms": 1e3 * float(np.percentile(times, 99))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--planner", default="active-hof")
    ap.add_argument("--size", type=int, default=128, help="image size (pixels)")
    ap.add_argument("--views", type=int, default=6, help="views per episode")
    ap.add_argument("--episodes", type=int, default=6, help="episodes at 1 session")
    ap.add_argument("--threads", type=int, default=1, help="torch threads, both sides")
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 4, 16])
    ap.add_argument("--memory-sessions", type=int, default=200)
    ap.add_argument("--flat-mb", type=float, default=20.0)
    ap.add_argument("--quick", action="store_true", help="2 episodes, load at 1 and 4")
    args = ap.parse_args()
    if args.quick:
        args.episodes, args.sessions, args.memory_sessions = 2, [1, 4], 60

    import torch

    from activehof.serve.sessions import ServiceLimits, SessionManager, SharedModel

    torch.set_num_threads(args.threads)
    scene = make_scene(args.size)
    options = {"max_views": args.views, "alpha": 1.0, "stop": "own"}  # always to the cap
    limits = ServiceLimits(max_sessions=64)
    local = SessionManager(SharedModel.load(args.model), limits)
    proc = subprocess.Popen(
        [sys.executable, "-m", "activehof.cli", "serve", "--port", "0", "--model", args.model,
         "--threads", str(args.threads), "--max-sessions", "64"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        target = json.loads(proc.stdout.readline())["listening"]
        r_start, r_observe, client = remote(target, args.planner, scene)
        client.wait_ready()
        l_start, l_observe = in_process(local, args.planner, scene)
        for start, observe in ((l_start, l_observe), (r_start, r_observe)):  # warm-up
            episode(start, observe, scene, 999, options)
        local_steps: list[float] = []
        remote_steps: list[float] = []
        for seed in range(args.episodes):  # interleaved: the same load on both
            local_steps += episode(l_start, l_observe, scene, seed, options)
            remote_steps += episode(r_start, r_observe, scene, seed, options)
        local_ms, remote_ms = 1e3 * np.median(local_steps), 1e3 * np.median(remote_steps)
        overhead = {"in_process_ms": float(local_ms), "service_ms": float(remote_ms),
                    "in_process_mean_ms": 1e3 * float(np.mean(local_steps)),
                    "service_mean_ms": 1e3 * float(np.mean(remote_steps)),
                    "overhead_pct": float(100 * (remote_ms - local_ms) / local_ms),
                    "steps": len(local_steps)}
        # The transport alone: the same calls with a planner that computes next to nothing
        # (uniform spread), so that the difference is serialisation, gRPC and decoding.
        u_local, u_remote = in_process(local, "uniform", scene), remote(target, "uniform", scene)
        u_local_steps: list[float] = []
        u_remote_steps: list[float] = []
        for seed in range(args.episodes):
            u_local_steps += episode(*u_local, scene, seed, options)
            u_remote_steps += episode(*u_remote[:2], scene, seed, options)
        transport_ms = 1e3 * float(np.median(u_remote_steps) - np.median(u_local_steps))
        overhead.update(uniform_in_process_ms=1e3 * float(np.median(u_local_steps)),
                        uniform_service_ms=1e3 * float(np.median(u_remote_steps)),
                        transport_ms=transport_ms,
                        transport_pct=float(100 * transport_ms / local_ms))
        print(f"1 session, {len(local_steps)} steps: in-process {local_ms:.1f} ms, service "
              f"{remote_ms:.1f} ms per step (median): difference "
              f"{overhead['overhead_pct']:+.1f} %; transport (uniform planner: "
              f"{overhead['uniform_service_ms']:.2f} vs {overhead['uniform_in_process_ms']:.2f}"
              f" ms) {transport_ms:.2f} ms = {overhead['transport_pct']:.1f} % of the "
              "in-process step", flush=True)
        load = []
        for n in args.sessions:
            episodes = max(1, 8 // n) if n > 1 else 2
            row = {"service": concurrent(lambda: remote(target, args.planner, scene), scene, n,
                                         episodes, options),
                   "in_process": concurrent(lambda: in_process(local, args.planner, scene),
                                            scene, n, episodes, options)}
            load.append(row)
            s, i = row["service"], row["in_process"]
            print(f"{n:2d} sessions: service {s['steps_per_s']:.2f} steps/s, p50 "
                  f"{s['p50_ms']:.0f} ms, p99 {s['p99_ms']:.0f} ms | in-process "
                  f"{i['steps_per_s']:.2f} steps/s, p50 {i['p50_ms']:.0f} ms, p99 "
                  f"{i['p99_ms']:.0f} ms", flush=True)
        memory = [resident_mb(proc.pid)]
        for k in range(1, args.memory_sessions + 1):
            session = client.start_session(args.planner, scene.viewspace, scene.intrinsics,
                                           **{**options, "seed": k})
            obs = scene.sensor.capture(session.first_view)
            session.observe(obs.rgb, obs.mask, obs.camera_to_world)
            session.end()
            if k % 20 == 0:
                memory.append(resident_mb(proc.pid))
        growth = memory[-1] - memory[1] if len(memory) > 2 else 0.0
        healthy = proc.poll() is None and client.server_info()["sessions"] == 0
        print(f"memory over {args.memory_sessions} sessions (MB, every 20): "
              f"{' '.join(f'{m:.0f}' for m in memory)}; growth after the first 20: "
              f"{growth:+.1f} MB; server alive and empty: {healthy}", flush=True)
        print(json.dumps({"model": args.model, "planner": args.planner, "size": args.size,
                          "views": args.views, "threads": args.threads, "overhead": overhead,
                          "load": load, "memory_mb": memory, "memory_growth_mb": growth,
                          "memory_flat": abs(growth) <= args.flat_mb, "healthy": healthy}))
    finally:
        proc.terminate()
        proc.wait(timeout=60)


if __name__ == "__main__":
    main()
