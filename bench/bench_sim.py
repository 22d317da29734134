"""Simulator speed, stock EvoGym vs the patched "fast-static" build, side by side in one run.

Usage::

    .venv/bin/python bench/bench_sim.py [--steps N] [--bodies K] [--seed S] [--tasks T ...]
                                        [--ppo-steps N] [--no-ppo] [--results bench/RESULTS.md]

Two worker processes, one per simulator build (``AUTOROBOTIST_SIMULATOR=stock`` / ``patched``), are
pinned to the same core and driven alternately by this process, one measurement at a time (which
build goes first alternates too), so both see the same machine load: each body is stepped in
chunks of 50 steps, the two builds taking turns.

- Simulation: for each size, ``K`` random feasible bodies (:func:`autorobotist.design.sample_body`,
  the same for every task) are stepped ``N`` times with seeded uniform random actions (resets
  untimed).  Rates are steps per second of process CPU time (the machine is shared: wall time
  would count waiting for the core); the table gives the median over the bodies per build and the
  median of the per-body patched/stock ratios.
- PPO (unless ``--no-ppo``): one ``ppo-short`` evaluation of the sample biped on 5×5 Walker-v0 with
  ``--ppo-steps`` training steps (``eval_interval`` = half the updates) per build: CPU ms per
  training env step, and the ``paper`` protocol's CPU minutes per 5×5 body extrapolated from it
  (512,000 training steps × that cost + 20 evaluation episodes at the measured per-episode cost).

``--results`` writes the section ``## Simulator speed (bench/bench_sim.py)`` of that file,
replacing only that section.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from datetime import datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import JsonWorker, cpu_model, load_average, serve_sim_requests

SECTION = "## Simulator speed (bench/bench_sim.py)"
BUILDS = ("stock", "patched")
PAPER_TRAIN_STEPS = 512_000
PAPER_EVALS = 20  # one deterministic episode every 50 of the 1,000 updates
CHUNK = 50  # steps per turn when the two builds alternate on one body


def _ppo_short(req: dict) -> dict:
    """A ``ppo-short`` evaluation of the sample biped (5×5 Walker, one torch thread), CPU-timed."""
    import torch

    torch.set_num_threads(1)
    from autorobotist.design.samples import sample
    from autorobotist.evaluation.protocols import make_protocol

    proto = make_protocol("ppo-short", req["params"])
    t0 = time.process_time()
    outcome = proto.evaluate(sample("biped"), "Walker-v0", 5, 0)
    return {"cpu_s": time.process_time() - t0, "env_steps": outcome.env_steps, "fitness": outcome.fitness,
            "details": {k: v for k, v in outcome.details.items() if isinstance(v, (int, float, list))}}


def _worker() -> None:
    """Serve measurement requests (JSON lines on stdin) in this process's simulator build."""
    serve_sim_requests(other=_ppo_short)


def _start_worker(build: str) -> JsonWorker:
    """One worker process per simulator build; its greeting names the build it loaded."""
    return JsonWorker(__file__, dict(os.environ, AUTOROBOTIST_SIMULATOR=build))


def _median_ratio(cell: dict[str, list[float]]) -> float:
    return statistics.median(p / s for p, s in zip(cell["patched"], cell["stock"], strict=True))


def _pair(workers: dict[str, JsonWorker], req: dict, flip: bool) -> dict[str, dict]:
    order = BUILDS[::-1] if flip else BUILDS
    return {b: workers[b].ask(req) for b in order}


def run_sim(workers, tasks, sizes, steps, n_bodies, seed) -> tuple[dict, int]:
    """rates[(task, size)][build] = per-body steps/s (CPU time); also the unstable-simulation count."""
    rates: dict = {}
    unstable = 0
    flip = False
    for task in tasks:
        for size in sizes:
            cell = {b: [] for b in BUILDS}
            for k in range(n_bodies):
                for b in BUILDS:
                    workers[b].ask({"kind": "open", "task": task, "size": size, "body": k, "seed": seed})
                cpu = dict.fromkeys(BUILDS, 0.0)
                done = 0
                while done < steps:  # chunks of CHUNK steps, the builds taking turns
                    n = min(CHUNK, steps - done)
                    got = _pair(workers, {"kind": "run", "steps": n}, flip)
                    flip = not flip
                    for b in BUILDS:
                        cpu[b] += got[b]["cpu"]
                    done += n
                for b in BUILDS:
                    cell[b].append(steps / cpu[b])
                    unstable += workers[b].ask({"kind": "close"})["unstable"]
            rates[(task, size)] = cell
            ratio = statistics.median(p / s for p, s in zip(cell["patched"], cell["stock"], strict=True))
            print(f"{task} {size}x{size}: stock {statistics.median(cell['stock']):.0f}, patched "
                  f"{statistics.median(cell['patched']):.0f} steps/s, x{ratio:.2f}", file=sys.stderr, flush=True)
    return rates, unstable


