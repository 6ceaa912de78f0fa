"""Helpers shared by the CLI modules."""

from __future__ import annotations

import json
from typing import Any

from activehof.io import to_jsonable


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (the ``--json`` contract of every command)."""
    print(json.dumps(to_jsonable(obj)))
