"""Simulator speed, stock EvoGym vs the patched "fast-static" build, side by side in one run.

Usage::

    .venv/bin/python bench/bench_sim.py [--steps N] [--bodies K] [--seed S] [--tasks T ...]
                                        [--ppo-steps N] [--no-ppo] [--no-write]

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

- ``paper-table1``'s core-hours under the cost model with this run's speed-ups, per build.

The run appends its rows (``bench/_results.make_row``: ``sim-speed`` per task and size, ``sim-ppo-short``
per build, ``sim-table1-core-hours`` per build) to ``bench/data/sim-speed.jsonl`` (``--no-write``: printed
only); :func:`report` renders the section "Simulator speed" of bench/RESULTS.md from the newest run's rows.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import (
    JsonWorker,
    append_rows,
    load_average,
    make_row,
    markdown_table,
    newest_run_of,
    read_jsonl,
    rows_table,
    run_stamp,
    serve_sim_requests,
    stamp,
)

SECTION = "## Simulator speed (bench/bench_sim.py)"
DATA = Path(__file__).resolve().parent / "data" / "sim-speed.jsonl"
SOURCES = Path(__file__).resolve().parent / "data" / "calibration-sources.jsonl"
"""Where the cost model's stock speeds (``sim-speed-stock`` rows) are, read by ``bench/calibrate.py``."""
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


def run_sim(workers, tasks, sizes, steps, n_bodies, seed) -> tuple[dict, dict]:
    """rates[(task, size)][build] = per-body steps/s (CPU time); also unstable[(task, size)], the
    unstable-simulation reports of both builds."""
    rates: dict = {}
    unstable: dict = {}
    flip = False
    for task in tasks:
        for size in sizes:
            cell = {b: [] for b in BUILDS}
            unstable[(task, size)] = 0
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
                    unstable[(task, size)] += workers[b].ask({"kind": "close"})["unstable"]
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


def run_rows(args, ids, rates, unstable, ppo, core_hours, load) -> list[dict]:
    """The run's rows: ``sim-speed`` per task and size, ``sim-ppo-short`` and ``sim-table1-core-hours`` per build."""
    run = run_stamp()
    common = {"run": run, "load": load[0], "load_end": load[1]}
    rows = []
    for (task, size), c in rates.items():
        ratios = [p / q for p, q in zip(c["patched"], c["stock"], strict=True)]
        rows.append(make_row("sim-speed", {"task": task, "size": size, "bodies": args.bodies, "steps": args.steps,
                                           "seed": args.seed, "builds": ids},
                             {"stock_steps_per_s": statistics.median(c["stock"]),
                              "patched_steps_per_s": statistics.median(c["patched"]),
                              "speedup_median": statistics.median(ratios), "speedup_min": min(ratios),
                              "speedup_max": max(ratios), "unstable": unstable[(task, size)],
                              "stock_per_body": c["stock"], "patched_per_body": c["patched"]}, **common))
    for b in BUILDS:
        if ppo:
            q = ppo[b]
            rows.append(make_row("sim-ppo-short", {"build": ids[b], "train_steps": q["train_steps"], "body": "biped",
                                                   "task": "Walker-v0", "size": 5},
                                 {"train_cpu_ms_per_step": q["train_ms"], "eval_cpu_s_per_episode": q["eval_s"],
                                  "paper_cpu_min_extrapolated": q["paper_min"], "fitness": q["fitness"],
                                  "cpu_s": q["cpu_s"]}, **common))
    for b in BUILDS:
        rows.append(make_row("sim-table1-core-hours", {"build": ids[b], "config": "paper-table1",
                                                       "learner": "the cost model's at this commit"},
                             {"core_hours": core_hours[b]}, **common))
    return rows


CELL = [("task", lambda r: r["params"]["task"]), ("grid", lambda r: f"{r['params']['size']}×{r['params']['size']}")]
"""The columns naming a row's task and grid size."""


