"""``autorobotist experiment CONFIG.yaml``: run a grid of runs and write the paper's tables."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from autorobotist.cli.commands_eval import add_cache_args, open_cache
from autorobotist.cli.common import CLIError, command, seconds

if TYPE_CHECKING:  # pragma: no cover
    from autorobotist.experiment.plan import PlannedRun
    from autorobotist.experiment.spec import ExperimentSpec

#: Above this many estimated core-hours still to do, an experiment starts only with --yes.
CONFIRM_CORE_HOURS = 100.0


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", metavar="CONFIG.yaml",
                   help="experiment file, or the name of a shipped config (paper-table1, quick-table1, ...)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the grid, the number of evaluations and the estimated core-hours; run nothing")
    p.add_argument("--yes", action="store_true",
                   help=f"start even when the estimate is over {CONFIRM_CORE_HOURS:g} core-hours still to do")
    p.add_argument("--tables-only", action="store_true", help="rewrite the tables from the runs on disk; run nothing")
    p.add_argument("--power", action="store_true",
                   help="for every method comparison of the table: the difference of the mean maximal fitness "
                        "(and of the confirmed fitness, where runs were confirmed) over the finished run seeds with "
                        "its bootstrap interval, and the run seeds per method needed to detect --delta "
                        "(docs/noise.md); reads the runs on disk, runs nothing")
    p.add_argument("--delta", type=_delta, default=None, metavar="D",
                   help="with --power: the difference to detect, in fitness units (default: each comparison's "
                        "observed difference)")
    p.add_argument("--out", default=None, metavar="experiments/NAME", help="experiment folder "
                   "(default experiments/<name>)")
    p.add_argument("--executor", choices=("pool", "ray", "inline"), default="pool",
                   help="pool: local worker processes (default); ray: Ray tasks (local runtime or a cluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="evaluation workers (default: all cores, or the Ray cluster's CPUs)")
    p.add_argument("--cores-per-eval", type=int, default=None, metavar="N",
                   help="cores one evaluation may use (PPO steps its 4 training envs on them; same fitness); "
                        "default: the config's cores_per_eval (1)")
    p.add_argument("--ray-address", default=None, metavar="auto|ADDR",
                   help="join a Ray cluster (auto, or host:port / ray://host:10001); default: a local runtime")
    p.add_argument("--ray-runtime-env", default=None, metavar="JSON",
                   help='with --executor ray: Ray runtime_env for the evaluation workers, e.g. '
                        '\'{"env_vars": {"AUTOROBOTIST_SIMULATOR": "patched"}}\' (docs/cluster.md)')
    p.add_argument("--parallel-runs", type=int, default=None, metavar="K",
                   help="runs in flight at once (default: enough to keep the workers busy)")
    p.add_argument("--timeout", type=seconds, default=None, help="per-evaluation timeout in seconds")
    p.add_argument("--heartbeat", type=float, default=60.0, metavar="S",
                   help="seconds between progress lines (0: none)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--on-llm-failure", choices=("degrade", "stop"), default=None,
                   help="when an auto run's LLM backend becomes unavailable: degrade to GA mutations (marked in "
                        "the tables) or stop the run (rerun the command to resume it); default: the config's")
    p.add_argument("--keep-policies", default=None, metavar="none|all|top-K",
                   help="keep each run's trained PPO controllers (runs' policies/ folders), as run --keep-policies; "
                        "default: the config's keep_policies")
    p.add_argument("--llm-latency", type=_latency, default=None, metavar="S",
                   help="with --dry-run: seconds one call to a language model takes, for the critical path "
                        "(default 30; 0 leaves LLM time out)")
    add_cache_args(p)
    from autorobotist.cli.commands_run import _add_llm_args

    _add_llm_args(p)


def _runtime_env_option(args: argparse.Namespace) -> dict[str, object] | None:
    """``--ray-runtime-env JSON`` as the ray executor's ``runtime_env`` option (a JSON object)."""
    if args.ray_runtime_env is None:
        return None
    if args.executor != "ray":
        raise CLIError("--ray-runtime-env needs --executor ray")
    import json

    try:
        env = json.loads(args.ray_runtime_env)
    except json.JSONDecodeError as exc:
        raise CLIError(f"--ray-runtime-env must be a JSON object: {exc}") from None
    if not isinstance(env, dict):
        raise CLIError(f"--ray-runtime-env must be a JSON object, got {type(env).__name__}")
    secret = secret_like_vars(env)
    if secret:
        import sys

        print(f"WARNING: --ray-runtime-env passes {', '.join(secret)}: a runtime_env is stored in Ray's job and "
              "task metadata, where `ray job list` and the dashboard show it in clear; the LLM key is needed only "
              "in the driver's environment (docs/cluster.md)", file=sys.stderr)
    return {"runtime_env": env}


