"""Plan an experiment: the grid of runs, each with its state on disk, and what it will cost.

:func:`plan_experiment` lists every run of the grid (sources before their dependants) and reads
its state from the run folder (``new``, ``resume`` or ``done``); a run whose stored configuration
differs from the plan is refused (:func:`_config_mismatch`).  :func:`estimate` and
:func:`describe_plan` give the dry-run report (evaluations, core-hours, the LLM backends the plan
needs, checked by :func:`check_llm_backends`; the critical path, :func:`critical_path`).  Running the plan is
:mod:`autorobotist.experiment.runner`; its tables, :mod:`autorobotist.experiment.results`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autorobotist.evaluation.types import canonical_json
from autorobotist.experiment.cost import (
    LLM_LATENCY_S,
    MEDIAN_VOXELS,
    OTHER_LLM_CALLS,
    REFERENCE_MACHINE,
    EvalCost,
    RunPath,
    eval_cost,
    experiment_wall_s,
    format_duration,
    llm_phase_s,
    run_path,
    screened_cost,
    screened_shares,
)
from autorobotist.experiment.spec import SOURCE_SIZE, ExperimentError, ExperimentSpec, VariantSpec
from autorobotist.experiment.tables import DONE_STATUSES
from autorobotist.run.config import RunConfig

UPSAMPLE_EVALS_ESTIMATE = 1
"""Evaluations assumed per upsample step in estimates (the upsampled source elite)."""
UPSAMPLE_MISSING = ("upsample variants need autorobotist.run.upsample.upsample_run, which this "
                    "installation does not provide")


@dataclass
class PlannedRun:
    """One cell of the grid and what has to happen to it."""

    key: str
    task: str
    size: int
    variant: VariantSpec
    seed: int
    path: Path
    """Where the run lives (this experiment's folder, or ``source_experiment`` for a reused source)."""
    budget: int | None
    """Evaluations of a search run (None for upsample steps)."""
    config: RunConfig | None
    """The run's configuration (search variants)."""
    source_key: str | None = None
    """The 5×5 run this one needs (library import or upsampling)."""
    state: str = "new"
    """``new``, ``resume`` or ``done``."""
    status: str = "missing"
    """Run store status found on disk (``missing`` if there is no run yet)."""
    evaluations: int = 0
    """Evaluations already in the store."""
    external: bool = False
    """The run belongs to ``source_experiment`` (reused, never run from here)."""
    keep_policies: str = "none"
    """Trained PPO controllers the run keeps in ``policies/`` (the experiment's ``keep_policies``, applied
    when the run starts or resumes from here; not part of its configuration)."""
    confirm_total: int = 0
    """Confirm evaluations of the run under the experiment's ``confirm`` (``top * seeds``; 0 without one,
    for upsample steps and for runs reused from ``source_experiment``)."""
    confirm_todo: int = 0
    """Of those, not yet stored with a fitness."""

    @property
    def kind(self) -> str:
        return self.variant.kind

    @property
    def remaining(self) -> int:
        """Evaluations still to do (upsample: the estimate)."""
        if self.state == "done":
            return 0
        if self.budget is None:
            return UPSAMPLE_EVALS_ESTIMATE
        return max(0, self.budget - self.evaluations)


@dataclass
class Estimate:
    """Dry-run totals: evaluations and core-seconds, all and still to do."""

    evaluations: int = 0
    evaluations_todo: int = 0
    core_s: float = 0.0
    core_s_todo: float = 0.0
    held_s_todo: float = 0.0
    """Core-seconds held by what is still to do: an evaluation on c cores per evaluation holds its c
    cores for its whole wall (= ``core_s_todo`` at 1 core per evaluation)."""
    per_run_s: dict[str, float] = field(default_factory=dict)
    """Core-seconds still to do per run key."""
    bases: dict[str, EvalCost] = field(default_factory=dict)
    """One cost basis per (task, size), keyed ``"<task> <n>x<n>"``."""
    guesses: bool = False
    paths: dict[str, RunPath] = field(default_factory=dict)
    """Each run's own critical path still to go (its generations one after the other), by run key."""
    chain: list[str] = field(default_factory=list)
    """The longest chain of runs still to go (a source run before its dependant), first run first."""
    critical_s: float = 0.0
    """Wall seconds of that chain: no number of workers finishes the plan sooner."""
    llm_latency_s: float = LLM_LATENCY_S
    """Per-call latency of a language-model backend the paths assume."""
    confirm_evaluations: int = 0
    """Of :attr:`evaluations`, the ``confirm`` evaluations (``top * seeds`` per search run)."""
    confirm_todo: int = 0
    """Of :attr:`evaluations_todo`, the ``confirm`` evaluations."""
    confirm_core_s_todo: float = 0.0
    """Of :attr:`core_s_todo`, the ``confirm`` evaluations' core-seconds."""

    def wall_s(self, workers: int) -> float:
        """Wall seconds of what is still to do on ``workers`` cores."""
        return experiment_wall_s(self.held_s_todo or self.core_s_todo, workers, self.critical_s)


def _planned_config(spec: ExperimentSpec, task: str, size: int, v: VariantSpec, seed: int,
                    source_path: Path | None) -> RunConfig:
    opts = dict(v.options)
    if v.import_library_from:
        assert source_path is not None
        opts["import_library"] = os.path.abspath(source_path)
    if v.method == "auto":
        if spec.prompts and "prompts" not in opts:
            opts["prompts"] = os.path.abspath(spec.prompts)
        if spec.on_llm_failure:
            opts["on_llm_failure"] = spec.on_llm_failure
    assert v.method is not None
    return RunConfig(task, size, v.method, spec.budget(task, size, v), spec.protocol, dict(spec.params), seed,
                     spec.pop_size, opts, spec.rung_screen)


def _config_mismatch(planned: RunConfig, stored: dict[str, Any]) -> list[str]:
    """Differences between a planned and a stored run configuration (option keys set by the plan only)."""
    out = []
    s = RunConfig.from_dict(stored)
    for name in ("task", "size", "method", "budget", "protocol", "seed", "pop_size"):
        if getattr(planned, name) != getattr(s, name):
            out.append(f"{name}: stored {getattr(s, name)!r}, planned {getattr(planned, name)!r}")
    if canonical_json(planned.protocol_params) != canonical_json(s.protocol_params):
        out.append("protocol parameters differ")
    if planned.rung_screen != s.rung_screen:
        out.append(f"rung_screen: stored {s.rung_screen!r}, planned {planned.rung_screen!r}")
    for k, v in planned.options.items():
        if k in ("import_library", "prompts"):  # paths: the folder may have moved (prompts: hashes are checked)
            continue
        if k in ("on_llm_failure", "llm_options"):  # this session's policy and endpoint settings (timeouts,
            continue                                # context, max_tokens): not what the run computed so far
        if k == "llm" and _same_endpoint_model(str(v), s.options.get(k)):
            continue
        if canonical_json(s.options.get(k)) != canonical_json(v):
            out.append(f"option {k}: stored {s.options.get(k)!r}, planned {v!r}")
    return out


def _same_endpoint_model(planned: str, stored: Any) -> bool:
    """A planned ``openai`` (the model the server serves) matches the ``openai:MODEL`` its preflight stored."""
    return planned.strip() == "openai" and isinstance(stored, str) and stored.startswith("openai:")


def _inspect_run(p: PlannedRun) -> None:
    """Fill ``state`` / ``status`` / ``evaluations`` from the run folder on disk."""
    from autorobotist.store.run import RunStore, StoreError

    if not (p.path / "run.sqlite").exists():
        p.state, p.status, p.evaluations = "new", "missing", 0
        return
    try:
        with RunStore.open(p.path, readonly=True) as store:
            p.status = store.status
            p.evaluations = store.n_evaluations()
            stored = store.config
    except StoreError as exc:
        raise ExperimentError(f"{p.path}: {exc}") from exc
    if p.config is not None:
        diff = _config_mismatch(p.config, stored)
        if diff:
            raise ExperimentError(
                f"{p.path} was created with another configuration ({'; '.join(diff)}): "
                "remove that run folder or use another --out"
            )
    p.state = "done" if p.status in DONE_STATUSES else "resume"


def default_out(spec: ExperimentSpec) -> Path:
    return Path("experiments") / spec.name


def plan_experiment(spec: ExperimentSpec, out: str | Path) -> list[PlannedRun]:
    """Every run of the grid, sources before their dependants, with its state on disk.

    Order: size (5×5 first, so transfer sources finish early), then task, seed and variant order.
    """
    out = Path(out)
    ext = Path(spec.source_experiment) if spec.source_experiment else None
    runs: dict[str, PlannedRun] = {}
    sizes = sorted({s for v in spec.variants for s in spec.variant_sizes(v)})
    by_name = {v.name: v for v in spec.variants}

    def source_location(task: str, seed: int, vname: str) -> tuple[str, Path, bool]:
        """Where the 5×5 run of ``vname`` lives: a finished run of the same name and configuration in
        ``source_experiment`` is reused; otherwise it is (or will be) in this experiment."""
        key = spec.run_key(task, SOURCE_SIZE, vname, seed)
        v = by_name[vname]
        if ext is not None and (ext / key / "run.sqlite").exists() and v.kind == "search" \
                and not v.import_library_from:
            cfg = _planned_config(spec, task, SOURCE_SIZE, v, seed, None)
            probe = PlannedRun(key, task, SOURCE_SIZE, v, seed, ext / key, cfg.budget, cfg)
            try:
                _inspect_run(probe)
            except ExperimentError:  # another configuration: not a source of this experiment
                probe.state = "mismatch"
            if probe.state == "done":
                return key, ext / key, True
        return key, out / key, False

    for size in sizes:
        for task in spec.tasks:
            for seed in spec.seeds:
                for v in spec.variants:
                    if size not in spec.variant_sizes(v):
                        continue
                    key = spec.run_key(task, size, v.name, seed)
                    src_key = src_path = None
                    if v.depends_on:
                        src_key, src_path, _ = source_location(task, seed, v.depends_on)
                    if v.kind == "upsample":
                        p = PlannedRun(key, task, size, v, seed, out / key, None, None, src_key,
                                       keep_policies=spec.keep_policies)
                        _inspect_run(p)
                        runs[key] = p
                        continue
                    path, external = out / key, False
                    if size == SOURCE_SIZE and ext is not None:
                        _, loc, external = source_location(task, seed, v.name)
                        path = loc
                    cfg = _planned_config(spec, task, size, v, seed, src_path)
                    p = PlannedRun(key, task, size, v, seed, path, cfg.budget, cfg, src_key, external=external,
                                   keep_policies=spec.keep_policies)
                    _inspect_run(p)
                    if spec.confirm is not None and not external:
                        from autorobotist.run.confirm import missing_confirmations

                        p.confirm_total = spec.confirm.evaluations
                        p.confirm_todo = (missing_confirmations(p.path, spec.confirm.top, spec.confirm.seeds)
                                          if p.state == "done" else p.confirm_total)
                    runs[key] = p
    return list(runs.values())


def _generation_sizes(spec: ExperimentSpec, p: PlannedRun) -> list[int]:
    """Bodies per generation of the search run ``p`` with no failed evaluation, shape (G,): the GA's new children
    after its first generation (:func:`~autorobotist.search.ga.generation_sizes`), the agent's ``pop_size``."""
    from autorobotist.search.ga import generation_sizes

    budget = p.budget if p.budget is not None else UPSAMPLE_EVALS_ESTIMATE
    if p.variant.method == "ga":
        survival = p.variant.options.get("max_survival")
        return generation_sizes(spec.pop_size, budget, *([] if survival is None else [float(survival)]))
    return [min(spec.pop_size, budget - g * spec.pop_size) for g in range(-(-budget // spec.pop_size))]


def estimate(spec: ExperimentSpec, plan: list[PlannedRun], llm_latency_s: float | None = None) -> Estimate:
    """Evaluations, core-seconds and the critical path of the plan (see :mod:`autorobotist.experiment.cost`);
    ``llm_latency_s``: per-call latency of a language-model backend (None: :data:`LLM_LATENCY_S`)."""
    est = Estimate(llm_latency_s=LLM_LATENCY_S if llm_latency_s is None else float(llm_latency_s))
    for p in plan:
        c = eval_cost(spec.protocol, spec.params, p.task, p.size)
        est.bases.setdefault(f"{p.task} {p.size}x{p.size}", c)
        est.guesses |= c.guess
        body = slowest = c  # a search body; a generation's slowest (confirm evaluations: c)
        if spec.rung_screen is not None and p.variant.kind == "search":
            rung = eval_cost("ppo-short", {**spec.params, "total_timesteps": spec.rung_screen["steps"]},
                             p.task, p.size)
            rung_share, full_share = screened_shares(_generation_sizes(spec, p), spec.rung_screen["keep"])
            body = screened_cost(rung, c, full_share, rung_share)
            slowest = screened_cost(rung, c, 1.0)
        searched = p.budget if p.budget is not None else UPSAMPLE_EVALS_ESTIMATE
        total = searched + p.confirm_total
        todo = p.remaining + p.confirm_todo
        est.evaluations += total
        est.evaluations_todo += todo
        est.confirm_evaluations += p.confirm_total
        est.confirm_todo += p.confirm_todo
        est.confirm_core_s_todo += p.confirm_todo * c.seconds
        if body is c:  # every evaluation one of the protocol's
            est.core_s += total * c.seconds
            est.per_run_s[p.key] = todo * c.seconds
            est.held_s_todo += todo * spec.cores_per_eval * c.wall_s(spec.cores_per_eval)
        else:
            est.core_s += searched * body.seconds + p.confirm_total * c.seconds
            est.per_run_s[p.key] = p.remaining * body.seconds + p.confirm_todo * c.seconds
            est.held_s_todo += spec.cores_per_eval * (p.remaining * body.wall_s(spec.cores_per_eval)
                                                      + p.confirm_todo * c.wall_s(spec.cores_per_eval))
        est.core_s_todo += est.per_run_s[p.key]
        est.paths[p.key] = planned_path(spec, p, c, est.llm_latency_s, slowest)
    est.chain, est.critical_s = critical_path(plan, est.paths)
    return est


def planned_path(spec: ExperimentSpec, p: PlannedRun, cost: EvalCost, llm_latency_s: float,
                 body: EvalCost | None = None) -> RunPath:
    """``p``'s own critical path still to go: its remaining generations (an upsample step: one), each
    its slowest body on ``spec.cores_per_eval`` cores, then (an auto run with a language model) its LLM
    phase at ``llm_latency_s`` per call; then, with the experiment's ``confirm``, its confirm evaluations
    (one batch: its slowest body).  ``body``: a generation's body when it is not one ``cost`` evaluation
    (a rung-screened run: the rung, then the full evaluation)."""
    slowest = cost.wall_s(spec.cores_per_eval, slowest=True)
    confirm_s = slowest if p.confirm_todo else 0.0
    if p.state == "done":
        return RunPath(0, 0.0, 0.0, confirm_s)
    generations = math.ceil(p.remaining / spec.pop_size) if p.budget is not None else 1
    per_generation = (body or cost).wall_s(spec.cores_per_eval, slowest=True)
    return run_path(generations, per_generation, _llm_phase(spec, p, llm_latency_s), confirm_s)


def _llm_phase(spec: ExperimentSpec, p: PlannedRun, llm_latency_s: float) -> float:
    """Wall seconds of one generation's LLM calls of ``p`` (0 unless an auto run with a language model)."""
    if p.config is None or p.config.method != "auto":
        return 0.0
    from autorobotist.llm import default_backend_spec
    from autorobotist.llm.base import check_concurrency, default_concurrency

    opts = p.config.options
    backend = str(opts.get("llm") or default_backend_spec())
    if not backend.startswith("openai"):  # the offline heuristic and replays answer in milliseconds
        return 0.0
    value = opts.get("llm_concurrency")
    concurrency = default_concurrency(True) if value is None else check_concurrency(value)
    path_a = spec.pop_size if opts.get("pure_llm") else min(spec.pop_size, int(opts.get("path_a", 15)))
    propose = min(int(opts.get("elite_k", 5)), path_a)  # one call per elite parent with a Path A slot
    other = OTHER_LLM_CALLS.get(p.size, max(OTHER_LLM_CALLS.values()))
    return llm_phase_s(llm_latency_s, propose, concurrency, other)


def critical_path(plan: list[PlannedRun], paths: dict[str, RunPath]) -> tuple[list[str], float]:
    """The longest chain of runs still to go (a run after the source it imports from or upsamples) and
    its wall seconds: each run's own path plus that of the chain before it.  ``plan`` lists sources first."""
    best: dict[str, tuple[float, list[str]]] = {}
    for p in plan:
        own = paths[p.key].seconds
        before, chain = best.get(p.source_key or "", (0.0, []))
        best[p.key] = (before + own, [*chain, p.key] if own > 0 else chain)
    if not best:
        return [], 0.0
    seconds, chain = max(best.values(), key=lambda t: t[0])
    return chain, seconds


def default_parallel_runs(slots: int, pop_size: int) -> int:
    """Runs in flight so that ``slots`` workers stay busy across generation boundaries.

    While one run waits for the last bodies of its generation, the others must have at least
    ``slots`` bodies queued: ``ceil(4 · slots / pop_size) + 1`` runs (at least 2), e.g. 2 runs on 2
    workers, 3 on 8, 12 on 64 (bench/RESULTS.md).
    """
    return max(2, math.ceil(4 * slots / max(1, pop_size)) + 1)


def describe_plan(spec: ExperimentSpec, plan: list[PlannedRun], out: Path, workers: int | None = None,
                  executor: str = "pool", llm_latency_s: float | None = None) -> str:
    """The dry-run report: the grid, evaluation counts, the cost estimate and the critical path."""
    est = estimate(spec, plan, llm_latency_s)
    n_workers = workers or os.cpu_count() or 1
    lines = [f"experiment {spec.name} -> {out}",
             f"protocol {spec.protocol} {canonical_json(spec.params)}",
             f"tasks {', '.join(spec.tasks)}; seeds {spec.seeds}; pop_size {spec.pop_size}; table {spec.table.kind}",
             ""]
    head = f"{'run':44s} {'variant':14s} {'method':8s} {'budget':>6s} {'state':>14s} {'core-h to do':>12s}"
    lines += [head, "-" * len(head)]
    for p in plan:
        method = p.variant.method or f"upsample<{p.variant.source}"
        budget = str(p.budget) if p.budget is not None else "-"
        state = {"new": "new", "resume": f"resume {p.evaluations}/{p.budget}" if p.budget else "resume",
                 "done": "reused" if p.external else "finished"}[p.state]
        if p.source_key and p.state != "done":
            state += "*"
        lines.append(f"{p.key:44s} {p.variant.name:14s} {method:8s} {budget:>6s} {state:>14s} "
                     f"{est.per_run_s[p.key] / 3600:12.2f}")
    n_new = sum(p.state == "new" for p in plan)
    n_res = sum(p.state == "resume" for p in plan)
    n_done = sum(p.state == "done" for p in plan)
    lines += ["", f"runs: {len(plan)} ({n_new} to start, {n_res} to resume, {n_done} finished)"]
    if any(p.source_key and p.state != "done" for p in plan):
        lines.append("* waits for its 5x5 source run (library import or upsampling)")
    if any(p.kind == "upsample" for p in plan):
        if upsample_function() is None:
            lines.append(f"WARNING: {UPSAMPLE_MISSING}: those runs will fail")
        lines.append(f"upsample steps are counted as {UPSAMPLE_EVALS_ESTIMATE} evaluation each")
    lines.append(f"evaluations: {est.evaluations:,} in all, {est.evaluations_todo:,} to do")
    if spec.confirm is not None:
        c = spec.confirm
        lines.append(f"confirm: top {c.top} distinct bodies x {c.seeds} fresh seeds = {c.evaluations} evaluations "
                     f"per search run, priced at the run's task and size: {est.confirm_evaluations:,} in all, "
                     f"{est.confirm_todo:,} to do ({est.confirm_core_s_todo / 3600:,.2f} core-hours, included above)")
    if spec.keep_policies != "none":
        lines.append(f"keep_policies {spec.keep_policies}: runs keep their trained PPO controllers in "
                     "<run>/policies/ (PPO protocols only)")
    lines.append("cost per evaluation (core-seconds, estimated on " + REFERENCE_MACHINE + "):")
    for where, c in est.bases.items():
        lines.append(f"  {where:22s} {c.seconds:10.1f} s  ({c.basis})")
    lines.append(f"estimated cost: {est.core_s / 3600:,.1f} core-hours in all, "
                 f"{est.core_s_todo / 3600:,.1f} core-hours to do")
    if spec.cores_per_eval > 1 and est.core_s_todo > 0:
        lines.append(f"cores_per_eval {spec.cores_per_eval}: each evaluation holds {spec.cores_per_eval} cores for its "
                     f"wall, {est.held_s_todo / 3600:,.1f} core-hours held (the learner uses one of them)")
    if est.core_s_todo > 0:
        lines += describe_critical_path(spec, plan, est)
        walls = [n_workers] + [n for n in (16, 64, 256) if n > n_workers]

        def wall(n: int) -> str:
            bound = ", the critical path" if est.critical_s >= (est.held_s_todo or est.core_s_todo) / n else ""
            return f"{n} workers ≈ {format_duration(est.wall_s(n))}{bound}"

        lines.append("wall time = max(core-hours / workers, critical path): " + "; ".join(wall(n) for n in walls)
                     + f" (this command: --executor {executor}, {n_workers} workers; a worker is one core"
                     + (f", so {n_workers} cores run {max(1, n_workers // spec.cores_per_eval)} evaluations at once at "
                        f"cores_per_eval {spec.cores_per_eval})" if spec.cores_per_eval > 1 else ")"))
    if est.guesses:
        lines.append("note: the protocol's cost is unknown; the estimate assumes 10 s per evaluation")
    tokens = _token_estimate(plan)
    if tokens is not None:
        lines.append(tokens.line())
    try:
        lines += check_llm_backends(plan)
    except ExperimentError as exc:
        lines.append(f"WARNING: {exc}")
    return "\n".join(lines)


def _token_estimate(plan: list[PlannedRun]) -> Any:
    """The LLM-token estimate of the plan's agent runs to do whose backend is a language model."""
    from autorobotist.experiment.tokens import estimate_tokens_todo

    runs = []
    for p in plan:
        if p.state == "done" or p.config is None or p.config.method != "auto" or p.budget is None:
            continue
        spec = str(p.config.options.get("llm") or "")
        if not spec:
            from autorobotist.llm import default_backend_spec

            spec = default_backend_spec()
        if spec.startswith("openai"):
            runs.append((p.size, max(0, p.budget - p.evaluations), p.config.pop_size))
    return estimate_tokens_todo(runs) if runs else None


def describe_critical_path(spec: ExperimentSpec, plan: list[PlannedRun], est: Estimate) -> list[str]:
    """The dry-run lines of the critical path: the chain, and per run its generations × (slowest body +
    LLM phase)."""
    if not est.chain:
        return []
    voxels = ", ".join(f"{v} at {n}x{n}" for n, v in MEDIAN_VOXELS.items())
    lines = [f"critical path ≈ {format_duration(est.critical_s)} (no number of workers finishes sooner): the "
             "longest chain of runs, each generation waiting for its slowest body, then for its LLM calls"]
    for key in est.chain:
        path = est.paths[key]
        llm = f" + LLM {format_duration(path.llm_s)}" if path.llm_s else ""
        lines.append(f"  {key}: {path.generations} generations × (slowest body {format_duration(path.body_s)}"
                     f"{llm}) ≈ {format_duration(path.seconds)}")
    lines.append(f"  slowest body: a full n×n grid, its simulation time scaled by n² / the median measured body's "
                 f"voxels ({voxels}); on cores_per_eval {spec.cores_per_eval}: the training envs' part spread "
                 "over min(cores, n_envs), the learner on one core")
    if any(est.paths[p.key].llm_s for p in plan):
        other = ", ".join(f"{v:g} at {n}x{n}" for n, v in OTHER_LLM_CALLS.items())
        lines.append(f"  LLM per generation (auto runs with a language model): {est.llm_latency_s:g} s per call "
                     f"(--llm-latency) × (⌈Propose calls / llm_concurrency⌉ + other calls one after the other: "
                     f"{other})")
    elif any(p.variant.method == "auto" and p.state != "done" for p in plan):
        lines.append("  LLM time: 0 (no auto run uses a language model, or --llm-latency 0)")
    return lines


def upsample_function() -> Callable[..., Any] | None:
    """``autorobotist.run.upsample.upsample_run`` when this installation has it, else None."""
    try:
        from autorobotist.run import upsample as transfer
    except ImportError:
        return None
    fn = getattr(transfer, "upsample_run", None)
    return fn if callable(fn) else None


def llm_specs(plan: list[PlannedRun]) -> dict[str, list[str]]:
    """LLM backend spec → run keys, for the auto runs of ``plan`` not yet done (default spec filled in).

    (An experiment's ``llm_options`` — timeouts, retries, deadline — were checked when it was loaded.)
    """
    from autorobotist.llm import default_backend_spec

    out: dict[str, list[str]] = {}
    for p in plan:
        if p.state == "done" or p.config is None or p.config.method != "auto":
            continue
        spec = p.config.options.get("llm") or default_backend_spec()
        out.setdefault(str(spec), []).append(p.key)
    return out


def llm_options_of(plan: list[PlannedRun]) -> dict[str, Any]:
    """The ``llm_options`` of the plan's first auto run that sets them (the endpoint settings of the probe)."""
    for p in plan:
        if p.config is not None and p.config.method == "auto" and p.config.options.get("llm_options"):
            return dict(p.config.options["llm_options"])
    return {}


def check_llm_backends(plan: list[PlannedRun]) -> list[str]:
    """Build every LLM backend the plan needs once; returns one line per spec, raises if one cannot be built.

    An ``openai`` endpoint is probed first (:func:`autorobotist.run.services.preflight_llm`: the model is
    served, the key accepted, one test completion answered), so an experiment stops before its first run
    when its model cannot answer; the probe's line is returned with the others.  Replay backends are
    checked when their run starts (they need the recorded run).
    """
    from autorobotist.llm import OFFLINE_LABEL, make_backend
    from autorobotist.run.services import preflight_llm

    lines = []
    options = llm_options_of(plan)
    for spec, keys in llm_specs(plan).items():
        if spec.startswith("replay:"):
            lines.append(f"LLM {spec}: {len(keys)} runs (checked when they start)")
            continue
        try:
            probed = preflight_llm(spec, options)
            backend = make_backend(spec if probed is None else f"openai:{probed.model}")
        except (ValueError, KeyError, ImportError) as exc:
            raise ExperimentError(f"LLM backend {spec!r} of {len(keys)} auto run(s) (e.g. {keys[0]}) cannot be "
                                  f"used: {exc}") from exc
        if probed is not None:
            lines.append(probed.line())
            lines += [f"WARNING: {w}" for w in probed.warnings]
        label = backend.label
        if not backend.is_language_model and OFFLINE_LABEL not in label:
            label += f"  [{OFFLINE_LABEL}]"
        lines.append(f"LLM {spec}: {label}, {len(keys)} runs")
    return lines
