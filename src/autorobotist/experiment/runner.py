"""Run an experiment: every unfinished run of the grid under one folder, then its summary.

``experiments/<name>/`` holds one run folder per grid cell, ``<task>-<n>x<n>-<variant>-s<seed>/``
(an ordinary run store: ``autorobotist show/compare/resume`` work on it), plus

- ``config.yaml``: the configuration as given; ``experiment.json``: the resolved configuration;
- ``state.json``: per run the outcome of its latest attempt (status, error, wall time);
- ``runs.csv``: one line per run (status, evaluations, best fitness, wall time);
- ``table1.md/.csv``, ``table2.md/.csv`` or ``variants.md/.csv``: the summary table.

Running again skips finished runs and resumes interrupted ones (the run store's status), so an
experiment can be stopped at any moment and continued with the same command.  A run whose stored
configuration differs from the plan (e.g. the budget was edited) is refused with a message instead
of being mixed into the tables.  Runs go through :mod:`autorobotist.experiment.scheduler`: up to
``parallel_runs`` runs in flight, all sharing one set of workers, dependencies first.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autorobotist.evaluation.cache import EvalCache
from autorobotist.evaluation.engine import Executor
from autorobotist.experiment.cost import format_duration
from autorobotist.experiment.plan import (
    UPSAMPLE_MISSING,
    PlannedRun,
    check_llm_backends,
    default_out,
    default_parallel_runs,
    plan_experiment,
    upsample_function,
)
from autorobotist.experiment.results import write_summary
from autorobotist.experiment.spec import ConfirmSpec, ExperimentError, ExperimentSpec
from autorobotist.experiment.tables import Table
from autorobotist.run.config import RunConfig

Log = Callable[[str], None]


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class ExperimentOutcome:
    """What :func:`run_experiment` did."""

    out: Path
    plan: list[PlannedRun]
    """The plan as found at the start (states before this call)."""
    final: list[PlannedRun]
    """The plan as found at the end."""
    outcomes: dict[str, Any]
    """Run key → :class:`~autorobotist.experiment.scheduler.TaskOutcome` for the runs executed this time."""
    table: Table | None
    written: list[Path]
    utilisation: dict[str, float] | None
    wall_s: float

    @property
    def ok(self) -> bool:
        """Every run of the grid is done and, with the spec's ``confirm``, every confirm evaluation has a fitness."""
        return all(p.state == "done" and not p.confirm_todo for p in self.final)


def _read_state(out: Path) -> dict[str, Any]:
    f = out / "state.json"
    if not f.exists():
        return {}
    try:
        return json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
    tmp.replace(path)


def _confirm(p: PlannedRun, executor: Executor, cache: EvalCache | None, confirm: ConfirmSpec) -> Any:
    """The spec's ``confirm`` of the finished run ``p`` (only what is not stored yet)."""
    from autorobotist.run.confirm import confirm_run

    outcome = confirm_run(p.path, confirm.top, confirm.seeds, executor=executor, cache=cache)
    if outcome.failed:
        raise ExperimentError(f"confirm: {outcome.failed} of its {outcome.evaluated} confirm evaluations failed "
                              "(the search run is finished; running the experiment again retries them)")
    return outcome


def _run_search(p: PlannedRun, executor: Executor, cache: EvalCache | None,
                confirm: ConfirmSpec | None = None) -> Any:
    """Start or resume the search run ``p``; then, with ``confirm``, confirm its best bodies."""
    from autorobotist.run.runner import resume_run, start_run

    if (p.path / "run.sqlite").exists():
        endpoint = (p.config.options.get("llm_options") if p.config is not None else None) or None
        outcome = resume_run(p.path, executor=executor, cache=cache, progress=False, keep_policies=p.keep_policies,
                             llm_options=endpoint)
    else:
        assert p.config is not None
        cfg = RunConfig.from_dict(json.loads(json.dumps(p.config.to_dict())))
        outcome = start_run(cfg, p.path, executor=executor, cache=cache, progress=False,
                            keep_policies=p.keep_policies)
    if outcome.reason not in ("finished", "already finished") and not outcome.reason.startswith("exhausted"):
        raise ExperimentError(f"run stopped: {outcome.reason}")
    if confirm is not None:
        _confirm(p, executor, cache, confirm)
    return outcome


