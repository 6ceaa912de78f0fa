"""``activehof serve``: the planner as a gRPC service for a robot stack (docs/serve.md)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from activehof.cli.common import positive_float, positive_int

TOKEN_ENV = "ACTIVEHOF_SERVE_TOKEN"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve", help="serve the planner over gRPC (StartSession / Observe / Reconstruction)",
        description="Run the view planner as a gRPC service (the shipped planner.proto, "
                    "docs/serve.md): a robot starts a session, sends each image it takes with "
                    "its pose and gets the next view, until the planner's stopping rule says "
                    "done. One model is shared by every session. Listens on loopback unless "
                    "--host says otherwise, which needs a token. Prints one JSON line "
                    "(address, limits) when it listens; stops on Ctrl-C or SIGTERM.")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1; any other needs a token)")
    p.add_argument("--port", type=int, default=50051, help="port (default 50051; 0: any free)")
    p.add_argument("--model", default="default",
                   help="shipped model name or weights path (planners with a predictor)")
    p.add_argument("--max-sessions", type=positive_int, default=32,
                   help="sessions open at once (default 32)")
    p.add_argument("--idle-timeout", type=positive_float, default=300.0, metavar="SECONDS",
                   help="close a session after this long without a call (default 300)")
    p.add_argument("--max-message-mb", type=positive_float, default=64.0,
                   help="largest request or reply in MiB (default 64)")
    p.add_argument("--token-file", type=Path, default=None,
                   help=f"file holding the token clients must send (or set {TOKEN_ENV}); "
                        "needed for a non-loopback --host")
    p.add_argument("--workers", type=positive_int, default=32,
                   help="RPC worker threads (default 32)")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="torch threads (default: torch's)")
    p.set_defaults(func=run)


def read_token(path: Path | None) -> str | None:
    """The token from ``path`` (stripped) or the environment; None when neither gives one."""
    from activehof.cli import CLIError

    if path is not None:
        try:
            token = path.read_text().strip()
        except OSError as exc:
            raise CLIError(f"--token-file {path}: {exc.strerror}") from None
        if not token:
            raise CLIError(f"--token-file {path} is empty")
        return token
    return os.environ.get(TOKEN_ENV) or None


def run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from activehof.cli import CLIError
    from activehof.cli.common import print_json

    try:
        import google.protobuf  # type: ignore[import-untyped]  # noqa: F401
        import grpc  # noqa: F401
    except ImportError:
        raise CLIError("serving needs grpcio and protobuf: pip install 'activehof[serve]'"
                       ) from None
    from activehof.serve.server import build_server, is_loopback, reap_idle
    from activehof.serve.sessions import ServiceLimits, SessionManager, SharedModel

    token = read_token(args.token_file)
    if not is_loopback(args.host) and token is None:
        raise CLIError(f"--host {args.host} listens beyond this machine: give a token with "
                       f"--token-file FILE or {TOKEN_ENV}, or listen on 127.0.0.1")
    if not 0 <= args.port <= 65535:
        raise CLIError(f"--port {args.port}: a port is 0-65535")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    limits = ServiceLimits(args.max_sessions, args.idle_timeout,
                           int(args.max_message_mb * (1 << 20)))
    manager = SessionManager(SharedModel.load(args.model), limits)
    server, port = build_server(manager, args.host, args.port, token, args.workers)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    server.start()
    reap_idle(manager, stop)
    print_json({"listening": f"{args.host}:{port}", "model": manager.model.digest,
                "max_sessions": limits.max_sessions, "idle_timeout_s": limits.idle_timeout_s,
                "max_message_bytes": limits.max_message_bytes, "token": token is not None})
    sys.stdout.flush()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        server.stop(grace=2).wait()
    return 0
