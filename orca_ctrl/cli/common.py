"""Shared CLI plumbing: one JSON object on stdout, logs on stderr, exit codes of cli.md.

Exit status: 0 success, 2 bad arguments or configuration (message names the field
and the allowed range), 1 runtime fault.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import typer

EXIT_OK = 0
EXIT_FAULT = 1
EXIT_BAD_INPUT = 2


def _clean(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf become null (a value that does not exist), numpy scalars become floats."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return _clean(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit(result: dict, as_json: bool, human: str | None = None) -> None:
    """Print ``result``: exactly one JSON object with ``--json``, else a human summary."""
    if as_json:
        sys.stdout.write(json.dumps(_clean(result)) + "\n")
        sys.stdout.flush()
        return
    if human is not None:
        print(human)
        return
    from rich.console import Console
    from rich.pretty import Pretty

    Console().print(Pretty(_clean(result)))


def log(msg: str) -> None:
    """Logs go to stderr so ``--json`` output stays one object."""
    print(msg, file=sys.stderr)


def bad_input(msg: str) -> "typer.Exit":
    """Report a bad argument or configuration and exit 2."""
    print(f"error: {msg}", file=sys.stderr)
    return typer.Exit(EXIT_BAD_INPUT)


def validation_message(err: Exception, model: Any = None) -> str:
    """A pydantic ValidationError as 'field = value: message; allowed range [lo, hi] (description)'
    lines (``orca_ctrl.config.format_validation_error``, the one formatter)."""
    if not hasattr(err, "errors"):
        return str(err)
    from orca_ctrl.config import format_validation_error

    return format_validation_error(err, model=model if model is not None else getattr(err, "_orca_model", None))
