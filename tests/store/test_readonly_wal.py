"""A run copied to read-only media without its ``-shm`` file shows its current data (issue 21, Medium 2).

``immutable=1`` (the old fallback) ignores the write-ahead log: a killed run copied without ``-shm``
showed 175 of 250 evaluations as if they were all, or "no such table: meta".  Now a non-empty WAL is
read through a private copy, and nothing of it is left behind.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import tempfile
from pathlib import Path

import pytest

from autorobotist.cli.main import main
from autorobotist.store import RunStore


def _read_only(path: Path, on: bool) -> bool:
    """chmod, or as root (who ignores modes) ``chattr +i``; False when neither works here."""
    paths = [*path.rglob("*"), path]
    if os.geteuid() != 0:
        for p in paths:
            p.chmod(p.stat().st_mode & ~0o222 if on else p.stat().st_mode | 0o200)
        return True
    return subprocess.run(["chattr", "+i" if on else "-i", *map(str, paths)], capture_output=True).returncode == 0


def _copy_with_live_wal(run: Path, dest: Path, sql: str) -> None:
    """Apply ``sql`` to ``run`` with checkpoints off and copy the folder while the WAL holds it, without -shm."""
    con = sqlite3.connect(run / "run.sqlite")
    con.execute("PRAGMA wal_autocheckpoint=0")
    con.executescript(sql)
    try:
        assert (run / "run.sqlite-wal").stat().st_size > 0
        shutil.copytree(run, dest, ignore=shutil.ignore_patterns("*-shm"))
    finally:
        con.close()


@pytest.mark.parametrize("wal_holds", ["fewer_rows", "everything"])
def test_read_only_copy_without_shm_shows_the_wal(tmp_path, capsys, wal_holds) -> None:
    run = tmp_path / "r"
    assert main(["run", "--task", "walker", "--budget", "50", "--protocol", "debug", "--executor", "inline",
                 "--quiet", "--no-cache", "--out", str(run)]) == 0
    if wal_holds == "fewer_rows":  # the log has the later state: 30 evaluations, still running
        sql = "DELETE FROM evaluations WHERE eval_index >= 30; UPDATE meta SET value='running' WHERE key='status';"
        expected = 30
    else:  # the main file is empty: every table lives in the log (was "no such table: meta")
        (run / "run.sqlite").unlink()
        sqlite3.connect(run / "run.sqlite").close()
        con = sqlite3.connect(run / "run.sqlite")
        con.execute("PRAGMA journal_mode=WAL")
        con.close()
        sql = ("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"
               "INSERT INTO meta VALUES ('schema_version', '1');")
        expected = None
    copy = tmp_path / "ro" / "r"
    _copy_with_live_wal(run, copy, sql)
    listed = sorted(p.name for p in copy.iterdir())
    assert "run.sqlite-wal" in listed and "run.sqlite-shm" not in listed
    if not _read_only(copy.parent, True):
        pytest.skip("cannot make a folder read-only here")
    before = set(Path(tempfile.gettempdir()).glob("autorobotist-readonly-*"))
    try:
        with pytest.raises(OSError):
            (copy / "probe").write_text("x")
        with RunStore.open(copy, readonly=True) as s:
            assert s.meta("schema_version") == "1"
            if expected is not None:
                assert s.n_evaluations() == expected and s.status == "running"
        if expected is not None:
            assert main(["show", str(copy)]) == 0
            assert f"{expected}/50 evaluations" in capsys.readouterr().out
            out = tmp_path / "e.csv"
            assert main(["export", str(copy), "-o", str(out)]) == 0
            assert len(out.read_text().splitlines()) == expected + 1
    finally:
        _read_only(copy.parent, False)
    assert set(Path(tempfile.gettempdir()).glob("autorobotist-readonly-*")) == before  # the private copy is gone
    assert sorted(p.name for p in copy.iterdir()) == listed  # nothing was written into the copy
