"""Confirmed fitness: a finished run's best bodies evaluated again on fresh PPO seeds.

A search evaluates each body once, on the run's seed, and reports the maximum of those single
evaluations, which the seed noise biases upward (the body that drew a lucky seed wins).  A second
PPO seed ranks bodies with Spearman rho 0.51 and differs from the first by a median 22% of the
fitness (54 bodies on two seeds of the full ``paper`` protocol, ``studies/data/fidelity-panel.jsonl``).
:func:`confirm_run` takes the run's ``top`` distinct bodies (by content hash, best first by stored
fitness; ties: the earlier evaluation) and evaluates each on ``seeds`` fresh seeds through the normal
evaluation engine (any executor, the evaluation cache), storing each result as it finishes
(:mod:`autorobotist.store.confirm`): a killed ``confirm`` keeps what finished and the next one
evaluates only what is missing (and failed ones again).

Fresh seeds (:func:`confirm_seeds`) are derived from the run seed alone, so the same run always gets
the same confirm seeds: the k-th (k = 0, 1, ...) is the first 8 bytes of
``sha256("autorobotist confirm seed <run seed> <k>")`` taken modulo 2^62, skipped (and the next k
tried) when it lies within :data:`SEED_WINDOW` of the run seed or of an earlier confirm seed.  The
search evaluated every body on the run seed only, and the PPO protocols seed their training envs
with ``seed + i`` and their evaluation episodes with ``seed + 1000 + i``; the window keeps every
one of those derived seeds apart too, so no confirm evaluation repeats a random stream of the search.
"""

from __future__ import annotations

import hashlib
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from autorobotist.design.body import Body
from autorobotist.evaluation.cache import EvalCache
from autorobotist.evaluation.engine import Executor, InlineExecutor, evaluate_iter
from autorobotist.evaluation.types import EvalJob
from autorobotist.store.confirm import ConfirmRecord, confirmations, set_settings, write_confirmation
from autorobotist.store.run import EvalRecord, RunStore, StoreError, ranked_records

DEFAULT_TOP = 5
"""Bodies confirmed by default: with rho 0.51 between seeds the stored best is often not the best on
another seed; in the fidelity panel's model of 25 bodies (studies/RESULTS.md, "Screening") the 5 best by
one seed hold the best by another in 59% of cases, so the confirmed best is looked for among the top 5
(5 x 2 = 10 evaluations, 2% of a 500-evaluation run)."""
DEFAULT_SEEDS = 2
"""Fresh seeds per body by default: the mean of 2 halves the seed variance (a median 22% difference
between two seeds becomes about 22% / sqrt(2) = 16% for the mean), at twice the cost of one."""
DONE_STATUSES = ("finished", "exhausted")
"""Run statuses that can be confirmed: the search is over, its best bodies will not change."""
SEED_WINDOW = 1 << 20
"""Confirm seeds stay this far from the run seed and from each other (PPO derives ``seed + i`` and
``seed + 1000 + i`` from a seed)."""
_SEED_MOD = 1 << 62


class ConfirmError(ValueError):
    """A run cannot be confirmed as asked (bad ``top`` / ``seeds``, an unfinished run, nothing evaluated)."""


def confirm_seeds(run_seed: int, n: int) -> list[int]:
    """The ``n`` fresh seeds of a run with seed ``run_seed``: deterministic, never within
    :data:`SEED_WINDOW` of the run seed or of each other (see the module docstring), shape (n,)."""
    out: list[int] = []
    k = 0
    while len(out) < n:
        digest = hashlib.sha256(f"autorobotist confirm seed {int(run_seed)} {k}".encode()).digest()
        seed = int.from_bytes(digest[:8], "big") % _SEED_MOD
        k += 1
        if all(abs(seed - other) > SEED_WINDOW for other in (int(run_seed), *out)):
            out.append(seed)
    return out


