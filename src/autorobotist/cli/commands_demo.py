"""``autorobotist demo``: the main job on embedded defaults (what `make demo` runs).

1. evaluates the sample bodies on two tasks (fitness per body, with a progress bar);
2. runs a short GA search and a short Auto-Robotist search on the same task, budget and protocol; the
   agent uses the offline heuristic backend unless ``--llm`` names one, whatever OPENAI_API_KEY or
   OPENAI_BASE_URL say (a demo never spends money by surprise);
3. prints the compare table and writes the best-fitness curves (and, when available, the report).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from autorobotist.cli.common import command

DEMO_TASK = "Walker-v0"
DEMO_BUDGET = 40
# a lighter open-loop search than the default, so the demo takes a few minutes on 2 cores
DEMO_PROTOCOL_PARAMS = {"frequencies": [5.0], "n_random": 2, "cem_iterations": 0, "n_final": 2}


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo-out", help="folder for the demo's runs and pictures")
    p.add_argument("--budget", type=int, default=DEMO_BUDGET,
                   help=f"evaluations of each of the two searches (default {DEMO_BUDGET})")
    p.add_argument("--workers", type=int, default=None, help="evaluation worker processes (default: all cores)")
    p.add_argument("--fresh", action="store_true", help="delete an earlier demo folder first")
    p.add_argument("--llm", default="offline", metavar="SPEC",
                   help="the agent's LLM backend, as run --llm (default: offline, even when OPENAI_API_KEY or "
                        "OPENAI_BASE_URL is set; --llm openai uses the model the endpoint serves)")


def evaluate_samples(workers: int | None) -> None:
    from tqdm import tqdm

    from autorobotist.design.samples import SAMPLES, sample
    from autorobotist.evaluation import EvalCache, EvalJob, PoolExecutor, default_cache_path, evaluate_iter
    from autorobotist.evaluation.protocols import make_protocol

    proto = make_protocol("open-loop", DEMO_PROTOCOL_PARAMS)
    jobs = [EvalJob(sample(name), task, 5, proto.name, proto.params(), 0, tag=name)
            for task in ("Walker-v0", "Pusher-v0") for name in SAMPLES]
    results = {}
    with PoolExecutor(workers) as pool:
        for i, r in tqdm(evaluate_iter(jobs, pool, EvalCache(default_cache_path())), total=len(jobs),
                         desc="sample bodies", unit="eval"):
            results[i] = r
    print(f"\n{'body':10s} {'task':12s} {'fitness':>9s}")
    for i, job in enumerate(jobs):
        r = results[i]
        fit = f"{r.fitness:9.3f}" if r.ok else f"failed: {r.error}"
        print(f"{job.tag:10s} {job.task:12s} {fit}{' (cached)' if r.cached else ''}")


@command("demo", "Run the demo: sample bodies, then a short GA vs Auto-Robotist search with its curves.",
         _configure)
def cmd_demo(args: argparse.Namespace) -> int:
    from autorobotist.cli.commands_run import compare_runs
    from autorobotist.evaluation import EvalCache, default_cache_path, make_executor
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.report.metrics import best_so_far
    from autorobotist.report.plots import plot_curves
    from autorobotist.run.config import RunConfig
    from autorobotist.run.runner import resume_run, start_run
    from autorobotist.store import RunStore

    out = Path(args.out)
    if args.fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    print("== 1. sample bodies (open-loop protocol)")
    evaluate_samples(args.workers)

    proto = make_protocol("open-loop", DEMO_PROTOCOL_PARAMS)
    methods = ["ga", "auto"]
    cache = EvalCache(default_cache_path())
    paths = {}
    for method in methods:
        path = out / f"{DEMO_TASK.lower()}-{method}"
        paths[method] = path
        options = {"llm": args.llm} if method == "auto" else {}
        cfg = RunConfig(DEMO_TASK, 5, method, args.budget, proto.name, proto.params(), 0, options=options)
        print(f"\n== 2. {method} search on {DEMO_TASK} 5x5, budget {args.budget}, light open-loop protocol "
              "(no learning: not the paper's PPO fitness)")
        with make_executor("pool", workers=args.workers) as ex:
            if (path / "run.sqlite").exists():
                outcome = resume_run(path, executor=ex, cache=cache, announce=True)
            else:
                outcome = start_run(cfg, path, executor=ex, cache=cache, announce=True)
        print(outcome.summary())

    from autorobotist.llm.describe import agent_setup
    from autorobotist.report.plots import run_label

    curves = {}
    for method, path in paths.items():
        with RunStore.open(path) as s:
            llm = agent_setup(s.config.get("options") or {}, s.meta("llm_label")).text() if method == "auto" else ""
            curves[run_label(method, method, llm) if llm else method] = best_so_far(s.fitness_curve_input())
    png = plot_curves(curves, out / "curve.png", title=f"{DEMO_TASK} 5x5 (open-loop)")
    print(f"\ncurve: {png}")
    if "auto" in paths:
        c = compare_runs(paths["auto"], paths["ga"]).to_dict()
        print("\n== 3. Auto-Robotist vs GA (light open-loop fitness)")
        def f(x, spec=".3f"):
            return "n/a" if x is None else format(x, spec)

        print(f"maximal fitness  auto {f(c['max_fitness_a'])}   ga {f(c['max_fitness_b'])}")
        print(f"delta {f(c['delta'], '+.3f')}   S {f(c['S'], '.2f')}   L {f(c['L'], '.2f')}")
        for note in c.get("notes") or []:
            print(f"note: {note}")
    try:
        from autorobotist.report.html import write_report
    except ImportError:
        return 0
    index = write_report([p for p in paths.values()], out / "report")
    print(f"\nreport: {index}")
    return 0
