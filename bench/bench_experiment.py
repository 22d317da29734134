"""Experiments and distribution: worker utilisation of an experiment, and Ray's overhead per evaluation.

Usage::

    .venv/bin/python bench/bench_experiment.py [--workers W] [--runs R] [--budget B] [--delay S]
                                               [--skip-ray] [--results bench/RESULTS.md]

1. **Utilisation.**  A small experiment of ``R`` runs (GA and Auto-Robotist with the offline backend,
   on Walker and Carrier, seeds as needed; more runs than workers) goes through
   :func:`autorobotist.experiment.run_experiment` on ``W`` workers, without the evaluation cache, for
   each executor (local pool; local Ray runtime) and each protocol: ``debug`` with ``delay_s`` (a
   fixed cost per body; it sleeps, so it measures scheduling only) and a light ``open-loop`` (real
   simulation, ~0.3-0.6 s per body, cost varies per body).  Utilisation = time spent inside
   evaluations (sum of the results' ``wall_s``) / (W × wall), with wall measured from the first job to
   the last result (and, in brackets, over the whole call including worker start-up).  A run at a time
   (``parallel_runs=1``) is the baseline that shows the generation-boundary idling.
2. **Ray overhead per evaluation.**  ``N`` instant ``debug`` evaluations one after another (one in
   flight) in-process, on a one-process pool, and as Ray tasks; overhead = wall per evaluation minus
   the in-process wall per evaluation.  Also throughput with ``W`` tasks in flight.

``--results`` writes the section (date, machine, numbers) into that file under
``## Experiments and distribution (bench/bench_experiment.py)``, replacing only that section
(``bench/_results.py``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from _results import cpu_model, load_average

SECTION = "## Experiments and distribution (bench/bench_experiment.py)"
LIGHT_OPEN_LOOP = {"n_structured": 2, "n_random": 0, "cem_iterations": 0, "screen_steps": None,
                   "episode_steps": 80, "frequencies": [4.0]}


def experiment_spec(protocol: str, params: dict[str, Any], runs: int, budget: int) -> Any:
    from autorobotist.experiment import ExperimentSpec

    tasks = ["Walker-v0", "Carrier-v0"]
    seeds = max(1, -(-runs // (2 * len(tasks))))
    return ExperimentSpec.from_dict({
        "name": "bench", "protocol": protocol, "params": params, "seeds": seeds, "budgets": budget,
        "tasks": tasks, "sizes": [5],
        "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
        "table": "table1",
    })


def utilisation(executor: str, protocol: str, params: dict[str, Any], workers: int, runs: int, budget: int,
                parallel_runs: int | None) -> dict[str, float]:
    """One experiment; returns evaluations, busy fractions and overhead per evaluation."""
    from autorobotist.experiment import run_experiment
    from autorobotist.experiment.plan import plan_experiment

    spec = experiment_spec(protocol, params, runs, budget)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench"
        n_runs = len(plan_experiment(spec, out))
        t0 = time.perf_counter()
        res = run_experiment(spec, out, executor=executor, workers=workers, parallel_runs=parallel_runs,
                             cache=None, log=None, heartbeat_s=None)
        total = time.perf_counter() - t0
    if not res.ok or res.utilisation is None:
        raise RuntimeError(f"the benchmark experiment did not finish: {res.outcomes}")
    u = res.utilisation
    eval_s = u["eval_fraction"] * u["slots"] * u["wall_s"]
    busy_s = u["busy_fraction"] * u["slots"] * u["wall_s"]
    return {"runs": n_runs, "jobs": u["jobs"], "wall_s": u["wall_s"], "total_s": total,
            "eval_util": u["eval_fraction"], "eval_util_total": eval_s / (workers * total),
            "slot_util": u["busy_fraction"], "dispatch_ms": 1e3 * (busy_s - eval_s) / max(1.0, u["jobs"]),
            "eval_ms": 1e3 * eval_s / max(1.0, u["jobs"])}


def overhead(workers: int, n: int) -> dict[str, float]:
    """Wall per instant evaluation: in-process, one-process pool, Ray (1 in flight), Ray (W in flight)."""
    import numpy as np

    from autorobotist.design import sample_body
    from autorobotist.evaluation import EvalJob, InlineExecutor, PoolExecutor
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.evaluation.ray_executor import RayExecutor

    rng = np.random.default_rng(0)
    params = make_protocol("debug", {}).params()
    jobs = [EvalJob(sample_body(5, rng), "Walker-v0", 5, "debug", params, 0) for _ in range(n)]

    def per_eval(ex: Any, sequential: bool) -> float:
        list(ex.run(jobs[:4]))  # warm-up: worker start and imports are not per-evaluation costs
        t0 = time.perf_counter()
        if sequential:
            for j in jobs:
                list(ex.run([j]))
        else:
            list(ex.run(jobs))
        return (time.perf_counter() - t0) / n

    out = {"inline_ms": 1e3 * per_eval(InlineExecutor(), True)}
    with PoolExecutor(1) as pool:
        out["pool_ms"] = 1e3 * per_eval(pool, True)
    ray_ex = RayExecutor(workers=workers)
    try:
        one = RayExecutor(workers=1)
        out["ray_ms"] = 1e3 * per_eval(one, True)
        out["ray_parallel_ms"] = 1e3 * per_eval(ray_ex, False)
    finally:
        ray_ex.close()
    return out


def section(rows: list[tuple[str, int, str, int, dict[str, float]]], ovh: dict[str, float] | None,
            args: argparse.Namespace, load: tuple[float, float]) -> str:
    lines = [
        f"- Date: {datetime.now().astimezone().strftime('%a %b %d %H:%M:%S %Z %Y')}",
        f"- Machine: {os.cpu_count()} CPUs (`nproc`), {cpu_model()}; Python {platform.python_version()}; "
        f"1-min load average {load[0]:.2f} at start, {load[1]:.2f} at end (above {args.workers} means other "
        "processes competed for the cores)",
        f"- Command: `.venv/bin/python bench/bench_experiment.py --workers {args.workers} --runs {args.runs} "
        f"--budget {args.budget} --delay {args.delay:g} --wide {args.wide}`",
        f"- Experiment: R runs (GA and Auto-Robotist with the offline backend on Walker and Carrier, "
        f"seeds 0.., 5×5, budget {args.budget} each, population 25) through `run_experiment` on W workers, "
        f"no evaluation cache; R = {args.runs} on W = {args.workers} workers (the machine's cores), and "
        f"R = {2 * args.wide} on W = {args.wide} sleeping workers for the debug protocol (it only sleeps, "
        "so more workers than cores still measure scheduling). Utilisation = time inside evaluations "
        "(sum of `wall_s`) / (W × wall from the first job to the last result, after the workers' "
        "warm-up); in brackets over the whole call including worker start-up, planning and table "
        "writing (the Ray runtime is started once per process, outside). Dispatch = time a worker slot "
        "spent per evaluation outside the evaluation itself. `debug` sleeps "
        f"`delay_s={args.delay:g}` per body; light `open-loop` = `{LIGHT_OPEN_LOOP}` (real simulation, "
        "cost varies by body).",
        "",
        "| executor | workers | protocol | runs in flight | evaluations | wall s | ms per evaluation | "
        "utilisation | dispatch ms/eval |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for executor, workers, protocol, inflight, r in rows:
        lines.append(f"| {executor} | {workers} | {protocol} | {inflight} | {int(r['jobs'])} | {r['wall_s']:.1f} | "
                     f"{r['eval_ms']:.0f} | {100 * r['eval_util']:.1f}% ({100 * r['eval_util_total']:.1f}%) | "
                     f"{r['dispatch_ms']:.1f} |")
    if ovh:
        lines += [
            "",
            f"Ray overhead per evaluation ({args.overhead_n} instant `debug` evaluations, after a warm-up):",
            "",
            "| path | wall per evaluation | overhead vs in-process |",
            "|---|---:|---:|",
            f"| in-process (`InlineExecutor`) | {ovh['inline_ms']:.2f} ms | — |",
            f"| one-process pool, one at a time | {ovh['pool_ms']:.2f} ms | "
            f"{ovh['pool_ms'] - ovh['inline_ms']:.2f} ms |",
            f"| Ray task, one at a time (round trip) | {ovh['ray_ms']:.2f} ms | "
            f"{ovh['ray_ms'] - ovh['inline_ms']:.2f} ms |",
            f"| Ray tasks, {args.workers} in flight (throughput) | {ovh['ray_parallel_ms']:.2f} ms | "
            f"{ovh['ray_parallel_ms'] - ovh['inline_ms']:.2f} ms |",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--runs", type=int, default=4, help="runs in the experiment (default 4)")
    parser.add_argument("--budget", type=int, default=50, help="evaluations per run (default 50)")
    parser.add_argument("--delay", type=float, default=0.2, help="debug protocol delay_s (default 0.2)")
    parser.add_argument("--overhead-n", type=int, default=300, help="instant evaluations for the overhead")
    parser.add_argument("--skip-ray", action="store_true")
    parser.add_argument("--wide", type=int, default=8, metavar="W",
                        help="also run the debug experiment on W sleeping workers with 2W runs (0: skip)")
    parser.add_argument("--results", type=Path, help="write the section into this Markdown file")
    args = parser.parse_args(argv)
    load0 = load_average()
    ray_mod: Any = None
    from autorobotist.experiment.plan import default_parallel_runs

    rows = []
    debug = ("debug", {"delay_s": args.delay}, f"debug, delay {args.delay:g} s")
    light = ("open-loop", LIGHT_OPEN_LOOP, "light open-loop")
    w = args.workers
    scenarios = [("pool", w, args.runs, debug, 1), ("pool", w, args.runs, debug, None),
                 ("pool", w, args.runs, light, None)]
    if not args.skip_ray:
        scenarios += [("ray", w, args.runs, debug, None), ("ray", w, args.runs, light, None)]
    if args.wide:
        scenarios += [("pool", args.wide, 2 * args.wide, debug, 1), ("pool", args.wide, 2 * args.wide, debug, None)]
    try:
        for ex, workers, runs, (proto, params, label), pr in scenarios:
            if ex == "ray" and ray_mod is None:
                import ray as ray_mod

                os.environ.setdefault("RAY_worker_niceness", "0")  # as RayExecutor's own local runtime
                ray_mod.init(num_cpus=w, include_dashboard=False, log_to_driver=False)
            r = utilisation(ex, proto, params, workers, runs, args.budget, pr)
            inflight = pr or min(int(r["runs"]), default_parallel_runs(workers, 25))
            rows.append((ex, workers, label, inflight, r))
            print(f"{ex:5s} {workers:3d} {label:22s} {inflight} {r}", file=sys.stderr, flush=True)
        ovh = None if args.skip_ray else overhead(w, args.overhead_n)
    finally:
        if ray_mod is not None:
            ray_mod.shutdown()
    body = section(rows, ovh, args, (load0, load_average()))
    print(f"{SECTION}\n\n{body}")
    if args.results:
        from _results import write_section  # bench/_results.py, shared by the benchmarks

        write_section(args.results, SECTION, body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
