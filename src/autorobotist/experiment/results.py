"""Summarise an experiment from what is on disk: ``runs.csv`` and the spec's table.

:func:`collect_results` reads every planned run's status, fitness sequence and, for an agent run, what
answered its LLM calls (:func:`autorobotist.llm.describe.agent_setup`; an upsample step shows its
source run's) from its run store; :func:`write_summary` writes ``runs.csv`` (:func:`write_runs_csv`)
and the table of the spec (:mod:`autorobotist.experiment.tables`: ``table1``, ``table2`` or
``variants``, Markdown + CSV).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from autorobotist.experiment.plan import PlannedRun
from autorobotist.experiment.spec import ExperimentSpec
from autorobotist.experiment.tables import Results, RunResult, Table, build_table, write_table
from autorobotist.llm.describe import agent_setup
from autorobotist.run.summary import AGENT_METHODS

__all__ = ["AGENT_METHODS", "collect_results", "write_runs_csv", "write_summary"]


def collect_results(plan: list[PlannedRun]) -> Results:
    """Read every planned run's summary (:func:`autorobotist.run.summary.summarise_store`: fitness sequence,
    status, GA-fallback share, confirmation) and LLM setup from disk (for the tables)."""
    from autorobotist.run.summary import summarise_store
    from autorobotist.store.run import RunStore, StoreError

    results: Results = {}
    by_key: dict[str, RunResult] = {}
    for p in plan:
        r = RunResult(p.key, p.task, p.size, p.variant.name, p.seed, "missing", [], p.budget)
        if p.config is not None and p.config.method in AGENT_METHODS:  # as planned, until the store says more
            r.setup = agent_setup(p.config.options)
        if (p.path / "run.sqlite").exists():
            try:
                with RunStore.open(p.path, readonly=True) as store:
                    r.status = store.status
                    s = summarise_store(store)
            except StoreError:
                r.status = "unreadable"
            else:
                r.fitness = list(s.fitness)
                r.budget = s.budget if s.budget is not None else p.budget
                r.confirmed = s.confirmed
                if s.method in AGENT_METHODS:
                    r.setup = agent_setup(dict(s.options), s.llm_label)
                fb = s.fallback
                if fb is not None:
                    r.ga_share, r.upkeep_share = fb.share, fb.upkeep_share
                    r.upkeep = "; ".join(f"{op} {o.failed}/{o.calls}" for op, o in fb.upkeep.items() if o.failed)
        results[(p.task, p.size, p.variant.name, p.seed)] = r
        by_key[p.key] = r
    for p in plan:  # an upsample step evaluates its source's elites: the source's agent produced them
        source = by_key.get(p.source_key or "")
        if p.kind == "upsample" and source is not None and source.setup is not None:
            by_key[p.key].setup = source.setup
    return results


def _num(x: float | None, digits: int = 6) -> object:
    return "" if x is None or not math.isfinite(x) else round(x, digits)


def write_runs_csv(results: Results, path: Path) -> Path:
    """``runs.csv``: key, task, size, variant; for an agent run (or an upsample step of one) what answered its
    LLM calls: ``llm_backend`` (:func:`~autorobotist.llm.describe.describe_backend`), ``agent_profile`` and
    ``prompt_set`` ("" where the run records none; all three "" for a GA run); seed, status, evaluations, failed
    evaluations, budget, best fitness (one evaluation on the run's seed); beside it the confirmation
    (:mod:`autorobotist.run.confirm`; all "" when the run was not confirmed): ``confirmed_fitness`` /
    ``confirmed_min`` / ``confirmed_max`` (the best body's mean and range over ``confirm_seeds`` fresh seeds),
    ``best_confirmed_hash`` / ``best_confirmed_fitness`` / ``best_confirmed_min`` / ``best_confirmed_max`` (the
    confirmed body with the highest mean); then GA fallback share, failed share of library-upkeep calls, the
    failed / made upkeep calls per operation, and ``flagged`` (1 when either share is above the run's
    ``flag_share``, the experiment's ``fallback_flag``)."""
    rows = sorted(results.values(), key=lambda r: (r.size, r.task, r.seed, r.variant))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["run", "task", "size", "variant", "llm_backend", "agent_profile", "prompt_set", "seed", "status",
                    "evaluations", "failed", "budget", "best_fitness", "confirmed_fitness", "confirmed_min",
                    "confirmed_max", "confirm_seeds", "best_confirmed_hash", "best_confirmed_fitness",
                    "best_confirmed_min", "best_confirmed_max", "ga_fallback_share", "upkeep_failed_share",
                    "upkeep_failures", "flagged"])
        for r in rows:
            best = r.best if r.fitness else None
            setup = (r.setup.llm, r.setup.profile, r.setup.prompts) if r.setup else ("", "", "")
            c = r.confirmed
            cb = c.best if c is not None else None
            cc = c.best_confirmed if c is not None else None
            confirmed = [_num(cb.mean) if cb else "", _num(cb.low) if cb else "", _num(cb.high) if cb else "",
                         len(c.seeds) if c is not None else "", cc.body_hash if cc else "",
                         _num(cc.mean) if cc else "", _num(cc.low) if cc else "", _num(cc.high) if cc else ""]
            w.writerow([r.key, r.task, r.size, r.variant, *setup, r.seed, r.status, len(r.fitness), r.failed,
                        r.budget or "", _num(best), *confirmed,
                        "" if r.ga_share is None else round(r.ga_share, 4),
                        "" if r.upkeep_share is None else round(r.upkeep_share, 4), r.upkeep,
                        int(r.flagged)])
    tmp.replace(path)
    return path


def write_summary(spec: ExperimentSpec, plan: list[PlannedRun], out: Path) -> tuple[Table | None, list[Path]]:
    """Write ``runs.csv`` and the spec's table (Markdown + CSV) from what is on disk now."""
    out.mkdir(parents=True, exist_ok=True)
    results = collect_results(plan)
    for r in results.values():
        r.flag_share = spec.fallback_flag
    written = [write_runs_csv(results, out / "runs.csv")]
    table = build_table(spec, results)
    if table is not None:
        written += write_table(table, out)
    return table, written