def _run_upsample(p: PlannedRun, source: Path, executor: Executor, cache: EvalCache | None) -> Any:
    """The upsampling control: ``upsample_run(source, out)``, or resume a half-written upsample run."""
    fn = upsample_function()
    if fn is None:
        raise ExperimentError(UPSAMPLE_MISSING)
    if (p.path / "run.sqlite").exists():
        from autorobotist.run.runner import resume_run

        outcome = resume_run(p.path, executor=executor, cache=cache, progress=False, keep_policies=p.keep_policies)
    else:
        kwargs: dict[str, Any] = {"executor": executor, "cache": cache}
        params = inspect.signature(fn).parameters
        if "size" in params:
            kwargs["size"] = p.size
        if "progress" in params:
            kwargs["progress"] = False
        if "keep_policies" in params:
            kwargs["keep_policies"] = p.keep_policies
        outcome = fn(source, p.path, **kwargs)
    reason = getattr(outcome, "reason", "finished")
    if reason not in ("finished", "already finished"):
        raise ExperimentError(f"upsample run stopped: {reason}")
    return outcome


@contextlib.contextmanager
def _experiment_lock(out: Path) -> Iterator[None]:
    """One ``autorobotist experiment`` per folder at a time (advisory ``flock`` on ``.lock``)."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    fh = open(out / ".lock", "w")  # noqa: SIM115 - held for the context's lifetime
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise ExperimentError(f"another `autorobotist experiment` is running in {out}") from exc
        yield
    finally:
        fh.close()


def run_experiment(spec: ExperimentSpec, out: str | Path | None = None, *, executor: str = "pool",
                   workers: int | None = None, ray_address: str | None = None, parallel_runs: int | None = None,
                   timeout_s: float | None = None, cache: EvalCache | None = None, log: Log | None = _stderr,
                   heartbeat_s: float | None = 60.0, executor_options: dict[str, Any] | None = None,
                   ) -> ExperimentOutcome:
    """Run every unfinished run of ``spec`` under ``out`` and write the summary.

    ``executor``: ``pool`` (local processes), ``ray`` (``ray_address`` None = a local Ray runtime,
    ``auto`` / an address = a cluster) or ``inline`` (threads in this process; tests).  ``workers``:
    evaluation workers (default: all cores / the cluster's CPUs).  ``parallel_runs``: runs in flight
    (default :func:`default_parallel_runs`).  ``executor_options`` go to the ray executor.
    """
    from autorobotist.evaluation.shared import SharedExecutor
    from autorobotist.experiment.scheduler import RunTask, TaskOutcome, run_tasks

    t0 = time.perf_counter()
    out = Path(out) if out is not None else default_out(spec)
    say: Log = log or (lambda msg: None)
    with _experiment_lock(out):
        plan = plan_experiment(spec, out)
        llm_lines = check_llm_backends(plan)
        if spec.source_text:
            (out / "config.yaml").write_text(spec.source_text)
        _write_json(out / "experiment.json", spec.to_dict())
        todo = [p for p in plan if p.state != "done"]
        by_key = {p.key: p for p in plan}
        say(f"experiment {spec.name}: {len(plan)} runs, {len(plan) - len(todo)} finished, "
            f"{sum(p.state == 'resume' for p in todo)} to resume, {sum(p.state == 'new' for p in todo)} to start")
        to_confirm = {p.key: p.confirm_todo for p in plan if p.state == "done" and p.confirm_todo}
        if to_confirm:
            say(f"{len(to_confirm)} finished runs to confirm ({sum(to_confirm.values())} confirm evaluations)")
        todo += [p for p in plan if p.key in to_confirm]
        if any(p.kind == "upsample" for p in todo) and upsample_function() is None:
            say(f"WARNING: {UPSAMPLE_MISSING}; the upsample runs will fail")
        for line in llm_lines:
            say(line)
        state = _read_state(out)
        state.setdefault("runs", {})
        outcomes: dict[str, TaskOutcome] = {}
        utilisation = None
        if todo:
            opts = dict(executor_options or {})
            if executor == "ray":
                opts.setdefault("ray_log", out / "ray.log")  # Ray's own messages, beside the experiment's files
                if ray_address is not None:
                    opts["address"] = ray_address
            shared = SharedExecutor.create(executor, workers=workers, timeout_s=timeout_s,
                                           cores_per_eval=spec.cores_per_eval, **opts)
            parallel = parallel_runs or default_parallel_runs(shared.slots, spec.pop_size)
            say(f"{shared.slots} {executor} workers, up to {parallel} runs in flight")
            remaining_evals = sum(p.remaining + p.confirm_todo for p in todo)
            done_count = [0]
            started = time.perf_counter()

            def make_fn(p: PlannedRun) -> Callable[[Executor], Any]:
                if p.kind == "upsample":
                    assert p.source_key is not None
                    src = by_key[p.source_key].path
                    return lambda ex: _run_upsample(p, src, ex, cache)
                if p.key in to_confirm:
                    assert spec.confirm is not None
                    confirm = spec.confirm
                    return lambda ex: _confirm(p, ex, cache, confirm)
                return lambda ex: _run_search(p, ex, cache, spec.confirm)

            tasks = []
            for p in todo:
                deps = ()
                if p.source_key and p.source_key in by_key and by_key[p.source_key].state != "done":
                    deps = (p.source_key,)
                tasks.append(RunTask(p.key, make_fn(p), deps))

            def on_event(event: str, key: str, oc: TaskOutcome | None) -> None:
                if event == "heartbeat":
                    u = shared.utilisation()
                    rate = u["jobs"] / max(1e-9, time.perf_counter() - started)
                    left = max(0.0, remaining_evals - u["jobs"])
                    eta = format_duration(left / rate) if rate > 0 else "?"
                    say(f"  ... {int(u['jobs'])}/{remaining_evals} evaluations this session, "
                        f"workers {100 * u['eval_fraction']:.0f}% busy evaluating, ETA ≈ {eta}")
                    return
                p = by_key[key]
                if event == "start":
                    what = "confirm" if key in to_confirm else "start" if p.state != "resume" else (
                        f"resume {p.evaluations}/{p.budget}" if p.budget else "resume")
                    say(f"[{done_count[0]:>3d}/{len(todo)}] {what:>14s} {key}")
                    return
                done_count[0] += 1
                assert oc is not None
                state["runs"][key] = {"status": oc.status, "error": oc.error, "wall_s": round(oc.wall_s, 3),
                                      "time": time.time()}
                if event == "done":
                    v = oc.value
                    detail = v.summary() if hasattr(v, "summary") else "done"
                    say(f"[{done_count[0]:>3d}/{len(todo)}] {'done':>14s} {key}: {detail}")
                else:
                    say(f"[{done_count[0]:>3d}/{len(todo)}] {event:>14s} {key}: {oc.error}")
                _write_json(out / "state.json", state)

            try:
                with shared:
                    outcomes = run_tasks(tasks, shared, parallel, on_event, heartbeat_s)
                    utilisation = shared.utilisation()
            finally:
                _write_json(out / "state.json", state)
                with contextlib.suppress(Exception):
                    write_summary(spec, plan_experiment(spec, out), out)
        plan_after = plan_experiment(spec, out)
        table, written = write_summary(spec, plan_after, out)
    return ExperimentOutcome(out, plan, plan_after, outcomes, table, written, utilisation, time.perf_counter() - t0)
