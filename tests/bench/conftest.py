"""Shared fixtures of the benchmark tests: synthetic shared-format rows and a rows file standing in for a
benchmark's ``bench/data`` file."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest


def synthetic_row(what: str, params: dict, figures: dict, run: str = "2026-01-01T00:00:00+00:00", **extra) -> dict:
    """A shared-format row with a fixed commit, CPU, load and time (its run's stamp)."""
    return {"what": what, "params": params, "commit": "abc1234", "cpu": "Test CPU", "load": 0.5, "time": run,
            "figures": figures, "run": run, **extra}


@pytest.fixture
def row() -> Callable[..., dict]:
    return synthetic_row


@pytest.fixture
def rows_in(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., Path]:
    """``rows_in(module, rows, attr="DATA")``: write ``rows`` to a file and point ``module.attr`` at it."""
    def put(module: ModuleType, rows: list[dict], attr: str = "DATA") -> Path:
        path = tmp_path / f"{module.__name__}-{attr}.jsonl"
        path.write_text("".join(json.dumps(r) + "\n" for r in rows))
        monkeypatch.setattr(module, attr, path)
        return path

    return put
