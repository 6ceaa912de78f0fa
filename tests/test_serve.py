"""The planner service: the real ``activehof serve`` process and the real client over loopback."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("grpc")

from activehof.client import PlannerClient, PlannerServiceError  # noqa: E402
from activehof.serve import protocol  # noqa: E402

MAX_SESSIONS = 20
IDLE_S = 6.0
MAX_MESSAGE_MB = 2.0


def start_server(*args: str) -> tuple[subprocess.Popen, dict]:
    """``activehof serve --port 0 ARGS`` as a process; returns it and its JSON line."""
    proc = subprocess.Popen([sys.executable, "-m", "activehof.cli", "serve", "--port", "0",
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    if not line:
        proc.kill()
        raise RuntimeError(f"the server did not start: {proc.stderr.read() if proc.stderr else ''}")
    return proc, json.loads(line)


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    """The tests' small Multi-HOF (planning.checks.tiny_multihof) as a weights file."""
    from activehof.model.checkpoint import save_weights
    from activehof.planning.checks import tiny_multihof

    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_weights(path, tiny_multihof(float64=False).model)  # type: ignore[attr-defined]
    return path


@pytest.fixture(scope="module")
def server(tiny_weights):
    proc, info = start_server("--model", str(tiny_weights), "--max-sessions", str(MAX_SESSIONS),
                              "--idle-timeout", str(IDLE_S), "--max-message-mb",
                              str(MAX_MESSAGE_MB), "--threads", "1")
    yield info["listening"]
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0


@pytest.fixture()
def client(server):
    with PlannerClient(server, timeout=60) as c:
        c.wait_ready()
        yield c


@pytest.fixture(scope="module")
def scene():
    from activehof.planning.checks import contract_scene

    return contract_scene()


def run_remote(session, scene) -> list:
    """Drive a session with the scene's simulated camera; the steps it answered."""
    pose, steps = session.first_view, []
    while pose is not None:
        obs = scene.sensor.capture(pose)
        steps.append(session.observe(obs.rgb, obs.mask, obs.camera_to_world, obs.depth))
        pose = steps[-1].next_view
    return steps


def wait_for_sessions(client, count: int, seconds: float = 20.0) -> int:
    deadline = time.monotonic() + seconds
    while (n := client.server_info()["sessions"]) != count and time.monotonic() < deadline:
        time.sleep(0.2)
    return n


@pytest.mark.parametrize("planner", ["active-hof", "active-hof-depth", "uniform"])
def test_an_episode_through_the_service_chooses_the_views_of_plan(client, scene, tiny_weights,
                                                                 planner):
    from activehof.model.predictor import load_predictor
    from activehof.planning.episode import EpisodeSettings
    from activehof.planning.scene import plan

    settings = EpisodeSettings(alpha=0.9, max_views=5, stop="own", seed=3)
    record, _ = plan(scene, planner, settings, load_predictor(tiny_weights))
    session = client.start_session(planner, scene.viewspace, scene.intrinsics, alpha=0.9,
                                   max_views=5, stop="own", seed=3)
    steps = run_remote(session, scene)
    taken = np.stack([session.first_view] + [s.next_view for s in steps[:-1]])
    if planner == "uniform":
        # No own estimate: plan stops on the true coverage, which a robot does not know, so
        # the service runs to the cap; the views are the same as far as plan went.
        assert record.stopped_by == "true" and steps[-1].stopped_by == "cap"
        assert np.allclose(taken[:record.views], record.poses, atol=1e-12)
    else:
        assert len(steps) == record.views
        assert np.allclose(taken, record.poses, atol=1e-12)
        assert [s.coverage_predicted for s in steps] == pytest.approx(record.coverage_pred)
        assert steps[-1].done and steps[-1].stopped_by == record.stopped_by
    assert [s.views_remaining for s in steps] == [5 - k for k in range(1, len(steps) + 1)]
    if planner == "uniform":  # no predictor, no shape
        assert code_of(lambda: session.reconstruction(10))[0] == "FAILED_PRECONDITION"
    else:
        points = session.reconstruction(500)
        assert points.shape == (500, 3) and np.all(np.isfinite(points))
    if planner == "active-hof-depth":
        vertices, faces = session.mesh()
        assert len(vertices) > 0 and faces.max() < len(vertices)
    assert session.end() == len(steps)


