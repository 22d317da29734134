"""Wiring: build a run from its configuration, start it, resume it.

``RunConfig`` is everything that determines a run's results; ``start_run`` writes it to a new run
folder and runs the loop; ``resume_run`` rebuilds the searcher from the last saved state and
continues (a half-evaluated generation resumes with its recorded results).  Searchers are built
from a registry (``SEARCHERS``), so the Auto-Robotist agent plugs in beside the GA.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autorobotist.evaluation.cache import EvalCache
from autorobotist.evaluation.engine import Executor, make_executor
from autorobotist.search.base import Candidate, Evaluated, Searcher
from autorobotist.search.ga import GAConfig, GeneticAlgorithm
from autorobotist.search.loop import EvalSettings, Observer, PendingBatch, SearchLoop
from autorobotist.search.observers import PolicyObserver, ProgressObserver, StoreObserver, parse_keep_policies
from autorobotist.store.run import RunStore, StoreError


@dataclass
class RunConfig:
    """Everything that determines a run's results (workers and executor do not)."""

    task: str
    """Canonical task name, e.g. ``Walker-v0``."""
    size: int
    """Grid side n (5 or 10)."""
    method: str
    """Searcher name in :data:`SEARCHERS` (``ga``, ``auto``)."""
    budget: int
    """Number of unique evaluated bodies."""
    protocol: str
    """Fitness protocol name."""
    protocol_params: dict[str, Any]
    """The protocol's full parameters."""
    seed: int = 0
    """Seeds the searcher's RNG and every evaluation."""
    pop_size: int = 25
    """Bodies per generation."""
    options: dict[str, Any] = field(default_factory=dict)
    """Method-specific options (e.g. the agent's ablation switches and LLM backend spec)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        known = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        return cls(**known)

    def settings(self) -> EvalSettings:
        return EvalSettings(self.task, self.size, self.protocol, self.protocol_params, self.seed)


@dataclass
class RunContext:
    """Services injected into searcher builders (the agent needs an LLM backend and the store)."""

    store: RunStore | None = None
    llm: Any = None
    extras: dict[str, Any] = field(default_factory=dict)


SearcherBuilder = Callable[[RunConfig, np.random.Generator, RunContext], Searcher]


def _build_ga(cfg: RunConfig, rng: np.random.Generator, ctx: RunContext) -> Searcher:
    ga_opts = {k: v for k, v in cfg.options.items() if k in GAConfig.__dataclass_fields__}
    return GeneticAlgorithm(GAConfig(size=cfg.size, pop_size=cfg.pop_size, **ga_opts), cfg.budget, rng)


SEARCHERS: dict[str, SearcherBuilder] = {"ga": _build_ga}


def build_searcher(cfg: RunConfig, ctx: RunContext) -> Searcher:
    if cfg.method not in SEARCHERS:
        _load_plugins()
    if cfg.method not in SEARCHERS:
        raise ValueError(f"unknown method {cfg.method!r}; known: {sorted(SEARCHERS)}")
    return SEARCHERS[cfg.method](cfg, np.random.default_rng(cfg.seed), ctx)


def _load_plugins() -> None:
    import autorobotist.search.auto
    import autorobotist.search.transfer  # noqa: F401  (registers "upsample")


@dataclass
class RunOutcome:
    path: Path
    reason: str
    evaluations: int
    budget: int
    best_fitness: float | None
    best_eval_index: int | None
    wall_s: float

    def summary(self) -> str:
        best = "none" if self.best_fitness is None else f"{self.best_fitness:.4f} (eval #{self.best_eval_index})"
        return (f"run {self.path} {self.reason}: {self.evaluations}/{self.budget} evaluations, "
                f"best fitness {best}, {self.wall_s:.1f} s")


def _pending_from_store(store: RunStore, searcher: Searcher) -> PendingBatch | None:
    """Restore the searcher from the last saved state; return a half-done batch, if any."""
    last = store.last_generation()
    next_gen = 0 if last is None else int(last["generation"]) + 1
    batch = store.batch(next_gen)
    if batch is None:
        if last is not None:
            searcher.load_state_dict(last["searcher_state"])
        return None
    searcher.load_state_dict(batch["searcher_state"])
    candidates = [Candidate.from_dict(c) for c in batch["candidates"]]
    done: dict[int, Evaluated] = {}
    for rec in store.evaluations(next_gen):
        if rec.batch_pos >= len(candidates) or candidates[rec.batch_pos].body.hash != rec.body_hash:
            raise StoreError(
                f"{store.path}: evaluation {rec.eval_index} does not match the recorded batch of "
                f"generation {next_gen}: the store is inconsistent"
            )
        done[rec.batch_pos] = Evaluated(candidates[rec.batch_pos], rec.fitness, rec.error, rec.eval_index)
    return PendingBatch(next_gen, int(batch["first_eval_index"]), candidates, done)


def _run(store: RunStore, cfg: RunConfig, executor: Executor, cache: EvalCache | None,
         ctx: RunContext, progress: bool, extra_observers: list[Observer], resume: bool) -> RunOutcome:
    t0 = time.perf_counter()
    ctx.store = store
    if resume:
        store.rewind_llm_records()  # before the agent counts its records: one timeline, exact replay
    searcher = build_searcher(cfg, ctx)
    pending = _pending_from_store(store, searcher) if resume else None
    settings = cfg.settings()
    done = store.n_evaluations()
    best = store.best()
    observers: list[Observer] = [StoreObserver(store, settings)]
    keep = store.meta("keep_policies", "none") or "none"
    if keep != "none":
        observers.append(PolicyObserver(store, keep))
    observers += list(getattr(searcher, "observers", []))
    observers += extra_observers
    observers.append(ProgressObserver(cfg.budget, done, best.fitness if best else None,
                                      label=f"{cfg.method} {cfg.task} {cfg.size}x{cfg.size}", enabled=progress))
    store.set_meta("status", "running")
    loop = SearchLoop(searcher, settings, executor, cache, observers)
    try:
        reason = loop.run(pending)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: nothing computed is lost, `resume` continues
        store.set_meta("status", "interrupted")
        raise
    best = store.best()
    return RunOutcome(store.path, "finished" if reason == "budget" else reason, store.n_evaluations(),
                      cfg.budget, best.fitness if best else None, best.eval_index if best else None,
                      time.perf_counter() - t0)


def start_run(cfg: RunConfig, out: str | Path, *, executor: Executor | None = None,
              workers: int | None = None, cache: EvalCache | None = None, ctx: RunContext | None = None,
              progress: bool = True, observers: list[Observer] | None = None,
              keep_policies: str = "none") -> RunOutcome:
    """Create ``out`` and run ``cfg`` to the end.

    ``keep_policies`` (``none`` | ``all`` | ``top-K``) keeps the trained controllers of PPO evaluations
    in ``out/policies/`` (a run setting, recorded in the store, kept on resume; no effect on results).
    """
    parse_keep_policies(keep_policies)
    from autorobotist.tasks import get_task

    spec = get_task(cfg.task)
    spec.env_id(cfg.size)
    cfg.task = spec.name
    ctx = ctx or RunContext()
    build_searcher(cfg, RunContext(llm=ctx.llm, extras=ctx.extras))  # validate before creating files
    own = executor is None
    executor = executor or make_executor("pool", workers=workers)
    try:
        with RunStore.create(out, cfg.to_dict()) as store:
            if keep_policies != "none":
                store.set_meta("keep_policies", keep_policies)
            return _run(store, cfg, executor, cache, ctx, progress, observers or [], resume=False)
    finally:
        if own:
            executor.close()


def resume_run(path: str | Path, *, executor: Executor | None = None, workers: int | None = None,
               cache: EvalCache | None = None, ctx: RunContext | None = None, progress: bool = True,
               observers: list[Observer] | None = None, retry_failed: bool = False) -> RunOutcome:
    """Continue the run in ``path`` from its last saved state.

    ``retry_failed``: first forget the failed evaluations of the latest generation
    (:meth:`RunStore.reopen_failed`), so that they are evaluated again — for a generation that failed
    because of the environment (a timeout too small, a broken install), e.g. a whole generation 0.
    """
    with RunStore.open(path, writer=True) as store:
        cfg = RunConfig.from_dict(store.config)
        if retry_failed:
            if store.status == "finished":
                raise StoreError(f"{path} is finished (its budget is spent): nothing to re-evaluate")
            store.reopen_failed()
        if store.status == "finished":
            best = store.best()
            return RunOutcome(store.path, "already finished", store.n_evaluations(), cfg.budget,
                              best.fitness if best else None, best.eval_index if best else None, 0.0)
        own = executor is None
        executor = executor or make_executor("pool", workers=workers)
        try:
            return _run(store, cfg, executor, cache, ctx or RunContext(), progress, observers or [],
                        resume=True)
        finally:
            if own:
                executor.close()
