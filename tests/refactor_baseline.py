"""Record (or re-run) the refactor baseline: a GA run, an offline agent run and a replayed run.

The three runs use the instant ``debug`` protocol, tiny budgets and fixed seeds, and go through the
command line (``autorobotist run``), whose interface every layout keeps.  Each run is dumped as
canonical JSON (sorted keys, every table of ``run.sqlite`` plus ``config.json``, ``library.json`` and
the ``library/gen_NNNN.json`` snapshots) with the wall times and timestamps removed.
``tests/test_refactor_baseline.py`` re-runs them and compares the dumps byte for byte with the files
in ``tests/data/refactor-baseline/``, recorded with the code before the moves of issue 13 (first on
the main of that time; re-recorded after issue 11, which added the LLM-record timeline tables, with
main's code of the old layout, and checked identical to the new layout's output).  Issue 21 re-recorded
``ga.json``, ``auto.json`` and ``replay.json`` once: the per-generation ``"mean"`` became ``math.fsum``
(exactly rounded, identical on Python 3.11 and 3.13; a plain ``sum`` is compensated only from 3.12 on),
which changed 5 lines (one mean in ga, two in auto and replay, in the last digit); nothing else.
``auto.json`` and ``replay.json`` were re-recorded once more when ``--profile auto+`` began to record its
name and the ``fold_duplicates`` switch: 17 added lines each (``"profile": "auto+"`` in the run's options
and the agent states, ``"fold_duplicates": true`` in the states); every evaluation, record and library
line is unchanged.

``ga-interrupted/`` is the GA run's folder, written by the code of that time and cut back to the middle
of its third generation; the test resumes a copy (``autorobotist resume``) and expects the GA dump.

Re-record (only when a change of results is intended):
``PYTHONPATH=src python tests/refactor_baseline.py``
"""

from __future__ import annotations

import json
import re
import sqlite3
import sys
from pathlib import Path
from typing import Any

DATA = Path(__file__).parent / "data" / "refactor-baseline"

# (name, argv after `run`): the replay reads the agent run's LLM records
RUNS: list[tuple[str, list[str]]] = [
    ("ga", ["--task", "Walker-v0", "--method", "ga", "--budget", "30", "--pop-size", "10", "--seed", "3"]),
    ("auto", ["--task", "Walker-v0", "--method", "auto", "--profile", "auto+", "--llm", "offline", "--budget", "75",
              "--pop-size", "25", "--seed", "4"]),
    ("replay", ["--task", "Walker-v0", "--method", "auto", "--llm", "replay:{auto}", "--budget", "75",
                "--pop-size", "25", "--seed", "4"]),
]

# wall times, timestamps and the random per-request id of an LLM record
_VOLATILE_KEY = re.compile(r"^(wall_s|created|time|latency_s|request_id)$")
_TIMESTAMP_META = re.compile(r"^(created|finished)$")


def _scrub(obj: Any) -> Any:
    """Drop wall times, timestamps and LLM request ids.

    The keys: ``wall_s``, ``created``, ``time``, ``latency_s``, ``request_id``.
    """
    if isinstance(obj, dict):
        return {k: _scrub(v) for k, v in obj.items() if not _VOLATILE_KEY.search(k)}
    if isinstance(obj, list):
        return [_scrub(v) for v in obj]
    return obj


def _decode(v: Any) -> Any:
    if isinstance(v, str) and v[:1] in "[{":
        try:
            return json.loads(v)
        except json.JSONDecodeError:
            return v
    return v


def dump_run(path: Path, root: Path) -> dict[str, Any]:
    """Canonical content of run folder ``path`` (paths inside are made relative to ``root``)."""
    out: dict[str, Any] = {}
    db = sqlite3.connect(f"file:{path / 'run.sqlite'}?mode=ro", uri=True)
    try:
        tables = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")]
        for t in tables:
            cur = db.execute(f"SELECT * FROM {t} ORDER BY 1")
            cols = [c[0] for c in cur.description]
            rows = [{c: _decode(v) for c, v in zip(cols, row, strict=True)} for row in cur.fetchall()]
            if t == "meta":
                rows = [r for r in rows if not _TIMESTAMP_META.search(r["key"])]
            out[t] = _scrub(rows)
    finally:
        db.close()
    for name in ("config.json", "library.json"):
        if (path / name).exists():
            out[name] = _scrub(json.loads((path / name).read_text()))
    snaps = sorted((path / "library").glob("gen_*.json")) if (path / "library").is_dir() else []
    out["library_snapshots"] = {p.name: _scrub(json.loads(p.read_text())) for p in snaps}
    text = json.dumps(out, sort_keys=True)
    text = text.replace(str(root.resolve()), "<root>").replace(str(root), "<root>")
    return json.loads(text)


def interrupt(path: Path, first_lost: int) -> None:
    """Make run folder ``path`` look stopped mid-generation: evaluations from ``first_lost`` on and the
    generation they belong to are removed, the batch stays (a half-evaluated generation)."""
    db = sqlite3.connect(path / "run.sqlite")
    with db:
        gen = db.execute("SELECT generation FROM evaluations WHERE eval_index = ?", (first_lost,)).fetchone()[0]
        db.execute("DELETE FROM evaluations WHERE eval_index >= ?", (first_lost,))
        db.execute("DELETE FROM generations WHERE generation >= ?", (gen,))
        db.execute("DELETE FROM batches WHERE generation > ?", (gen,))
        db.execute("UPDATE meta SET value = 'running' WHERE key = 'status'")
        db.execute("DELETE FROM meta WHERE key IN ('stop_reason', 'finished')")
    db.close()


def canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, indent=1, ensure_ascii=False) + "\n"


def run_all(root: Path) -> dict[str, str]:
    """Run the three baseline runs under ``root``; return name -> canonical JSON text."""
    from autorobotist.cli.main import main

    texts = {}
    for name, argv in RUNS:
        argv = [a.format(auto=root / "auto") for a in argv]
        rc = main(["run", *argv, "--protocol", "debug", "--executor", "inline", "--no-cache", "--quiet",
                   "--out", str(root / name)])
        if rc != 0:
            raise RuntimeError(f"baseline run {name} exited with {rc}")
        texts[name] = canonical(dump_run(root / name, root))
    return texts


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        texts = run_all(Path(tmp))
        # a run folder written by this code, stopped mid-generation: later layouts must resume it
        import shutil

        shutil.rmtree(DATA / "ga-interrupted", ignore_errors=True)
        shutil.copytree(Path(tmp) / "ga", DATA / "ga-interrupted")
        interrupt(DATA / "ga-interrupted", 25)
    DATA.mkdir(parents=True, exist_ok=True)
    for name, text in texts.items():
        (DATA / f"{name}.json").write_text(text)
        print(f"wrote {DATA / name}.json ({len(text)} bytes)", file=sys.stderr)