def test_twenty_sessions_at_once(client, scene, server):
    """20 clients, each with its own connection and session, step at the same time; the 21st
    session is refused while they are open."""
    first = client.server_info()["sessions"]
    assert first == 0
    opened, checked = threading.Barrier(MAX_SESSIONS), threading.Barrier(MAX_SESSIONS)
    errors, results = [], {}

    def one(i: int) -> None:
        try:
            with PlannerClient(server, timeout=120) as own:
                session = own.start_session("active-hof", scene.viewspace, scene.intrinsics,
                                            seed=i, max_views=2, stop="own")
                opened.wait(timeout=120)  # all 20 open before any steps
                if i == 0:
                    with pytest.raises(PlannerServiceError) as refused:
                        own.start_session("uniform", scene.viewspace, scene.intrinsics)
                    results["refused"] = refused.value.code.name
                checked.wait(timeout=120)
                results[i] = (session.first_view, len(run_remote(session, scene)))
                session.end()
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(MAX_SESSIONS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert results.pop("refused") == "RESOURCE_EXHAUSTED"
    assert all(views == 2 for _, views in results.values())
    firsts = {tuple(np.round(p[:3, 3], 9)) for p, _ in results.values()}
    assert len(firsts) == MAX_SESSIONS  # each session its own seed, its own episode
    assert client.server_info()["sessions"] == 0


CLIENT_SCRIPT = textwrap.dedent("""
    import sys, time
    import numpy as np
    from activehof.client import PlannerClient
    from activehof.geometry.camera import Intrinsics
    from activehof.geometry.viewspace import ViewSpace
    z = np.load(sys.argv[2])
    client = PlannerClient(sys.argv[1])
    session = client.start_session("active-hof", ViewSpace(tuple(z["center"]),
                                   float(z["radius"])), Intrinsics(*map(int, z["k"][:2]),
                                   *map(float, z["k"][2:])))
    session.observe(z["rgb"], z["mask"], session.first_view)
    print("observed", flush=True)
    time.sleep(600)
""")


def test_a_client_killed_mid_episode_leaves_the_server_healthy(client, scene, server, tmp_path):
    from activehof.planning.base import first_view

    k = scene.intrinsics
    obs = scene.sensor.capture(first_view(scene.viewspace, 0))
    np.savez(tmp_path / "view.npz", rgb=obs.rgb, mask=obs.mask, center=scene.viewspace.center,
             radius=scene.viewspace.radius, k=[k.width, k.height, k.fx, k.fy, k.cx, k.cy])
    script = tmp_path / "robot.py"
    script.write_text(CLIENT_SCRIPT)
    robot = subprocess.Popen([sys.executable, str(script), server, str(tmp_path / "view.npz")],
                             stdout=subprocess.PIPE, text=True)
    assert robot.stdout and robot.stdout.readline().strip() == "observed"
    assert client.server_info()["sessions"] == 1
    robot.kill()  # SIGKILL mid-episode: no EndSession, the connection just drops
    robot.wait()
    # The server still plans: a whole episode of another client
    session = client.start_session("uniform", scene.viewspace, scene.intrinsics, max_views=3)
    assert len(run_remote(session, scene)) == 3
    session.end()
    # and the orphan session is closed once idle
    assert wait_for_sessions(client, 0) == 0


def code_of(call) -> tuple[str, str]:
    with pytest.raises(PlannerServiceError) as info:
        call()
    return info.value.code.name, info.value.details


def test_bad_requests_get_their_status_and_a_message_naming_the_problem(client, scene):
    k, vs = scene.intrinsics, scene.viewspace
    m = protocol.messages
    session = client.start_session("active-hof", vs, k, max_views=2, stop="own")
    obs = scene.sensor.capture(session.first_view)

    def observe(**fields):
        request = m.ObserveRequest(session_id=session.id,
                                   rgb=protocol.image_message(obs.rgb),
                                   mask=protocol.image_message(obs.mask),
                                   camera_to_world=protocol.pose_message(obs.camera_to_world))
        for name, value in fields.items():
            getattr(request, name).CopyFrom(value)
        return lambda: client.call("Observe", request)

    nan_pose = obs.camera_to_world.copy()
    nan_pose[0, 3] = np.nan
    sheared = obs.camera_to_world.copy()
    sheared[0, 1] += 0.5
    cases = {
        "truncated rgb8": (observe(rgb=m.Image(encoding="rgb8", width=k.width, height=k.height,
                                               data=obs.rgb.tobytes()[:-7])),
                           "INVALID_ARGUMENT", r"rgb: rgb8 data .* is \d+ bytes, got"),
        "undecodable png": (observe(rgb=m.Image(encoding="png", width=k.width, height=k.height,
                                                data=b"\x89PNG garbage")),
                            "INVALID_ARGUMENT", "rgb: the png data does not decode"),
        "unknown encoding": (observe(mask=m.Image(encoding="bayer", width=k.width,
                                                  height=k.height, data=b"")),
                             "INVALID_ARGUMENT", "mask: unknown encoding 'bayer'"),
        "wrong image size": (observe(rgb=protocol.image_message(obs.rgb[:20, :30])),
                             "INVALID_ARGUMENT",
                             f"rgb: the image is 30x20 but the session's camera is "
                             f"{k.width}x{k.height}"),
        "NaN pose": (observe(camera_to_world=protocol.pose_message(nan_pose)),
                     "INVALID_ARGUMENT", "camera_to_world: the pose has NaN"),
        "not a rotation": (observe(camera_to_world=protocol.pose_message(sheared)),
                           "INVALID_ARGUMENT", "camera_to_world: the pose is not a rigid"),
        "empty mask": (observe(mask=protocol.image_message(np.zeros_like(obs.mask))),
                       "INVALID_ARGUMENT", "mask: the object mask is empty"),
        "unknown session": (lambda: client.call("Observe", m.ObserveRequest(session_id="nope")),
                            "NOT_FOUND", "session_id: no open session 'nope'"),
        "oversized message": (observe(rgb=m.Image(encoding="rgb8", width=k.width,
                                                  height=k.height,
                                                  data=bytes(int(MAX_MESSAGE_MB * 2**20) + 1))),
                              "RESOURCE_EXHAUSTED", "larger than max"),
        "reconstruction before any view": (
            lambda: session.reconstruction(10), "FAILED_PRECONDITION", "no observation yet"),
        "unknown planner": (lambda: client.start_session("best", vs, k), "INVALID_ARGUMENT",
                            "planner: unknown 'best'"),
        "ground-truth planner": (lambda: client.start_session("oracle", vs, k),
                                 "INVALID_ARGUMENT", "plans on the true surface"),
        "true stop": (lambda: client.start_session("active-hof", vs, k, stop="true"),
                      "INVALID_ARGUMENT", "options.stop 'true' needs the true surface"),
        "alpha out of range": (lambda: client.start_session("active-hof", vs, k, alpha=1.5),
                               "INVALID_ARGUMENT", "options: .*1.5"),
        "calibrated stop without a calibration": (
            lambda: client.start_session("active-hof", vs, k, stop="calibrated"),
            "FAILED_PRECONDITION", "has no calibration for planner 'active-hof'"),
        "bad view space": (lambda: client.call("StartSession", m.StartSessionRequest(
            planner="uniform", intrinsics=protocol.intrinsics_message(k),
            view_space=m.ViewSpace(center=[0, 0, 0], radius=-1.0, max_elevation_deg=80))),
            "INVALID_ARGUMENT", "view_space: ViewSpace radius must be a positive"),
        "depth planner without depth": (
            lambda: client.start_session("info-gain", vs, k).observe(
                obs.rgb, obs.mask, obs.camera_to_world),
            "INVALID_ARGUMENT", "depth: planner 'info-gain' reads depth images"),
    }
    for name, (call, code, pattern) in cases.items():
        got, message = code_of(call)
        assert got == code, f"{name}: {got} {message}"
        assert re.search(pattern, message), f"{name}: {message!r}"
    # the session survived every bad request: it still takes its views, then says done
    steps = run_remote(session, scene)
    assert steps[-1].done and len(steps) == 2
    got, message = code_of(lambda: session.observe(obs.rgb, obs.mask, obs.camera_to_world))
    assert got == "FAILED_PRECONDITION" and "the episode is done" in message
    got, message = code_of(session.mesh)
    assert got == "FAILED_PRECONDITION" and "keeps no mesh" in message
    got, message = code_of(lambda: session.reconstruction(200_000))  # 2.4 MB > 2 MiB
    assert got == "RESOURCE_EXHAUSTED" and "exceeds the server's message limit" in message
    got, message = code_of(lambda: session.reconstruction(2_000_000))
    assert got == "INVALID_ARGUMENT" and "points: at most" in message
    session.end()
    got, _ = code_of(session.end)
    assert got == "NOT_FOUND"
    assert wait_for_sessions(client, 0) == 0  # info-gain's session, above, closes when idle


def test_a_token_guards_the_service_and_other_interfaces_need_one(tiny_weights):
    """In-process server with a token: calls without it are UNAUTHENTICATED; ``serve`` on a
    non-loopback interface without a token refuses to start."""
    from activehof.cli import main
    from activehof.serve.server import build_server
    from activehof.serve.sessions import SessionManager, SharedModel

    server, port = build_server(SessionManager(SharedModel.load(str(tiny_weights))),
                                "127.0.0.1", 0, token="s3cret")
    server.start()
    try:
        with PlannerClient(f"127.0.0.1:{port}") as anonymous:
            got, message = code_of(anonymous.server_info)
            assert got == "UNAUTHENTICATED" and "authorization: Bearer" in message
        with PlannerClient(f"127.0.0.1:{port}", token="wrong") as wrong:
            assert code_of(wrong.server_info)[0] == "UNAUTHENTICATED"
        with PlannerClient(f"127.0.0.1:{port}", token="s3cret") as good:
            assert good.server_info()["protocol_version"] == protocol.PROTOCOL_VERSION
    finally:
        server.stop(0)
    assert main(["serve", "--host", "0.0.0.0", "--port", "0"]) == 2
    with pytest.raises(ValueError, match="give a token"):
        build_server(SessionManager(SharedModel.load(str(tiny_weights))), "0.0.0.0", 0)


def test_the_shipped_descriptor_is_the_shipped_proto():
    """planner.desc (what the service runs on) declares every message and field of
    planner.proto (what clients in other languages compile) with the same numbers."""
    from google.protobuf import descriptor_pb2

    text = protocol.PROTO.read_text()
    declared: dict[str, dict[str, int]] = {}
    for name, body in re.findall(r"^message (\w+) \{([^}]*)\}", text, re.M):
        declared[name] = {f: int(n) for f, n in re.findall(r"(\w+) = (\d+);", body)}
    files = descriptor_pb2.FileDescriptorSet.FromString(protocol.DESCRIPTOR.read_bytes())
    compiled = {m.name: {f.name: f.number for f in m.field} for m in files.file[0].message_type}
    assert compiled == declared
    service = files.file[0].service[0]
    assert {m.name for m in service.method} == set(protocol.METHODS)
    assert files.file[0].package == protocol.PACKAGE
    assert f"package {protocol.PACKAGE};" in text


def test_a_session_reports_the_calibrated_estimate_and_bound_of_plan(scene):
    """With the shipped model's calibration, every step's calibrated estimate and lower bound
    (and the calibrated stop) are those of ``plan`` (the session machinery in-process: the wire
    carries them as the optional fields the episode test above checks)."""
    from activehof.model.predictor import load_predictor
    from activehof.planning.episode import EpisodeSettings
    from activehof.planning.scene import plan
    from activehof.serve.sessions import SessionManager, SharedModel

    settings = EpisodeSettings(alpha=0.7, max_views=3, stop="calibrated", seed=1)
    record, _ = plan(scene, "active-hof", settings, load_predictor("default"))
    manager = SessionManager(SharedModel.load("default"))
    session = manager.start("active-hof", scene.viewspace, scene.intrinsics,
                            {"alpha": 0.7, "max_views": 3, "seed": 1})
    assert session.settings.stop == "calibrated"  # the default where the model calibrates it
    steps, pose = [], session.next_view
    while pose is not None:
        obs = scene.sensor.capture(pose)
        steps.append(session.observe(session.observation(obs.rgb, obs.mask, None,
                                                         obs.camera_to_world)))
        pose = steps[-1].next_view
    assert [s.coverage_estimate for s in steps] == pytest.approx(
        [s.coverage_estimate for s in record.steps])
    assert [s.coverage_bound for s in steps] == pytest.approx(record.coverage_bound)
    assert all(s.coverage_bound is not None for s in steps)
    assert steps[-1].stopped_by == record.stopped_by


def test_a_client_may_ask_an_active_hof_planner_to_fit_its_final_reconstruction():
    """EpisodeOptions.fit_reconstruction reaches the planner's options, as --fit-reconstruction
    does for ``plan``; a planner without the option ignores it."""
    from activehof.planning.registry import planner_spec
    from activehof.serve.sessions import configured_planner

    hull = configured_planner({"fit_reconstruction": True, "alpha": 0.8},
                              planner_spec("active-hof-hull"))
    assert hull.options.fit_reconstruction  # type: ignore[attr-defined]
    assert protocol.messages.EpisodeOptions(fit_reconstruction=True).HasField("fit_reconstruction")