def ppo_costs(res: dict) -> dict:
    """Training CPU ms per env step, CPU s per evaluation episode, paper CPU minutes (extrapolated)."""
    d = res["details"]
    n_evals = len(d.get("eval_curve") or []) or 1
    eval_cpu = float(d.get("eval_cpu_s", 0.0))
    train_steps = int(d.get("env_steps", res["env_steps"]))
    train_ms = (res["cpu_s"] - eval_cpu) / train_steps * 1e3
    per_eval = eval_cpu / n_evals
    paper_min = (PAPER_TRAIN_STEPS * train_ms / 1e3 + PAPER_EVALS * per_eval) / 60
    return {"train_ms": train_ms, "eval_s": per_eval, "paper_min": paper_min, "fitness": res["fitness"],
            "train_steps": train_steps, "n_evals": n_evals, "cpu_s": res["cpu_s"]}


def table1_core_hours() -> dict[str, float]:
    """paper-table1's estimated core-hours under the cost model, per simulator build."""
    import tempfile

    from autorobotist.experiment import find_config
    from autorobotist.experiment.cost import eval_cost
    from autorobotist.experiment.plan import UPSAMPLE_EVALS_ESTIMATE, plan_experiment
    from autorobotist.experiment.spec import ExperimentSpec

    spec = ExperimentSpec.load(find_config("paper-table1"))
    with tempfile.TemporaryDirectory() as tmp:
        plan = plan_experiment(spec, tmp)
    out = {}
    for build in BUILDS:
        total = 0.0
        for run in plan:
            n = run.budget if run.budget is not None else UPSAMPLE_EVALS_ESTIMATE
            total += n * eval_cost(spec.protocol, spec.params, run.task, run.size, simulator=build).seconds
        out[build] = total / 3600
    return out


