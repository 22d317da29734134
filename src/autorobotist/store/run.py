"""The run store: ``runs/<name>/`` holds everything a run did, crash-safe.

Layout
- ``run.sqlite``: SQLite in WAL mode, the records (schema below); every write is one transaction,
  so ``kill -9`` at any moment loses at most the evaluations in flight and never a completed one.
- ``config.json``: a human-readable copy of the run configuration.
- ``library/``: skill-library snapshots (Auto-Robotist runs), ``exports/``: exported files.

Tables
- ``meta(key, value)``: ``schema_version``, ``status`` (running / finished / failed), timestamps.
- ``evaluations``: one row per evaluated body (body, parent, origin, meta, fitness, protocol, seed,
  wall time, error) keyed by ``eval_index`` (position in the run's deterministic proposal order).
- ``batches``: per generation, the proposed candidates and the searcher state right after ``ask``.
- ``generations``: per generation, the population snapshot and the searcher state after ``tell``.
- ``llm_records``: every LLM request and response (agent runs) of the run's one timeline.
- ``llm_marks``: how many LLM records existed when each batch / generation was committed
  (``batch:G`` / ``gen:G`` → the last record's seq), written in the same transaction.
- ``llm_abandoned``: records of calls made after the last commit of a run that was then killed; a
  resume moves them here (:meth:`RunStore.rewind_llm_records`) so that the records replay to
  exactly the resumed run (the calls still count as spent: they are kept, just not replayed).
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autorobotist.sanitize import scrub_text
from autorobotist.store.lock import LOCK_FILENAME, RunLock, lock_holder

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    eval_index INTEGER PRIMARY KEY,
    generation INTEGER NOT NULL,
    batch_pos INTEGER NOT NULL,
    body TEXT NOT NULL,
    body_hash TEXT NOT NULL,
    parent TEXT,
    origin TEXT NOT NULL,
    meta TEXT NOT NULL,
    fitness REAL,
    error TEXT,
    protocol TEXT NOT NULL,
    params TEXT NOT NULL,
    seed INTEGER NOT NULL,
    wall_s REAL NOT NULL,
    cached INTEGER NOT NULL,
    details TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS evaluations_hash ON evaluations(body_hash);
CREATE TABLE IF NOT EXISTS batches (
    generation INTEGER PRIMARY KEY,
    first_eval_index INTEGER NOT NULL,
    candidates TEXT NOT NULL,
    searcher_state TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS generations (
    generation INTEGER PRIMARY KEY,
    population TEXT NOT NULL,
    searcher_state TEXT NOT NULL,
    best_fitness REAL,
    stats TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS llm_records (
    seq INTEGER PRIMARY KEY,
    generation INTEGER,
    record TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS llm_marks (
    point TEXT PRIMARY KEY,
    last_seq INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS llm_abandoned (
    seq INTEGER NOT NULL,
    generation INTEGER,
    record TEXT NOT NULL,
    created REAL NOT NULL,
    abandoned REAL NOT NULL
);
"""


class StoreError(ValueError):
    """The run folder is missing, unreadable, or of an incompatible schema version."""


class StoreFullError(StoreError):
    """A write to the run's database found the disk (or the database's size limit) full: nothing of that
    write is committed; the run continues with ``resume`` once there is space."""


def _is_full(exc: BaseException) -> bool:
    """Whether ``exc`` is SQLite's "database or disk is full" (SQLITE_FULL)."""
    return isinstance(exc, sqlite3.OperationalError) and "full" in str(exc).lower()


@dataclass
class EvalRecord:
    """One row of ``evaluations`` as Python values."""

    eval_index: int
    generation: int
    batch_pos: int
    body: list[list[int]]
    body_hash: str
    parent: str | None
    origin: str
    meta: dict[str, Any]
    fitness: float | None
    error: str | None
    protocol: str
    params: dict[str, Any]
    seed: int
    wall_s: float
    cached: bool
    details: dict[str, Any]

    def to_row(self) -> dict[str, Any]:
        """Flat dict for CSV/JSONL export (body as JSON text in CSV)."""
        return {
            "eval_index": self.eval_index, "generation": self.generation, "body": self.body,
            "body_hash": self.body_hash, "fitness": self.fitness, "parent": self.parent,
            "origin": self.origin, "error": self.error, "protocol": self.protocol, "seed": self.seed,
            "wall_s": self.wall_s, "cached": self.cached, "meta": self.meta,
        }


def ranked_records(records: list[EvalRecord]) -> list[EvalRecord]:
    """The successful records, best first (ties: the earlier evaluation first)."""
    return sorted((r for r in records if r.fitness is not None), key=lambda r: (-r.fitness, r.eval_index))


