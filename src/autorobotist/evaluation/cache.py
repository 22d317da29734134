"""Content-addressed evaluation cache on disk (SQLite): the same body is never trained twice.

The key is :func:`cache_key`: hash of :attr:`EvalJob.key` (body hash, task, size, protocol, protocol
params, seed) and the simulator build (:mod:`autorobotist.evaluation.simulator`), so a result of the
stock simulator is never served to a patched-simulator run or vice versa.  The build is the
driver's; evaluations computed elsewhere come from workers proven to run the same build (the Ray
executor excludes a node whose simulator build or code differs: :mod:`.node_check`), so the key also
names the build that computed the result.
Only successful evaluations are stored, with their artifacts (e.g. a PPO run's trained policy, table
``artifacts``).  Hits come back as results with ``cached=True``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
import sys
import threading
import time
from collections.abc import Callable
from functools import wraps
from pathlib import Path
from typing import Any

from autorobotist.evaluation.simulator import simulator_build
from autorobotist.evaluation.types import EvalJob, EvalResult, canonical_json


def cache_key(job: EvalJob) -> str:
    """The cache address of ``job``: :attr:`EvalJob.key` combined with this process's simulator build."""
    return hashlib.sha256(f"{job.key}|{simulator_build()}".encode()).hexdigest()[:32]


_SCHEMA = """
CREATE TABLE IF NOT EXISTS evaluations (
    key TEXT PRIMARY KEY,
    body_hash TEXT NOT NULL,
    task TEXT NOT NULL,
    size INTEGER NOT NULL,
    protocol TEXT NOT NULL,
    params TEXT NOT NULL,
    seed INTEGER NOT NULL,
    fitness REAL NOT NULL,
    wall_s REAL NOT NULL,
    details TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS artifacts (
    key TEXT NOT NULL,
    name TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (key, name)
);
"""


class CacheError(ValueError):
    """The evaluation cache file cannot be used (the message names it).

    A cache that cannot be opened raises this (the CLI then warns and runs without one); one that
    fails later (corrupted, unwritable, disk full) prints one warning naming it and is switched off
    for the rest of the process: the cache only ever saves time, so a run never stops for it.
    """


def _guarded(method: Callable[..., Any]) -> Callable[..., Any]:
    """A cache operation that, once the cache has failed (sqlite error, OSError, a corrupt row), is a
    miss / no-op: the first failure prints one warning naming the cache and switches it off."""

    @wraps(method)
    def wrapper(self: EvalCache, *args: Any, **kwargs: Any) -> Any:
        if self.broken is None:
            try:
                return method(self, *args, **kwargs)
            except (sqlite3.Error, OSError, ValueError) as exc:
                self.broken = f"{type(exc).__name__}: {exc}"
                print(f"WARNING: evaluation cache {self.path} failed ({self.broken}); continuing without the cache",
                      file=sys.stderr)
        return None

    return wrapper


class EvalCache:
    """SQLite-backed cache; safe to share between processes (WAL, short transactions)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.broken: str | None = None
        """Why the cache was switched off (None while it works)."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._lock = threading.Lock()
            self._db = sqlite3.connect(str(self.path), timeout=30, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)
        except (sqlite3.Error, OSError) as exc:
            raise CacheError(f"evaluation cache {self.path} cannot be used ({type(exc).__name__}: {exc}); "
                             "move it away, pass --cache PATH or --no-cache") from exc
        self.hits = 0
        self.misses = 0

    @_guarded
    def get(self, job: EvalJob) -> EvalResult | None:
        with self._lock:
            row = self._db.execute(
                "SELECT fitness, wall_s, details FROM evaluations WHERE key = ?", (cache_key(job),)
            ).fetchone()
            artifacts = {} if row is None else {str(n): bytes(d) for n, d in self._db.execute(
                "SELECT name, data FROM artifacts WHERE key = ?", (cache_key(job),))}
        if row is None:
            self.misses += 1
            return None
        fitness = float(row[0])
        if not math.isfinite(fitness):  # only successful, finite fitness is ever put: the row was tampered with
            raise ValueError(f"a corrupt row: cached fitness {fitness} is not a finite number")
        self.hits += 1
        details = json.loads(row[2])
        details["cached_wall_s"] = row[1]
        return EvalResult(job, fitness, None, 0.0, cached=True, details=details, artifacts=artifacts)

    @_guarded
    def put(self, result: EvalResult) -> None:
        if not result.ok:
            return
        job = result.job
        with self._lock, self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO evaluations VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                (
                    cache_key(job), job.body.hash, job.task, job.size, job.protocol,
                    canonical_json(job.protocol_params), job.seed, float(result.fitness or 0.0),
                    result.wall_s, canonical_json(result.details), time.time(),
                ),
            )
            key = cache_key(job)
            self._db.execute("DELETE FROM artifacts WHERE key = ?", (key,))
            self._db.executemany("INSERT INTO artifacts VALUES (?,?,?)",
                                 [(key, n, d) for n, d in result.artifacts.items()])

    def __len__(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            self._db.close()


def default_cache_path() -> Path:
    """``$AUTOROBOTIST_CACHE`` or ``~/.cache/autorobotist/evaluations.sqlite``."""
    import os

    env = os.environ.get("AUTOROBOTIST_CACHE")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "autorobotist" / "evaluations.sqlite"