def table(rates: dict, sizes) -> str:
    head = ["task"]
    for s in sizes:
        head += [f"{s}×{s} stock", f"{s}×{s} patched", f"{s}×{s} speed-up"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---", *["---:"] * (len(head) - 1)]) + "|"]
    for task in dict.fromkeys(t for t, _ in rates):
        cells = [task]
        for s in sizes:
            c = rates[(task, s)]
            ratio = statistics.median(p / q for p, q in zip(c["patched"], c["stock"], strict=True))
            lo = min(p / q for p, q in zip(c["patched"], c["stock"], strict=True))
            hi = max(p / q for p, q in zip(c["patched"], c["stock"], strict=True))
            cells += [f"{statistics.median(c['stock']):.0f}", f"{statistics.median(c['patched']):.0f}",
                      f"**{ratio:.2f}×** ({lo:.2f}–{hi:.2f})"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def section(args, ids, rates, unstable, ppo, core_hours, n_cpus, load) -> str:
    date = datetime.now().astimezone().strftime("%a %b %d %H:%M:%S %Z %Y")
    command = (f".venv/bin/python bench/bench_sim.py --steps {args.steps} --bodies {args.bodies} "
               f"--seed {args.seed} --ppo-steps {args.ppo_steps}")
    if args.no_ppo:
        command += " --no-ppo"
    out = [
        SECTION, "",
        f"- Date: {date}",
        f"- Machine: {n_cpus} CPUs (`nproc`), {cpu_model()}; Python {platform.python_version()}; both "
        f"workers pinned to one core; 1-min load average {load[0]:.2f} at start, {load[1]:.2f} at end "
        "(above 1 means other processes competed for the cores: ratios measured side by side stay "
        "meaningful, absolute rates are low)",
        f"- Builds: `{ids['stock']}` (evogym 2.0.0 sdist, build fixes only) and `{ids['patched']}` "
        "(plus scripts/evogym_patch); bit-identical trajectories (tests/evaluation/test_simulator.py)",
        f"- Command: `{command}`",
        f"- Simulation: per task and size {args.bodies} random feasible bodies (`sample_body`, the same for "
        f"every task and build), {args.steps} steps each with seeded uniform random actions; steps per second "
        "of process CPU time; stock and patched take turns every 50 steps; speed-up = median (min–max) of the "
        f"per-body ratios; {unstable} unstable-simulation reports.",
        "", table(rates, args.sizes), "",
    ]
    if ppo:
        s, p = ppo["stock"], ppo["patched"]
        out += [
            f"PPO (`ppo-short`, {s['train_steps']:,} training steps, sample biped, 5×5 Walker-v0, one torch "
            "thread, CPU time; the `paper` row is extrapolated, not run: 512,000 training steps × the "
            "per-step cost + 20 evaluation episodes × the measured per-episode cost):", "",
            "| measure | stock | patched | ratio |", "|---|---:|---:|---:|",
            f"| training CPU ms per env step | {s['train_ms']:.3f} | {p['train_ms']:.3f} | "
            f"{s['train_ms'] / p['train_ms']:.2f}× |",
            f"| CPU s per 500-step evaluation episode | {s['eval_s']:.2f} | {p['eval_s']:.2f} | "
            f"{s['eval_s'] / p['eval_s']:.2f}× |" if p["eval_s"] > 0 else "| evaluation episodes | n/a | n/a | |",
            f"| `paper` CPU minutes per 5×5 body (extrapolated) | {s['paper_min']:.1f} | {p['paper_min']:.1f} | "
            f"{s['paper_min'] / p['paper_min']:.2f}× |",
            f"| fitness of this run | {s['fitness']!r} | {p['fitness']!r} | "
            f"{'identical' if s['fitness'] == p['fitness'] else 'DIFFERENT'} |",
            "",
        ]
    out += [
        f"`paper-table1` estimate (`autorobotist experiment paper-table1 --dry-run`, cost model "
        f"`src/autorobotist/experiment/cost.py`): **{core_hours['stock']:,.0f} core-hours with the stock "
        f"simulator, {core_hours['patched']:,.0f} with the patched one** "
        f"({core_hours['stock'] / core_hours['patched']:.2f}×).", "",
    ]
    return "\n".join(out)


def write_section(path: Path, text: str) -> None:
    """Put ``text`` (:data:`SECTION` and its body) into ``path`` in place of an existing :data:`SECTION`."""
    from _results import write_section as replace_section

    replace_section(path, SECTION, text.split("\n", 1)[1].lstrip("\n") if text.startswith(SECTION) else text)


def main(argv: list[str] | None = None) -> int:
    if argv is None and sys.argv[1:] == ["--worker"]:
        _worker()
        return 0
    from autorobotist.tasks import SIZES, TASKS

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500, help="timed steps per body (default 500)")
    parser.add_argument("--bodies", type=int, default=3, help="random bodies per task and size (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed for bodies and actions (default 0)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS), metavar="TASK")
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES), choices=list(SIZES))
    parser.add_argument("--ppo-steps", type=int, default=8192, help="ppo-short training steps (default 8192)")
    parser.add_argument("--no-ppo", action="store_true", help="skip the PPO measurement")
    parser.add_argument("--results", type=Path, help="write the section into this Markdown file")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.bodies < 1 or args.ppo_steps < 512:
        parser.error("--steps and --bodies must be at least 1, --ppo-steps at least 512")
    n_cpus = os.cpu_count() or 1
    load_start = load_average()
    workers = {b: _start_worker(b) for b in BUILDS}
    ids = {b: w.greeting["build"] for b, w in workers.items()}
    if ids["stock"] != "stock" or ids["patched"] == "stock":
        parser.error(f"need both simulator builds (scripts/setup.sh installs them); got {ids}")
    try:
        rates, unstable = run_sim(workers, args.tasks, args.sizes, args.steps, args.bodies, args.seed)
        ppo = None
        if not args.no_ppo:
            updates = math.ceil(args.ppo_steps / 512)
            params = {"total_timesteps": args.ppo_steps, "eval_interval": max(1, updates // 2)}
            got = _pair(workers, {"kind": "ppo", "params": params}, False)
            ppo = {b: ppo_costs(got[b]) for b in BUILDS}
    finally:
        for w in workers.values():
            w.close()
    # the cost model with this run's speed-ups (cost.PATCHED_SPEEDUP holds the last recorded run's)
    from autorobotist.experiment import cost

    speedups = dict(cost.PATCHED_SPEEDUP)
    for task in args.tasks:
        old = speedups.get(task, (1.0, 1.0))
        speedups[task] = tuple(
            round(_median_ratio(rates[(task, size)]), 2) if (task, size) in rates else old[i]
            for i, size in enumerate(SIZES)
        )
    cost.PATCHED_SPEEDUP.update(speedups)
    text = section(args, ids, rates, unstable, ppo, table1_core_hours(), n_cpus, (load_start, load_average()))
    text += f"\nSpeed-ups for `PATCHED_SPEEDUP` in the cost model: `{speedups}`\n"
    print(text)
    if args.results:
        write_section(args.results, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
