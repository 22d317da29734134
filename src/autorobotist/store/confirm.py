"""Confirmations in the run store: the run's best bodies evaluated again on fresh seeds.

A search evaluates every body once, on the run's seed; ``autorobotist confirm`` evaluates the run's
top bodies again on seeds the search never used (:mod:`autorobotist.run.confirm`).  Each such
evaluation is one row of the table ``confirmations`` of ``run.sqlite``, keyed by (body hash, seed),
written in its own transaction as soon as it finishes, so a killed ``confirm`` keeps every finished
one and the next ``confirm`` does only what is missing.  The table is created by the first write:
a run that was never confirmed has no such table and reads as no confirmations; the search's own
tables are never touched.
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from typing import Any

from autorobotist.sanitize import scrub_text
from autorobotist.store.run import RunStore, StoreError

_SCHEMA = """
CREATE TABLE IF NOT EXISTS confirmations (
    body_hash TEXT NOT NULL,
    seed INTEGER NOT NULL,
    rank INTEGER NOT NULL,
    body TEXT NOT NULL,
    search_fitness REAL NOT NULL,
    fitness REAL,
    error TEXT,
    protocol TEXT NOT NULL,
    params TEXT NOT NULL,
    wall_s REAL NOT NULL,
    cached INTEGER NOT NULL,
    details TEXT NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (body_hash, seed)
);
"""

SETTINGS_KEY = "confirm"
"""Meta key of the last ``confirm`` request: ``{"top": K, "seeds": [s1, ...]}`` (JSON)."""


@dataclass(frozen=True)
class ConfirmRecord:
    """One re-evaluation of a body of the run on a fresh seed."""

    body_hash: str
    seed: int
    rank: int
    """The body's place among the run's distinct bodies by stored fitness (1 = the reported best)."""
    body: list[list[int]]
    """The body as an n×n list of voxel types."""
    search_fitness: float
    """The fitness the search stored for the body (its one evaluation on the run's seed)."""
    fitness: float | None
    """Fitness on :attr:`seed` (None: the evaluation failed, :attr:`error` says why)."""
    error: str | None
    protocol: str
    params: dict[str, Any]
    wall_s: float
    cached: bool
    details: dict[str, Any]


def write_confirmation(store: RunStore, rec: ConfirmRecord) -> None:
    """Store ``rec`` (replacing an earlier row of the same body and seed, e.g. a failed one) in one transaction."""
    if store.readonly:
        raise StoreError(f"{store.path}: opened read-only; confirmations need a writable store")
    with store.transaction() as db:
        db.execute(_SCHEMA.strip().rstrip(";"))
        db.execute("INSERT OR REPLACE INTO confirmations VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                   (rec.body_hash, int(rec.seed), int(rec.rank), json.dumps(rec.body), float(rec.search_fitness),
                    rec.fitness, scrub_text(rec.error) if rec.error is not None else None, rec.protocol,
                    json.dumps(rec.params, sort_keys=True), float(rec.wall_s), int(rec.cached),
                    scrub_text(json.dumps(rec.details, sort_keys=True, default=str)), time.time()))


def set_settings(store: RunStore, top: int, seeds: list[int]) -> None:
    """Record the ``confirm`` request (``top`` bodies, the fresh ``seeds``) in the run's meta."""
    store.set_meta(SETTINGS_KEY, {"top": int(top), "seeds": [int(s) for s in seeds]})


def settings(store: RunStore) -> dict[str, Any] | None:
    """The last ``confirm`` request (``{"top", "seeds"}``), None when the run was never confirmed."""
    text = store.meta(SETTINGS_KEY)
    try:
        value = json.loads(text) if text else None
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def confirmations(store: RunStore) -> list[ConfirmRecord]:
    """Every stored confirmation, by rank then seed ([] for a run never confirmed)."""
    try:
        rows = store._db.execute(
            "SELECT body_hash, seed, rank, body, search_fitness, fitness, error, protocol, params, wall_s, cached, "
            "details FROM confirmations ORDER BY rank, seed").fetchall()
    except sqlite3.OperationalError as exc:
        if "no such table" in str(exc):
            return []
        raise StoreError(f"{store.path}: its confirmations cannot be read: {exc}") from exc
    out = []
    for r in rows:
        fitness = r[5]
        if fitness is not None and not isinstance(fitness, (int, float)):
            raise StoreError(f"{store.path}: a confirmation of {r[0]} has a fitness that is not a number; the "
                             "store was modified outside autorobotist")
        out.append(ConfirmRecord(r[0], int(r[1]), int(r[2]), json.loads(r[3]), float(r[4]), fitness, r[6], r[7],
                                 json.loads(r[8]), float(r[9]), bool(r[10]), json.loads(r[11])))
    return out


__all__ = ["SETTINGS_KEY", "ConfirmRecord", "confirmations", "set_settings", "settings", "write_confirmation"]
