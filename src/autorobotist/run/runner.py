"""Start a run from its configuration, resume it.

``RunConfig`` (:mod:`autorobotist.run.config`) is everything that determines a run's results;
``start_run`` resolves it (:mod:`autorobotist.run.services`), writes it to a new run folder and runs
the loop; ``resume_run`` rebuilds the searcher from the last saved state and continues (a
half-evaluated generation resumes with its recorded results).  Searchers come from the table in
:mod:`autorobotist.run.searchers`; an ``auto`` run's LLM backend is built once, here, unless the
caller passes one in ``ctx.llm``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from autorobotist.evaluation import make_executor
from autorobotist.evaluation.cache import EvalCache
from autorobotist.evaluation.engine import Executor
from autorobotist.evaluation.shared import ExecutorClosedError
from autorobotist.llm.preflight import ProbeResult
from autorobotist.run.config import RunConfig, RunContext
from autorobotist.run.loop import Observer, PendingBatch, SearchLoop
from autorobotist.run.observers import PolicyObserver, ProgressObserver, StoreObserver, parse_keep_policies
from autorobotist.run.searchers import SEARCHERS, attach_store, build_searcher
from autorobotist.run.services import LLM_METHODS, apply_probe, build_llm, preflight_llm, resolve_config
from autorobotist.search.base import Candidate, Evaluated, Searcher
from autorobotist.store.run import RunStore, StoreError

__all__ = ["SEARCHERS", "RunConfig", "RunContext", "RunOutcome", "resume_run", "start_run"]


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
    pending = PendingBatch(next_gen, int(batch["first_eval_index"]), candidates)
    for rec in store.evaluations(next_gen):
        if rec.batch_pos >= len(candidates) or candidates[rec.batch_pos].body.hash != rec.body_hash:
            raise StoreError(
                f"{store.path}: evaluation {rec.eval_index} does not match the recorded batch of "
                f"generation {next_gen}: the store is inconsistent"
            )
        pending.done[rec.batch_pos] = Evaluated(candidates[rec.batch_pos], rec.fitness, rec.error, rec.eval_index)
        if "rung" in rec.details:  # a screened run: its rung value, or a promoted body's full evaluation
            if rec.details["rung"]:
                pending.rung_fitness[rec.batch_pos] = rec.fitness
            else:
                pending.promoted.add(rec.batch_pos)
                pending.rung_fitness[rec.batch_pos] = rec.details.get("rung_fitness")
    return pending


def _run(store: RunStore, cfg: RunConfig, searcher: Searcher, executor: Executor, cache: EvalCache | None,
         progress: bool, extra_observers: list[Observer], resume: bool) -> RunOutcome:
    t0 = time.perf_counter()
    if resume:
        store.rewind_llm_records()  # before the agent counts its records: one timeline, exact replay
    attach_store(searcher, cfg, store)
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
    except (KeyboardInterrupt, ExecutorClosedError):  # Ctrl-C, SIGTERM, workers gone: `resume` continues
        store.set_meta("status", "interrupted")
        raise
    best = store.best()
    return RunOutcome(store.path, "finished" if reason == "budget" else reason, store.n_evaluations(),
                      cfg.budget, best.fitness if best else None, best.eval_index if best else None,
                      time.perf_counter() - t0)


def _prepare(cfg: RunConfig, ctx: RunContext | None, announce: bool,
             llm_options: dict[str, Any] | None = None, new_run: bool = True
             ) -> tuple[RunConfig, RunContext, ProbeResult | None]:
    """The resolved configuration, a context holding the LLM backend the run needs (built once), and the
    endpoint's preflight (:func:`autorobotist.run.services.preflight_llm`; None for other backends).

    ``llm_options`` override the configuration's for this backend only.  An openai endpoint that cannot
    serve the run raises :class:`~autorobotist.llm.preflight.LLMPreflightError` here, before a run
    folder exists (``new_run``: the settled model and context go into the configuration)."""
    cfg = resolve_config(cfg)
    ctx = ctx or RunContext()
    result = None
    if cfg.method in LLM_METHODS and ctx.llm is None:
        options = {**(cfg.options.get("llm_options") or {}), **(llm_options or {})}
        if "context_tokens" not in options and cfg.options.get("llm_context"):
            options["context_tokens"] = int(cfg.options["llm_context"])
        result = preflight_llm(cfg.options["llm"], options)
        cfg, options = apply_probe(cfg, result, options, new_run=new_run)
        if result is not None and announce:
            print(result.line(), file=sys.stderr)
            for warning in result.warnings:
                print(f"WARNING: {warning}", file=sys.stderr)
        ctx = replace(ctx, llm=build_llm(cfg.options["llm"], announce, options))
    return cfg, ctx, result


def start_run(cfg: RunConfig, out: str | Path, *, executor: Executor | None = None,
              workers: int | None = None, cache: EvalCache | None = None, ctx: RunContext | None = None,
              progress: bool = True, observers: list[Observer] | None = None,
              keep_policies: str = "none", announce: bool = False) -> RunOutcome:
    """Create ``out`` and run ``cfg`` to the end.

    An ``auto`` run's LLM backend is ``ctx.llm``, else built from ``options["llm"]`` (the default
    spec when none is given; ``announce`` prints which backend on stderr).

    ``keep_policies`` (``none`` | ``all`` | ``top-K``) keeps the trained controllers of PPO evaluations
    in ``out/policies/`` (a run setting, recorded in the store, kept on resume; no effect on results).
    """
    parse_keep_policies(keep_policies)
    cfg, ctx, probed = _prepare(cfg, ctx, announce)
    searcher = build_searcher(cfg, ctx)  # before the run folder exists: a bad configuration writes nothing
    own = executor is None
    executor = executor or make_executor("pool", workers=workers)
    try:
        with RunStore.create(out, cfg.to_dict()) as store:
            if keep_policies != "none":
                store.set_meta("keep_policies", keep_policies)
            if probed is not None:
                store.set_meta("llm_preflight", json.dumps(probed.to_dict(), sort_keys=True))
            return _run(store, cfg, searcher, executor, cache, progress, observers or [], resume=False)
    finally:
        if own:
            executor.close()


def resume_run(path: str | Path, *, executor: Executor | None = None, workers: int | None = None,
               cache: EvalCache | None = None, ctx: RunContext | None = None, progress: bool = True,
               observers: list[Observer] | None = None, retry_failed: bool = False,
               llm_options: dict[str, Any] | None = None, announce: bool = False,
               keep_policies: str | None = None) -> RunOutcome:
    """Continue the run in ``path`` from its last saved state (LLM backend as in :func:`start_run`).

    ``retry_failed``: first forget the failed evaluations of the latest generation
    (:meth:`RunStore.reopen_failed`), so that they are evaluated again — for a generation that failed
    because of the environment (a timeout too small, a broken install), e.g. a whole generation 0.
    ``llm_options``: this resume's openai endpoint settings (timeouts, retries), over the run's own;
    the stored configuration keeps the run's.
    ``keep_policies``: None continues with the run's recorded setting (:func:`start_run`); a value
    (``none`` | ``all`` | ``top-K``) replaces it from this resume on (an experiment applies its own).
    """
    if keep_policies is not None:
        parse_keep_policies(keep_policies)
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
        cfg, ctx, probed = _prepare(cfg, ctx, announce, llm_options, new_run=False)
        if probed is not None:
            store.set_meta("llm_preflight", json.dumps(probed.to_dict(), sort_keys=True))
        if keep_policies is not None and keep_policies != (store.meta("keep_policies", "none") or "none"):
            store.set_meta("keep_policies", keep_policies)
        own = executor is None
        executor = executor or make_executor("pool", workers=workers)
        try:
            return _run(store, cfg, build_searcher(cfg, ctx), executor, cache, progress, observers or [],
                        resume=True)
        finally:
            if own:
                executor.close()
