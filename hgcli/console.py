"""Output for people (rich) and scripts (JSON), shared by every command."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "__fspath__"):
        return str(value)
    return value


def to_json(data: Any) -> str:
    """Stable JSON (sorted keys, NaN/inf as null) for a report."""
    return json.dumps(_jsonable(data), indent=2, sort_keys=True)


def print_json(data: Any) -> None:
    sys.stdout.write(to_json(data) + "\n")


def stdout_console() -> Any:
    from rich.console import Console

    return Console()


def stderr_console() -> Any:
    from rich.console import Console

    return Console(stderr=True)
