"""What the CLI commands share: :class:`CLIError`, the :func:`command` decorator, parsing helpers."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

Configure = Callable[[argparse.ArgumentParser], None]
Handler = Callable[[argparse.Namespace], int]


class CLIError(Exception):
    """An error reported to the user as one line (exit code 2)."""


def command(name: str, help: str, configure: Configure) -> Callable[[Handler], Handler]:
    """Decorator naming ``handler`` sub-command ``name`` (``handler.cli_command``); the table of
    sub-commands is :data:`autorobotist.cli.main.COMMANDS`."""

    def deco(handler: Handler) -> Handler:
        handler.cli_command = (name, help, configure)  # type: ignore[attr-defined]
        return handler

    return deco


def parse_params(items: list[str] | None) -> dict[str, Any]:
    """``["episode_steps=200", "frequencies=[2,4]"]`` → dict; values parsed as JSON when possible."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise CLIError(f"--param expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        if not k.strip():
            raise CLIError(f"--param expects KEY=VALUE, got {item!r} (no key)")
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def seconds(text: str) -> float:
    """argparse type of a duration: a finite number of seconds > 0 (NaN, inf, 0 and negatives refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value


def _finite(obj: Any) -> Any:
    """``obj`` with NaN and infinities as the strings "nan" / "inf" / "-inf" (JSON has no such numbers)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def print_json(obj: Any) -> None:
    """``obj`` as valid JSON (a stored ``inf`` printed a bare ``Infinity`` no JSON parser reads)."""
    print(json.dumps(_finite(obj), indent=2, sort_keys=True, default=str, allow_nan=False))


#: The folders of a run folder that commands may write their output into (``export``'s default, ``report``'s).
RUN_OUTPUT_FOLDERS = ("exports", "report")


def refuse_run_files(path: str | Path, flag: str = "-o") -> Path:
    """``path`` as a Path, unless writing there could overwrite a run's own files.

    A path inside a run folder (one holding ``run.sqlite``: the store, its WAL, ``config.json``, the
    library, kept policies) is refused with a :class:`CLIError`, except below the run's ``exports/``
    and ``report/`` folders; symbolic links are followed.
    """
    p = Path(path)
    try:
        target = p.resolve()
    except (OSError, RuntimeError):  # a link loop: opening it fails with its own message
        return p
    for folder in (target, *target.parents):
        if (folder / "run.sqlite").exists():
            rel = target.relative_to(folder).parts
            if len(rel) > 1 and rel[0] in RUN_OUTPUT_FOLDERS:
                return p
            raise CLIError(f"{flag} {path} is inside the run folder {folder}: writing there could overwrite the "
                           f"run's own files; choose a path outside it (or below {folder / 'exports'})")
    return p