_SECRET_NAME = ("KEY", "TOKEN", "SECRET", "PASSWORD", "PASSWD", "CREDENTIAL")


def secret_like_vars(runtime_env: dict) -> list[str]:
    """The names of ``runtime_env["env_vars"]`` that look like secrets (``OPENAI_API_KEY``, ``*_TOKEN``, …)."""
    env_vars = runtime_env.get("env_vars")
    if not isinstance(env_vars, dict):
        return []
    return sorted(str(k) for k in env_vars if any(w in str(k).upper() for w in _SECRET_NAME))


def _delta(text: str) -> float:
    """argparse type of ``--delta``: a finite non-zero number."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (fitness units), got {text!r}") from None
    if not math.isfinite(value) or value == 0:
        raise argparse.ArgumentTypeError(f"must be a finite non-zero difference, got {text!r}")
    return value


POWER_SEED = 0
"""Seed of the ``--power`` bootstrap (the same runs give the same intervals)."""


def _comparisons(spec: ExperimentSpec, sizes: list[int]) -> list[tuple[str, int, str, str, str]]:
    """``(task, size, label, variant A, variant B)`` for every difference A − B the spec's table shows:
    ``table1`` Auto-Robotist − GA (and its ``plus`` variant − Auto-Robotist), ``table2`` w/ ref − GA,
    w/o ref − GA and the two upsampled columns, ``variants`` each variant − the reference."""
    cols, names = spec.table.columns, {v.name for v in spec.variants}
    label = {v.name: v.label or v.name for v in spec.variants}
    pairs: list[tuple[str, int, str, str, str]] = []

    def add(task: str, size: int, text: str, a: str, b: str) -> None:
        if a in names and b in names and a != b:
            pairs.append((task, size, text, a, b))

    for task in spec.tasks:
        if spec.table.kind == "table1":
            for size in sizes:
                add(task, size, "Auto-Robotist − GA", cols.get("auto", ""), cols.get("ga", ""))
                plus = cols.get("plus") or ""
                add(task, size, f"{label.get(plus, plus)} − Auto-Robotist", plus, cols.get("auto", ""))
        elif spec.table.kind == "table2":
            for role, text in (("ref", "Auto-Robotist w/ ref − GA"), ("noref", "Auto-Robotist w/o ref − GA")):
                add(task, 10, text, cols.get(role, ""), cols.get("ga", ""))
            add(task, 10, "Upsampling Auto-Robotist − Upsampling GA", cols.get("up_auto", ""), cols.get("up_ga", ""))
        elif spec.table.kind == "variants":
            ref = cols.get("reference") or ""
            for v in spec.variants:
                for size in spec.variant_sizes(v):
                    add(task, size, f"{label[v.name]} − {label.get(ref, ref)}", v.name, ref)
    return pairs


MAXIMAL, CONFIRMED = "maximal fitness f(B)", "confirmed fitness"
"""The per-run statistics ``--power`` compares."""
Cell = tuple[str, int, str, int]
"""(task, size, variant, seed) of one run of the grid."""


def _per_run_values(plan: list[PlannedRun]) -> dict[str, dict[Cell, float]]:
    """Per statistic, the value of every finished run that has it: ``maximal fitness f(B)`` (its best
    single-seed evaluation, :func:`~autorobotist.experiment.results.collect_results`) and ``confirmed
    fitness`` (the mean of its reported best body over the fresh seeds of ``autorobotist confirm``,
    :func:`~autorobotist.run.summary.read_summary`; runs never confirmed have none)."""
    import math

    from autorobotist.experiment import collect_results
    from autorobotist.run.summary import read_summary
    from autorobotist.store.run import StoreError

    best: dict[Cell, float] = {}
    confirmed: dict[Cell, float] = {}
    for key, r in collect_results(plan).items():
        if r.complete and math.isfinite(r.best):
            best[key] = r.best
    for p in plan:
        key = (p.task, p.size, p.variant.name, p.seed)
        if key not in best:
            continue
        try:
            c = read_summary(p.path).confirmed
        except (StoreError, OSError):
            continue
        if c is not None and c.best is not None and math.isfinite(c.best.mean):
            confirmed[key] = c.best.mean
    return {MAXIMAL: best, CONFIRMED: confirmed}


def power_report(spec: ExperimentSpec, plan: list[PlannedRun], delta: float | None = None) -> str:
    """The ``--power`` text: per statistic (maximal fitness f(B); confirmed fitness where runs were
    confirmed) and per comparison of the spec's table, the difference of the mean over finished run seeds,
    its percentile-bootstrap interval and the seeds per method that ``delta`` (default: the observed
    difference) needs; one line saying so where a method has fewer than 2 seeds with the statistic."""
    import numpy as np

    from autorobotist.experiment.power import ALPHA, N_BOOT, POWER, bootstrap_diff, seeds_needed
    from autorobotist.tasks.registry import TASKS

    target = "the observed difference" if delta is None else f"Δ = {delta:g}"
    lines = [f"Power over run seeds ({spec.name}): the difference of a per-run statistic's mean over finished runs, "
             f"its 95% percentile-bootstrap interval ({N_BOOT:,} resamples, seed {POWER_SEED}, each method's runs "
             f"resampled independently), and the run seeds per method needed to detect {target} at alpha "
             f"{ALPHA:g} with power {POWER:g} (two-sample normal approximation with the run-seed SDs measured "
             "here). Below about 10 seeds per method the interval covers clearly less than 95% and the SDs are "
             "rough (docs/noise.md)."]
    values = _per_run_values(plan)
    sizes = sorted({p.size for p in plan}) or spec.sizes
    pairs = _comparisons(spec, sizes)
    if not pairs:
        return "\n".join([*lines, f"no method comparisons in this experiment's table ({spec.table.kind})"])
    rng = np.random.default_rng(POWER_SEED)
    for stat, per_run in values.items():
        lines += ["", f"{stat}:"]
        if not per_run and stat == CONFIRMED:
            lines.append("  no run has it (`autorobotist confirm RUN` confirms a finished run)")
            continue
        for task, size, text, va, vb in pairs:
            where = f"  {TASKS[task].family if task in TASKS else task} {size}×{size}, {text}"
            a = [per_run[(task, size, va, s)] for s in spec.seeds if (task, size, va, s) in per_run]
            b = [per_run[(task, size, vb, s)] for s in spec.seeds if (task, size, vb, s) in per_run]
            if min(len(a), len(b)) < 2:
                lines.append(f"{where}: fewer than 2 run seeds per method ({len(a)} and {len(b)}): no interval "
                             "or seed count")
                continue
            iv = bootstrap_diff(a, b, rng)
            d = iv.estimate if delta is None else delta
            need = (f"{seeds_needed(d, iv.sd_a, iv.sd_b)} seeds per method to detect {d:+.2f}" if d != 0
                    else "no difference observed (pass --delta)")
            lines.append(f"{where}: {iv.estimate:+.2f} [{iv.low:+.2f}, {iv.high:+.2f}] over {iv.n_a} and {iv.n_b} "
                         f"seeds (run-seed SD {iv.sd_a:.2f} and {iv.sd_b:.2f}); {need}")
    return "\n".join(lines)


def _latency(text: str) -> float:
    """argparse type of ``--llm-latency``: a finite number of seconds >= 0."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0, got {text!r}")
    return value