def best_record(records: list[EvalRecord]) -> EvalRecord | None:
    """The best successful record of ``records`` (ties: the earliest evaluation)."""
    ranked = ranked_records(records)
    return ranked[0] if ranked else None


def _dumps(obj: Any) -> str:
    """Compact JSON of ``obj``, with every known secret removed (see :mod:`autorobotist.sanitize`)."""
    return scrub_text(json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str))


class RunStore:
    """Read/write access to one run folder. Use :meth:`create` or :meth:`open`."""

    def __init__(self, path: Path, db: sqlite3.Connection, lock: RunLock | None = None, readonly: bool = False):
        self.path = path
        self._db = db
        self._lock = lock
        self.readonly = readonly
        self._private: Path | None = None

    # ----- opening ------------------------------------------------------------------------
    @staticmethod
    def _connect(db_path: Path) -> sqlite3.Connection:
        db = sqlite3.connect(str(db_path), timeout=30, isolation_level=None)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")
        return db

    @classmethod
    def create(cls, path: str | Path, config: dict[str, Any]) -> RunStore:
        """Create a new run folder and hold its writer lock until :meth:`close`.

        Refuses an empty path, a folder that already holds a run, a non-empty folder that is not a
        run (its files are the user's), and a folder another process is creating right now: of two
        simultaneous creates exactly one wins.
        """
        if not str(path).strip():
            raise StoreError("the run folder path is empty: give --out runs/NAME")
        p = Path(path)
        if p.exists() and not p.is_dir():
            raise StoreError(f"{p} exists and is not a folder: choose another --out")
        if (p / "run.sqlite").exists():
            raise FileExistsError(f"{p} already holds a run: use `autorobotist resume {p}` or another --out")
        if p.is_dir():
            others = sorted(x.name for x in p.iterdir() if x.name not in (LOCK_FILENAME, "config.json.tmp"))
            if others:
                shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
                raise StoreError(f"{p} is not empty and holds no run ({shown}): choose another --out "
                                 "(a run never writes into a folder of other files)")
        p.mkdir(parents=True, exist_ok=True)
        lock = RunLock(p).acquire()
        try:
            if (p / "run.sqlite").exists():  # another process created it while we waited
                raise FileExistsError(f"{p} already holds a run: use `autorobotist resume {p}` or another --out")
            db = cls._connect(p / "run.sqlite")
            db.executescript(_SCHEMA)
            store = cls(p, db, lock)
            with store.transaction():
                store._set_meta("schema_version", str(SCHEMA_VERSION))
                store._set_meta("config", _dumps(config))
                store._set_meta("status", "running")
                store._set_meta("created", str(time.time()))
            tmp = p / "config.json.tmp"
            tmp.write_text(scrub_text(json.dumps(config, indent=2, sort_keys=True)) + "\n")
            tmp.replace(p / "config.json")
        except BaseException:
            lock.release()
            raise
        return store

    @staticmethod
    def _connect_readonly(db_path: Path) -> tuple[sqlite3.Connection, Path | None]:
        """A read-only connection that also works on read-only folders and mounts (no -wal/-shm created).

        Returns the connection and the private folder it reads from (None: the run folder itself).  A
        WAL database in a folder we cannot write and without its ``-shm`` file cannot be opened in
        place: ``immutable=1`` would ignore the write-ahead log and show the data of the last
        checkpoint as current (a killed run copied to read-only media showed 175 of its 250
        evaluations).  So when the ``-wal`` file holds anything, the database and its log are copied
        to a private temporary folder and read there (SQLite replays the log); only a database whose
        log is absent or empty is opened ``immutable``.
        """
        from urllib.parse import quote

        uri = f"file:{quote(str(db_path.resolve()))}"
        try:
            db = sqlite3.connect(f"{uri}?mode=ro", uri=True, timeout=30, isolation_level=None)
            db.execute("SELECT 1 FROM sqlite_master LIMIT 1").fetchall()
            return db, None
        except sqlite3.OperationalError:
            pass
        wal = db_path.with_name(db_path.name + "-wal")
        try:
            wal_bytes = wal.stat().st_size if wal.exists() else 0
        except OSError as exc:
            raise StoreError(f"{wal}: the run's write-ahead log cannot be read ({exc}); showing the store "
                             "without it would show old data as current") from exc
        if not wal_bytes:  # everything is in the main file: nobody can be writing it either
            return sqlite3.connect(f"{uri}?immutable=1", uri=True, isolation_level=None), None
        import shutil
        import tempfile

        private = Path(tempfile.mkdtemp(prefix="autorobotist-readonly-"))
        try:
            shutil.copyfile(db_path, private / db_path.name)
            shutil.copyfile(wal, private / wal.name)
            db = sqlite3.connect(str(private / db_path.name), timeout=30, isolation_level=None)
            db.execute("SELECT 1 FROM sqlite_master LIMIT 1").fetchall()
        except (OSError, sqlite3.Error) as exc:
            shutil.rmtree(private, ignore_errors=True)
            raise StoreError(f"{db_path.parent} is read-only and its write-ahead log {wal.name} ({wal_bytes:,} "
                             f"bytes) cannot be read without {db_path.name}-shm ({type(exc).__name__}: {exc}); "
                             "copy the run folder somewhere writable to read it") from exc
        return db, private

    @classmethod
    def open(cls, path: str | Path, readonly: bool = False, writer: bool = False) -> RunStore:
        """Open an existing run; checks the schema version.

        ``readonly`` opens without writing anything (works on read-only folders); ``writer`` takes
        the run folder's exclusive lock (:class:`RunLocked`, naming the holder's pid, if another
        process holds it) for a process that continues the run.
        """
        p = Path(path)
        dbp = p / "run.sqlite"
        if not dbp.exists():
            raise StoreError(f"{p} is not a run folder (no run.sqlite)")
        lock = RunLock(p).acquire() if writer and not readonly else None
        private: Path | None = None
        try:
            try:
                db, private = cls._connect_readonly(dbp) if readonly else (cls._connect(dbp), None)
                row = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            except sqlite3.DatabaseError as exc:
                raise StoreError(f"{dbp} cannot be read: {exc}") from exc
            if row is None:
                raise StoreError(f"{dbp} has no schema_version: not an autorobotist run store")
            version = int(row[0])
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"{p} was written by a newer autorobotist (store schema {version}, this version reads "
                    f"up to {SCHEMA_VERSION}): upgrade autorobotist to open it"
                )
            if version < SCHEMA_VERSION:  # pragma: no cover - no older schema exists yet
                raise StoreError(f"{p} has store schema {version}; no migration to {SCHEMA_VERSION} exists")
            if not readonly:
                db.executescript(_SCHEMA)  # idempotent: tables added by later minor versions
        except BaseException:
            if lock is not None:
                lock.release()
            if private is not None:
                import shutil

                shutil.rmtree(private, ignore_errors=True)
            raise
        store = cls(p, db, lock, readonly)
        store._private = private
        return store

    def close(self) -> None:
        self._db.close()
        if self._private is not None:  # the private copy of a read-only WAL store
            import shutil

            shutil.rmtree(self._private, ignore_errors=True)
            self._private = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    @property
    def display_status(self) -> str:
        """``status``, except that a "running" run no process holds is "interrupted" (killed or crashed)."""
        status = self.status
        if status == "running" and (self._lock is None or not self._lock.held) and lock_holder(self.path) is None:
            return "interrupted"
        return status

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: committed whole or not at all.  A full disk is a :class:`StoreFullError`
        naming the run (one line at the command line, exit 2)."""
        try:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
                self._db.execute("COMMIT")
            except BaseException:
                if self._db.in_transaction:  # SQLite has already rolled back after some errors (a full disk)
                    with contextlib.suppress(sqlite3.Error):
                        self._db.execute("ROLLBACK")
                raise
        except sqlite3.OperationalError as exc:
            if not _is_full(exc):
                raise
            raise StoreFullError(f"{self.path}: the disk is full ({exc}) writing {self.path / 'run.sqlite'}: nothing "
                                 f"of that write was kept; free some space, then `autorobotist resume {self.path}`"
                                 ) from None

    # ----- meta ---------------------------------------------------------------------------
    def _set_meta(self, key: str, value: str) -> None:
        self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, scrub_text(value)))

    def set_meta(self, key: str, value: Any) -> None:
        with self.transaction():
            self._set_meta(key, value if isinstance(value, str) else _dumps(value))

    def meta(self, key: str, default: str | None = None) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return row[0] if row else default

    @property
    def config(self) -> dict[str, Any]:
        """The run configuration; a store without one (or with a damaged one) is a :class:`StoreError`."""
        text = self.meta("config")
        try:
            cfg = json.loads(text) if text else None
        except ValueError:
            cfg = None
        if not isinstance(cfg, dict) or not cfg:
            raise StoreError(f"{self.path}: the store holds no readable run configuration (meta 'config'); "
                             "it cannot be shown, reported or resumed")
        return cfg

    @property
    def status(self) -> str:
        return self.meta("status", "unknown") or "unknown"

    # ----- batches and generations --------------------------------------------------------
    def write_batch(self, generation: int, first_eval_index: int, candidates: list[dict[str, Any]],
                    searcher_state: dict[str, Any]) -> None:
        with self.transaction():
            self._db.execute(
                "INSERT OR REPLACE INTO batches VALUES (?,?,?,?,?)",
                (generation, first_eval_index, _dumps(candidates), _dumps(searcher_state), time.time()),
            )
            self._mark(f"batch:{generation}")

    def write_generation(self, generation: int, population: list[dict[str, Any]],
                         searcher_state: dict[str, Any], best_fitness: float | None,
                         stats: dict[str, Any]) -> None:
        with self.transaction():
            self._db.execute(
                "INSERT OR REPLACE INTO generations VALUES (?,?,?,?,?,?)",
                (generation, _dumps(population), _dumps(searcher_state), best_fitness, _dumps(stats),
                 time.time()),
            )
            self._mark(f"gen:{generation}")

    def last_generation(self) -> dict[str, Any] | None:
        row = self._db.execute(
            "SELECT generation, population, searcher_state, best_fitness, stats FROM generations "
            "ORDER BY generation DESC LIMIT 1"
        ).fetchone()
        if row is None:
            return None
        return {"generation": row[0], "population": json.loads(row[1]), "searcher_state": json.loads(row[2]),
                "best_fitness": row[3], "stats": json.loads(row[4])}

    def generations(self) -> list[dict[str, Any]]:
        rows = self._db.execute(
            "SELECT generation, population, best_fitness, stats FROM generations ORDER BY generation"
        ).fetchall()
        return [{"generation": g, "population": json.loads(p), "best_fitness": b, "stats": json.loads(s)}
                for g, p, b, s in rows]

    def batch(self, generation: int) -> dict[str, Any] | None:
        row = self._db.execute(
            "SELECT first_eval_index, candidates, searcher_state FROM batches WHERE generation=?",
            (generation,),
        ).fetchone()
        if row is None:
            return None
        return {"generation": generation, "first_eval_index": row[0], "candidates": json.loads(row[1]),
                "searcher_state": json.loads(row[2])}

    # ----- evaluations --------------------------------------------------------------------
    def write_evaluation(self, rec: EvalRecord) -> None:
        with self.transaction():
            self._db.execute(
                "INSERT OR REPLACE INTO evaluations VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    rec.eval_index, rec.generation, rec.batch_pos, _dumps(rec.body), rec.body_hash,
                    rec.parent, rec.origin, _dumps(rec.meta), rec.fitness,
                    scrub_text(rec.error) if rec.error is not None else None, rec.protocol,
                    _dumps(rec.params), rec.seed, rec.wall_s, int(rec.cached), _dumps(rec.details),
                    time.time(),
                ),
            )

    def evaluations(self, generation: int | None = None) -> list[EvalRecord]:
        q = ("SELECT eval_index, generation, batch_pos, body, body_hash, parent, origin, meta, fitness, "
             "error, protocol, params, seed, wall_s, cached, details FROM evaluations")
        args: tuple[Any, ...] = ()
        if generation is not None:
            q += " WHERE generation=?"
            args = (generation,)
        rows = self._db.execute(q + " ORDER BY eval_index", args).fetchall()
        return [
            EvalRecord(r[0], r[1], r[2], json.loads(r[3]), r[4], r[5], r[6], json.loads(r[7]),
                       self._fitness(r[8], r[0]), r[9], r[10], json.loads(r[11]), r[12], r[13], bool(r[14]),
                       json.loads(r[15]))
            for r in rows
        ]

    def _fitness(self, value: Any, eval_index: Any) -> float | None:
        """A stored fitness: a number or NULL; anything else (text written into the file) is a StoreError."""
        if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
            return value
        raise StoreError(f"{self.path}: evaluation #{eval_index} has a fitness that is not a number "
                         f"({type(value).__name__}); the store was modified outside autorobotist")

    def n_evaluations(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])

    def fitness_curve_input(self) -> list[float | None]:
        """Per-evaluation fitness in eval_index order (None for failures): input of best_so_far."""
        rows = self._db.execute("SELECT eval_index, fitness FROM evaluations ORDER BY eval_index")
        return [self._fitness(f, i) for i, f in rows]

    def best(self) -> EvalRecord | None:
        """The best successful evaluation (ties: the earliest)."""
        return best_record(self.evaluations())

    def best_fitness(self) -> float | None:
        """The best fitness recorded so far (None before the first success)."""
        best = self._db.execute("SELECT MAX(fitness) FROM evaluations").fetchone()[0]
        return self._fitness(best, "(best)")  # SQLite ranks text above every number

    def n_generations(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM generations").fetchone()[0])

    # ----- LLM records --------------------------------------------------------------------
    def _mark(self, point: str) -> None:
        self._db.execute("INSERT OR REPLACE INTO llm_marks VALUES (?, (SELECT COALESCE(MAX(seq), 0) "
                         "FROM llm_records))", (point,))

    def restore_point(self) -> str | None:
        """Where a resume restarts: ``batch:G`` (a proposed, unfinished generation), ``gen:G``, or None."""
        last = self._db.execute("SELECT MAX(generation) FROM generations").fetchone()[0]
        next_gen = 0 if last is None else int(last) + 1
        if self._db.execute("SELECT 1 FROM batches WHERE generation=?", (next_gen,)).fetchone():
            return f"batch:{next_gen}"
        return None if last is None else f"gen:{last}"

    def rewind_llm_records(self) -> int:
        """Move the LLM records made after the restore point to ``llm_abandoned``; returns how many.

        A killed run made calls after its last commit (the rest of an ``ask``, or part of a ``tell``);
        the resumed run makes those calls again.  Keeping both would give one prompt two answers, and
        a replay would take the killed one.  Stores written before marks existed rewind whole
        generations only (``gen:G`` points).
        """
        point = self.restore_point()
        with self.transaction():
            if point is None:
                last_seq: int | None = 0
            else:
                row = self._db.execute("SELECT last_seq FROM llm_marks WHERE point=?", (point,)).fetchone()
                last_seq = int(row[0]) if row else None
            if last_seq is None:
                if not point or not point.startswith("gen:"):
                    return 0
                cond, args = "generation > ?", (int(point.split(":")[1]),)
            else:
                cond, args = "seq > ?", (last_seq,)
            self._db.execute(f"INSERT INTO llm_abandoned SELECT seq, generation, record, created, ? "
                             f"FROM llm_records WHERE {cond}", (time.time(), *args))
            n = self._db.execute(f"DELETE FROM llm_records WHERE {cond}", args).rowcount
        return int(n)

    def reopen_failed(self) -> tuple[int, int]:
        """Forget the failed evaluations of the latest generation so that a resume evaluates them again.

        The latest generation is the proposed-but-unfinished one if there is one, else the last
        committed one, whose commit is then undone (its ``tell`` — library updates, LLM calls — is
        redone after the re-evaluation).  Returns (generation, evaluations forgotten); (-1, 0) when the
        run has no generation.  For failures of the environment (a ``--timeout`` too small, a broken
        install), not of the body: a body that fails again is recorded again.
        """
        point = self.restore_point()
        if point is None:
            return -1, 0
        kind, _, g = point.partition(":")
        gen = int(g)
        with self.transaction():
            if kind == "gen":
                if not self._db.execute("SELECT 1 FROM batches WHERE generation=?", (gen,)).fetchone():
                    raise StoreError(f"{self.path}: generation {gen} has no recorded batch to re-evaluate")
                failed = self._db.execute("SELECT COUNT(*) FROM evaluations WHERE generation=? AND fitness IS NULL",
                                          (gen,)).fetchone()[0]
                if not failed:
                    return gen, 0
                self._db.execute("DELETE FROM generations WHERE generation=?", (gen,))
                self._db.execute("DELETE FROM llm_marks WHERE point=?", (f"gen:{gen}",))
            n = self._db.execute("DELETE FROM evaluations WHERE generation=? AND fitness IS NULL", (gen,)).rowcount
            self._set_meta("status", "running")
        return gen, int(n)

    def n_abandoned_llm_records(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM llm_abandoned").fetchone()[0])

    def write_llm_record(self, record: dict[str, Any], generation: int | None = None) -> int:
        with self.transaction():
            cur = self._db.execute(
                "INSERT INTO llm_records (generation, record, created) VALUES (?,?,?)",
                (generation, _dumps(record), time.time()),
            )
            return int(cur.lastrowid or 0)

    def llm_records(self, with_generation: bool = False) -> list[dict[str, Any]]:
        """Every LLM record in order; ``with_generation`` adds the generation as ``_generation``."""
        rows = self._db.execute("SELECT generation, record FROM llm_records ORDER BY seq").fetchall()
        if with_generation:
            return [{**json.loads(rec), "_generation": gen} for gen, rec in rows]
        return [json.loads(rec) for _, rec in rows]
