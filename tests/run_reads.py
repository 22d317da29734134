"""Read-only views of a run folder, safe to take while a run is writing it (for tests that wait on or kill a run)."""

from __future__ import annotations

import sqlite3
from pathlib import Path


def n_evals(run: Path) -> int:
    """Evaluations committed to the run store ``run/run.sqlite`` so far: 0 before it exists or while it is locked
    by its first write."""
    db = run / "run.sqlite"
    if not db.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
        finally:
            con.close()
    except sqlite3.OperationalError:
        return 0