@command("experiment", "Run a grid of runs (tasks × sizes × variants × seeds) and write the paper's tables.",
         _configure)
def cmd_experiment(args: argparse.Namespace) -> int:
    from autorobotist.experiment import (
        ExperimentSpec,
        describe_plan,
        find_config,
        plan_experiment,
        run_experiment,
        write_summary,
    )
    from autorobotist.experiment.plan import default_out

    for name in ("workers", "parallel_runs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise CLIError(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.ray_address and args.executor != "ray":
        raise CLIError("--ray-address needs --executor ray")
    executor_options = _runtime_env_option(args)
    spec = ExperimentSpec.load(find_config(args.config))
    if args.on_llm_failure:
        spec.on_llm_failure = args.on_llm_failure
    from autorobotist.cli.commands_run import _llm_options

    endpoint = _llm_options(args)
    if endpoint:  # this command's endpoint settings, over each agent variant's own
        for v in spec.variants:
            if v.method == "auto":
                v.options["llm_options"] = {**(v.options.get("llm_options") or {}), **endpoint}
    if args.keep_policies is not None:
        from autorobotist.run.observers import normalise_keep_policies

        try:
            spec.keep_policies = normalise_keep_policies(args.keep_policies)
        except ValueError as exc:
            raise CLIError(str(exc)) from exc
    if args.cores_per_eval is not None:  # an execution setting: it overrides the config's for this command
        from autorobotist.evaluation.engine import check_cores

        try:
            spec.cores_per_eval = check_cores(args.cores_per_eval)
        except ValueError as exc:
            raise CLIError(f"--cores-per-eval: {exc}") from None
    out = default_out(spec) if args.out is None else Path(args.out)
    if args.delta is not None and not args.power:
        raise CLIError("--delta needs --power")
    if args.power:
        if args.dry_run or args.tables_only:
            raise CLIError("--power reads the runs on disk: it does not combine with --dry-run or --tables-only")
        print(power_report(spec, plan_experiment(spec, out), args.delta))
        return 0
    if args.dry_run:
        print(describe_plan(spec, plan_experiment(spec, out), out, args.workers, args.executor, args.llm_latency))
        return 0
    if args.tables_only:
        table, written = write_summary(spec, plan_experiment(spec, out), out)
        if table is not None:
            print(table.markdown())
        print("wrote " + ", ".join(str(p) for p in written))
        return 0
    if not args.yes:
        from autorobotist.experiment.plan import estimate

        todo_h = estimate(spec, plan_experiment(spec, out)).core_s_todo / 3600
        if todo_h > CONFIRM_CORE_HOURS:
            raise CLIError(f"{spec.name} is estimated at {todo_h:,.0f} core-hours still to do (over "
                           f"{CONFIRM_CORE_HOURS:g}): see `--dry-run` for the breakdown, and pass --yes to start it")
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    outcome = run_experiment(spec, out, executor=args.executor, workers=args.workers, ray_address=args.ray_address,
                             parallel_runs=args.parallel_runs, timeout_s=args.timeout, cache=open_cache(args),
                             log=log, heartbeat_s=args.heartbeat or None, executor_options=executor_options)
    if outcome.table is not None:
        print(outcome.table.markdown())
    if outcome.utilisation:
        u = outcome.utilisation
        peak = int(u.get("peak_slots", u["slots"]))
        average = f" (on average {u['slots']:.1f})" if abs(u["slots"] - peak) >= 0.05 else ""
        print(f"{int(u['jobs'])} evaluations on {peak} workers{average} in {u['wall_s']:.1f} s, "
              f"workers {100 * u['eval_fraction']:.0f}% busy evaluating")
    print("wrote " + ", ".join(str(p) for p in outcome.written))
    bad = {k: o for k, o in outcome.outcomes.items() if o.status != "done"}
    for key, o in bad.items():
        print(f"{o.status}: {key}: {o.error}", file=sys.stderr)
    if not outcome.ok:
        left = sum(p.state != "done" for p in outcome.final)
        unconfirmed = sum(p.state == "done" and p.confirm_todo > 0 for p in outcome.final)
        if left:
            print(f"{left} run(s) not finished; run the same command again to resume them", file=sys.stderr)
        if unconfirmed:
            print(f"{unconfirmed} finished run(s) miss confirm evaluations; run the same command again to retry "
                  "them", file=sys.stderr)
        return 1
    return 0
