"""Experiments and distribution: worker utilisation of an experiment, and Ray's overhead per evaluation.

Usage::

    .venv/bin/python bench/bench_experiment.py [--workers W] [--runs R] [--budget B] [--delay S]
                                               [--skip-ray] [--no-write]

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

The run appends its rows (``bench/_results.make_row``: ``experiment-utilisation`` per scenario,
``ray-overhead`` per path) to ``bench/data/experiment.jsonl`` (``--no-write``: printed only);
:func:`report` renders the section "Experiments and distribution" of bench/RESULTS.md from the newest
run's rows (and its ``experiment-end-to-end`` rows: whole experiments timed by hand).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
from _results import append_rows, load_average, make_row, newest_run_of, read_jsonl, rows_table, run_stamp

SECTION = "## Experiments and distribution (bench/bench_experiment.py)"
DATA = Path(__file__).resolve().parent / "data" / "experiment.jsonl"
OVERHEAD_PATHS = {("inline", 1): "in-process (`InlineExecutor`)", ("pool", 1): "one-process pool, one at a time",
                  ("ray", 1): "Ray task, one at a time (round trip)"}
"""(path, evaluations in flight) of a ``ray-overhead`` row: its label (more in flight: Ray throughput)."""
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


def render(rows: list[dict]) -> str:
    """The section's text from one run's rows."""
    util = [r for r in rows if r["what"] == "experiment-utilisation"]
    ovh = [r for r in rows if r["what"] == "ray-overhead"]
    whole = [r for r in rows if r["what"] == "experiment-end-to-end"]
    out = []
    if util:
        budget = util[0]["params"]["budget"]
        out += ["Experiment: R runs (GA and Auto-Robotist with the offline backend on Walker and Carrier, seeds 0.., "
                f"5×5, budget {budget} each, population 25) through `run_experiment` on W workers, no evaluation "
                "cache; W = the machine's cores, and more sleeping workers than cores for the debug protocol (it only "
                "sleeps, so they still measure scheduling). Utilisation = time inside evaluations (sum of `wall_s`) "
                "/ (W × wall from the first job to the last result, after the workers' warm-up); in brackets over "
                "the whole call including worker start-up, planning and table writing (the Ray runtime is started "
                "once per process, outside). Dispatch = time a worker slot spent per evaluation outside the "
                f"evaluation itself. Light `open-loop` = `{LIGHT_OPEN_LOOP}` (real simulation, cost varies by body). "
                "With one run at a time the workers idle at every generation boundary; the default number of runs "
                "in flight is `max(2, ceil(4·W/25) + 1)`.", "",
                rows_table(util, [
                    ("executor", lambda r: r["params"]["executor"]), ("workers", lambda r: str(r["params"]["workers"])),
                    ("protocol", lambda r: r["params"]["protocol"]), ("runs", lambda r: str(r["params"]["runs"])),
                    ("runs in flight", lambda r: str(r["params"]["runs_in_flight"])),
                    ("evaluations", lambda r: str(int(r["figures"]["evaluations"]))),
                    ("wall s", lambda r: f"{r['figures']['wall_s']:.1f}"),
                    ("ms per evaluation", lambda r: f"{r['figures']['eval_ms']:.0f}"),
                    ("utilisation", lambda r: f"{100 * r['figures']['util']:.1f}% "
                                              f"({100 * r['figures']['util_total']:.1f}%)"),
                    ("dispatch ms/eval", lambda r: f"{r['figures']['dispatch_ms']:.1f}")])]
    inline = next((r["figures"]["wall_ms"] for r in ovh if r["params"]["path"] == "inline"), None)
    if ovh:
        n = ovh[0]["params"]["evaluations"]

        def path(r: dict) -> str:
            p = r["params"]
            return OVERHEAD_PATHS.get((p["path"], p["in_flight"]),
                                      f"Ray tasks, {p['in_flight']} in flight (throughput)")

        out += ["", f"Ray overhead per evaluation ({n} instant `debug` evaluations, after a warm-up):", "",
                rows_table(ovh, [
                    ("path", path), ("wall per evaluation", lambda r: f"{r['figures']['wall_ms']:.2f} ms"),
                    ("overhead vs in-process", lambda r: "—" if r["params"]["path"] == "inline" or inline is None
                     else f"{r['figures']['wall_ms'] - inline:.2f} ms")])]
    if whole:
        out += ["", "Whole experiments (`autorobotist experiment NAME`), timed by hand:", "",
                rows_table(whole, [
                    ("config", lambda r: f"`{r['params']['config']}`"),
                    ("runs, evaluations", lambda r: f"{r['params']['runs']}, {r['params']['evaluations']:,} "
                                                    f"{r['params']['protocol']}"),
                    ("executor", lambda r: f"{r['params']['executor']}, {r['params']['workers']} workers"),
                    ("wall", lambda r: f"{r['figures']['wall_s'] // 60:.0f} min {r['figures']['wall_s'] % 60:.0f} s"),
                    ("CPU", lambda r: f"{r['figures']['cpu_s']:,.0f} s = {r['figures']['core_hours']:.2f} core-hours"),
                    ("cores used", lambda r: f"{r['figures']['cores_used']:.2f}"),
                    ("`--dry-run` estimate", lambda r: f"{r['figures']['dry_run_core_hours']:.2f} core-hours"),
                    ("note", lambda r: r.get("note", ""))])]
    return "\n".join(out).lstrip("\n")


def report() -> str:
    """The body of the section "Experiments and distribution" of bench/RESULTS.md: the newest run's rows, and
    every ``experiment-end-to-end`` row of the file."""
    rows, line = newest_run_of(DATA)
    whole = [r for r in read_jsonl(DATA) if r["what"] == "experiment-end-to-end" and r not in rows]
    return f"{line}\n\n{render(rows + whole)}" if rows else line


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
    parser.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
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
    common = {"run": run_stamp(), "load": load0, "load_end": load_average()}
    out = [make_row("experiment-utilisation", {"executor": ex, "workers": workers, "protocol": label,
                                               "runs_in_flight": inflight, "runs": int(r["runs"]),
                                               "budget": args.budget},
                    {"evaluations": r["jobs"], "wall_s": r["wall_s"], "total_s": r["total_s"], "eval_ms": r["eval_ms"],
                     "util": r["eval_util"], "util_total": r["eval_util_total"], "slot_util": r["slot_util"],
                     "dispatch_ms": r["dispatch_ms"]}, **common)
           for ex, workers, label, inflight, r in rows]
    if ovh:
        for (path, in_flight), key in ((("inline", 1), "inline_ms"), (("pool", 1), "pool_ms"), (("ray", 1), "ray_ms"),
                                       (("ray", w), "ray_parallel_ms")):
            out.append(make_row("ray-overhead", {"path": path, "in_flight": in_flight, "evaluations": args.overhead_n},
                                {"wall_ms": ovh[key]}, **common))
    print(render(out))
    if not args.no_write:
        append_rows(DATA, out)
        print(f"appended {len(out)} rows to {DATA}; python bench/run.py report rewrites the page")
    return 0


if __name__ == "__main__":
    sys.exit(main())