def check_counts(top: object, seeds: object, where: str = "confirm") -> tuple[int, int]:
    """``(top, seeds)`` as positive integers; a :class:`ConfirmError` naming ``where`` otherwise."""
    out = []
    for name, value in (("top", top), ("seeds", seeds)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfirmError(f"{where} {name} must be an integer >= 1, got {value!r}")
        out.append(int(value))
    return out[0], out[1]


def top_bodies(records: list[EvalRecord], top: int) -> list[EvalRecord]:
    """The first evaluation of each of the ``top`` best distinct bodies (by body hash), best first by stored
    fitness (ties: the earlier evaluation), shape (<= top,)."""
    out: list[EvalRecord] = []
    seen: set[str] = set()
    for r in ranked_records(records):
        if r.body_hash not in seen:
            seen.add(r.body_hash)
            out.append(r)
            if len(out) == top:
                break
    return out


@dataclass(frozen=True)
class ConfirmOutcome:
    """What :func:`confirm_run` did."""

    path: Path
    top: int
    seeds: tuple[int, ...]
    bodies: int
    """Distinct bodies confirmed (fewer than ``top`` when the run has fewer successful bodies)."""
    reused: int
    """Evaluations already stored by an earlier ``confirm`` (not evaluated again)."""
    evaluated: int
    """Evaluations done by this call."""
    failed: int
    """Of those, failed (no fitness; the next ``confirm`` tries them again)."""
    wall_s: float

    def summary(self) -> str:
        return (f"confirm {self.path}: top {self.bodies} bodies x {len(self.seeds)} fresh seeds: "
                f"{self.evaluated} evaluated ({self.failed} failed), {self.reused} already stored, "
                f"{self.wall_s:.1f} s")


def confirm_run(path: str | Path, top: int = DEFAULT_TOP, seeds: int = DEFAULT_SEEDS, *,
                executor: Executor | None = None, cache: EvalCache | None = None,
                on_result: Callable[[ConfirmRecord], None] | None = None) -> ConfirmOutcome:
    """Evaluate the ``top`` best distinct bodies of the finished run at ``path`` on ``seeds`` fresh seeds
    (:func:`confirm_seeds`), storing each result as it finishes; evaluations already stored are kept.

    Holds the run folder's writer lock meanwhile (a run still being searched is refused by the lock).
    """
    top, seeds = check_counts(top, seeds)
    t0 = time.perf_counter()
    p = Path(path)
    if not (p / "run.sqlite").is_file():
        raise ConfirmError(f"{p} is not a run folder (no run.sqlite)")
    with RunStore.open(p, writer=True) as store:
        status = store.status
        if status not in DONE_STATUSES:
            hint = ("its search is still going or was killed: `autorobotist resume` it first" if status in
                    ("running", "interrupted") else "resume it (`autorobotist resume`) until it finishes")
            raise ConfirmError(f"{p} is {status}, not finished: {hint}; only a finished run's best bodies are final")
        cfg = store.config
        bodies = top_bodies(store.evaluations(), top)
        if not bodies:
            raise ConfirmError(f"{p} has no successfully evaluated body to confirm")
        fresh = confirm_seeds(int(cfg.get("seed", 0)), seeds)
        have = {(c.body_hash, c.seed) for c in confirmations(store) if c.fitness is not None}
        set_settings(store, top, fresh)
        jobs: list[tuple[int, EvalRecord, int]] = []
        for rank, rec in enumerate(bodies, 1):
            for seed in fresh:
                if (rec.body_hash, seed) not in have:
                    jobs.append((rank, rec, seed))
        params = dict(cfg.get("protocol_params") or {})
        eval_jobs = [EvalJob(Body.from_list(rec.body), str(cfg["task"]), int(cfg["size"]), str(cfg["protocol"]),
                             params, seed, f"confirm:{rec.body_hash}:{seed}") for _, rec, seed in jobs]
        failed = 0
        for k, result in evaluate_iter(eval_jobs, executor or InlineExecutor(), cache):
            rank, rec, seed = jobs[k]
            assert rec.fitness is not None
            row = ConfirmRecord(rec.body_hash, seed, rank, rec.body, rec.fitness, result.fitness, result.error,
                                str(cfg["protocol"]), params, result.wall_s, result.cached, result.details)
            write_confirmation(store, row)
            failed += int(result.fitness is None)
            if on_result is not None:
                on_result(row)
    return ConfirmOutcome(p, top, tuple(fresh), len(bodies), len(bodies) * seeds - len(jobs), len(jobs), failed,
                          time.perf_counter() - t0)


def missing_confirmations(path: str | Path, top: int, seeds: int) -> int:
    """Confirm evaluations of the run at ``path`` not yet stored with a fitness (``top * seeds`` for a run
    not yet finished or never confirmed)."""
    p = Path(path)
    if not (p / "run.sqlite").is_file():
        return top * seeds
    try:
        with RunStore.open(p, readonly=True) as store:
            if store.status not in DONE_STATUSES:
                return top * seeds
            bodies = top_bodies(store.evaluations(), top)
            fresh = set(confirm_seeds(int(store.config.get("seed", 0)), seeds))
            have = {(c.body_hash, c.seed) for c in confirmations(store) if c.fitness is not None}
    except StoreError:
        return top * seeds
    return sum((b.body_hash, s) not in have for b in bodies for s in fresh)


@dataclass(frozen=True)
class BodyConfirmation:
    """One body's fitness on the fresh seeds: mean and range over them."""

    body_hash: str
    rank: int
    """Place among the run's distinct bodies by stored fitness (1 = the reported best)."""
    search_fitness: float
    """Its fitness in the search (the run's seed)."""
    fitness: tuple[float, ...]
    """Its fitness on each fresh seed that succeeded, in seed order, shape (S',)."""
    seeds: tuple[int, ...]
    """The fresh seeds of :attr:`fitness`, shape (S',)."""
    failed: int = 0
    """Confirm evaluations of the body that failed (left out of the mean)."""

    @property
    def mean(self) -> float:
        return statistics.fmean(self.fitness)

    @property
    def low(self) -> float:
        return min(self.fitness)

    @property
    def high(self) -> float:
        return max(self.fitness)

    def to_dict(self) -> dict[str, object]:
        return {"body_hash": self.body_hash, "rank": self.rank, "search_fitness": self.search_fitness,
                "mean": self.mean, "min": self.low, "max": self.high, "n": len(self.fitness),
                "fitness": list(self.fitness), "seeds": list(self.seeds), "failed": self.failed}


def by_body(records: list[ConfirmRecord], seeds: list[int] | None = None) -> list[BodyConfirmation]:
    """Per confirmed body (rank order): its successful confirm evaluations, restricted to ``seeds`` when given
    (the last request's seeds); bodies with no successful one are left out."""
    per: dict[str, list[ConfirmRecord]] = {}
    for r in records:
        if seeds is None or r.seed in seeds:
            per.setdefault(r.body_hash, []).append(r)
    out = []
    for rows in per.values():
        rows.sort(key=lambda r: r.seed if seeds is None else seeds.index(r.seed))
        ok = [r for r in rows if r.fitness is not None]
        if ok:
            out.append(BodyConfirmation(rows[0].body_hash, rows[0].rank, rows[0].search_fitness,
                                        tuple(float(r.fitness) for r in ok if r.fitness is not None),
                                        tuple(r.seed for r in ok), len(rows) - len(ok)))
    return sorted(out, key=lambda b: b.rank)


__all__ = ["DEFAULT_SEEDS", "DEFAULT_TOP", "BodyConfirmation", "ConfirmError", "ConfirmOutcome", "by_body",
           "check_counts", "confirm_run", "confirm_seeds", "missing_confirmations", "top_bodies"]