def render(rows: list[dict]) -> str:
    """The section's text from one run's rows."""
    speed = [r for r in rows if r["what"] == "sim-speed"]
    ppo = {r["params"]["build"]: r for r in rows if r["what"] == "sim-ppo-short"}
    hours = [r for r in rows if r["what"] == "sim-table1-core-hours"]
    out = []
    if speed:
        p = speed[0]["params"]
        out += [f"Builds `{p['builds']['stock']}` (evogym 2.0.0 sdist, build fixes only) and "
                f"`{p['builds']['patched']}` (plus scripts/evogym_patch), bit-identical trajectories "
                "(tests/evaluation/test_simulator.py). Per "
                f"task and size {p['bodies']} random feasible bodies (`sample_body`, the same for every task and "
                f"build), {p['steps']} steps each with seeded uniform random actions; steps per second of process "
                "CPU time, both builds' workers pinned to one core and taking turns every 50 steps; speed-up = "
                "median (min–max) of the per-body ratios. A load above 1 means other processes competed for the "
                "cores: the ratios, measured side by side, stay meaningful; the absolute rates are low.", "",
                rows_table(speed, [
                    *CELL,
                    ("stock steps/s", lambda r: f"{r['figures']['stock_steps_per_s']:.0f}"),
                    ("patched steps/s", lambda r: f"{r['figures']['patched_steps_per_s']:.0f}"),
                    ("speed-up", lambda r: f"**{r['figures']['speedup_median']:.2f}×** "
                                           f"({r['figures']['speedup_min']:.2f}–{r['figures']['speedup_max']:.2f})"),
                    ("unstable reports", lambda r: str(r["figures"]["unstable"]))]), ""]
    if len(ppo) == 2:
        s, q = (ppo[b]["figures"] for b in sorted(ppo, key=lambda b: b != "stock"))
        first = next(iter(ppo.values()))

        def line(label: str, key: str, fmt: str) -> list[str]:
            ratio = s.get("ratios", {}).get(key) or (s[key] / q[key] if q[key] > 0 else None)
            return [label, format(s[key], fmt), format(q[key], fmt), "n/a" if ratio is None else f"{ratio:.2f}×"]

        out += [f"PPO (`ppo-short`, {first['params']['train_steps']:,} training steps, sample biped, 5×5 Walker-v0, "
                "one torch thread, CPU time; the `paper` row is extrapolated, not run: 512,000 training steps × the "
                "per-step cost + 20 evaluation episodes × the measured per-episode cost; a ratio is stock / patched "
                f"of the unrounded figures). Rows: {stamp(first)}.", "",
                markdown_table(["measure", "stock", "patched", "ratio"], [
                    line("training CPU ms per env step", "train_cpu_ms_per_step", ".3f"),
                    line("CPU s per 500-step evaluation episode", "eval_cpu_s_per_episode", ".2f"),
                    line("`paper` CPU minutes per 5×5 body (extrapolated)", "paper_cpu_min_extrapolated", ".1f"),
                    ["fitness of this run", repr(s["fitness"]), repr(q["fitness"]),
                     "identical" if s["fitness"] == q["fitness"] else "DIFFERENT"]]), ""]
    if hours:
        out += ["`paper-table1` estimate (`autorobotist experiment paper-table1 --dry-run`, the cost model of "
                "`src/autorobotist/experiment/cost.py`) with this run's speed-ups, per build and PPO learner cost:",
                "", rows_table(hours, [("build", lambda r: f"`{r['params']['build']}`"),
                                       ("PPO learner", lambda r: r["params"]["learner"]),
                                       ("core-hours", lambda r: f"{r['figures']['core_hours']:,.0f}")])]
        notes = sorted({r["note"] for r in hours if r.get("note")})
        out += ["", *(f"Note: {n}." for n in notes)] if notes else []
    return "\n".join(out).rstrip("\n")


def render_stock(rows: list[dict]) -> str:
    """The stock speeds the cost model uses, from ``sim-speed-stock`` rows."""
    return "\n".join([
        "### Stock speeds the cost model uses", "",
        "`SIM_STEPS_PER_S` of `experiment/calibration.json` (`python bench/run.py calibrate`) is the median column "
        "of these rows of `bench/data/calibration-sources.jsonl`: one build (stock) at a time, wall time on one "
        "pinned core, seeded random feasible bodies (`sample_body`) with uniform random actions, resets untimed; "
        "the patched speeds are these times `PATCHED_SPEEDUP` (the file's `sim-speedup` rows).", "",
        rows_table(rows, [
            *CELL,
            ("bodies × steps", lambda r: f"{r['params']['bodies']} × {r['params']['steps']}"),
            ("steps/s, median (min–max)", lambda r: f"{r['figures']['steps_per_s_median']:.0f} "
                                                    f"({r['figures']['steps_per_s_min']:.0f}–"
                                                    f"{r['figures']['steps_per_s_max']:.0f})")])])


def report() -> str:
    """The body of the section "Simulator speed" of bench/RESULTS.md: the newest run's rows, then the stock
    speeds the cost model uses."""
    rows, line = newest_run_of(DATA)
    stock = [r for r in read_jsonl(SOURCES) if r["what"] == "sim-speed-stock"]
    parts = [line, render(rows)] if rows else [line]
    return "\n\n".join(parts + ([render_stock(stock)] if stock else []))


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
    parser.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.bodies < 1 or args.ppo_steps < 512:
        parser.error("--steps and --bodies must be at least 1, --ppo-steps at least 512")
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
    rows = run_rows(args, ids, rates, unstable, ppo, table1_core_hours(), (load_start, load_average()))
    print(render(rows))
    print(f"\nSpeed-ups of this run, as the cost model's PATCHED_SPEEDUP: {speedups}")
    if not args.no_write:
        append_rows(DATA, rows)
        print(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
