"""The ``activehof`` command. Each sub-command lives in its own module with a ``register``.

A module in :data:`COMMAND_MODULES` defines ``register(subparsers) -> None`` that adds its
parser(s) and sets ``func`` (called with the parsed ``argparse.Namespace``, returning an exit
code). Modules are imported lazily by name so that ``activehof --help`` stays fast and a heavy
optional dependency only matters for the command that needs it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Busy-waiting OpenMP threads made 2-thread torch 20x slower on a loaded 2-core machine
# (benchmarks/planning_step.py); passive waiting costs nothing when the machine is idle.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

COMMAND_MODULES = (
    "activehof.cli.capture_cmd",
    "activehof.cli.data_cmd",
    "activehof.cli.shapes_cmd",
    "activehof.cli.train_cmd",
    "activehof.cli.eval_cmd",
    "activehof.cli.plan_cmd",
    "activehof.cli.demo_cmd",
    "activehof.cli.experiment_cmd",
    "activehof.cli.calibrate_cmd",
    "activehof.cli.import_cmd",
    "activehof.cli.replay_cmd",
    "activehof.cli.benchmark_cmd",
    "activehof.cli.serve_cmd",
)


class CLIError(Exception):
    """An error the user can fix; printed without a traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="activehof",
        description="Learned active view planning and multi-view 3D reconstruction (Active-HOF).")
    from activehof import __version__

    parser.add_argument("--version", action="version", version=f"activehof {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # a command module not written yet in this checkout
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message (or --help); return its code
        return int(exc.code or 0)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    from activehof.objects.mesh import MeshError

    try:
        return int(args.func(args) or 0)
    except (CLIError, MeshError, FileNotFoundError, ValueError) as exc:
        print(f"activehof {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"activehof {args.command}: interrupted; every file written so far is complete "
              "(all writes are atomic): rerun the same command to resume where it resumes "
              "(data build, train, experiment)", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (`activehof shapes list | head -1`): stop quietly, and
        # point stdout at devnull so that the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # a full disk, a read-only file system, a directory for a file, ...
        where = f": {exc.filename}" if exc.filename else ""
        print(f"activehof {args.command}: error: {exc.strerror or exc}{where}; check the path, "
              "its permissions and the free space", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
