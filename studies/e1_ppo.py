"""EvoGym 1.0's own PPO code beside the ``paper`` protocol, on the fidelity panel's 5×5 Carrier and Pusher bodies.

Side ``e1-ik``: the public code EvoGym 1.0 trained bodies with, vendored under ``studies/vendor/e1_ppo/``
(ikostrikov's pytorch-a2c-ppo-acktr-gail at 41332b7, EvoGym 1.0.0's ``examples/ppo`` at 9a1a5e7 and the
stable-baselines3 1.4.0 VecEnv pieces those wrappers use; what was changed to run it on EvoGym 2.0 / gymnasium / numpy
2 / torch 2 is listed in ``studies/vendor/e1_ppo/README.md``), run with the arguments of EvoGym 1.0's README (``--algo
ppo --use-gae --lr 2.5e-4 --clip-param 0.1 --value-loss-coef 0.5 --num-processes 4 --num-steps 128 --num-mini-batch 4
--log-interval 100 --use-linear-lr-decay --entropy-coef 0.01 --eval-interval 50``) and E1's
``TerminationCondition(1000)``; fitness is ``run_ppo``'s return, ``max_determ_avg_reward``. It imports nothing of
autorobotist: each training runs in its own process (``train`` subcommand), which gets the body as a voxel grid and
builds E1's connections with ``evogym.utils.get_full_connectivity``. Side ``paper``:
``make_protocol("paper").evaluate`` in its own process.

The bodies: per task the panel's two samples (``fidelity.panel()``), PPO seeds 0, 1, 2 on both sides.  The
queue runs in pairs (one body and seed, ``e1-ik`` then ``paper``), round the bodies and tasks, seed by seed, so an
interrupted run leaves paired data.  Each finished training is one row in ``studies/data/e1-ppo.jsonl``, in
bench/_results.py's shared format (``what`` ``ppo-training``): params task, size, body, side, seed (the ``paper``
side also its ``protocol_params``); figures fitness, curve, updates, cpu_s, wall_s; the commit, CPU model, load and
time of the training (the ``paper`` side also its ``versions`` next to them).  A rerun skips what is there.

``report`` writes studies/RESULTS.md's section ``## EvoGym 1.0 PPO against paper (studies/e1_ppo.py)``: per task
and body both sides' mean and seed range, the difference of means with its standard error, per task the verdict
(the sides differ beyond the seeds' spread when |difference| > 2 standard errors), and the mean curves.

    PYTHONPATH=src nohup nice -n 10 .venv/bin/python studies/e1_ppo.py run --workers 1 >> /tmp/e1-ppo.log 2>&1 &
    PYTHONPATH=src .venv/bin/python studies/e1_ppo.py report
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", category=UserWarning)
warnings.filterwarnings("ignore", category=DeprecationWarning)
HERE = Path(__file__).resolve().parent
VENDOR = HERE / "vendor" / "e1_ppo"
DATA = HERE / "data" / "e1-ppo.jsonl"
WHAT = "ppo-training"
"""What every row of :data:`DATA` measured (its ``what``)."""
RESULTS = HERE / "RESULTS.md"
sys.path.insert(0, str(HERE.parent / "bench"))  # the shared _results
sys.path.insert(0, str(HERE))
SECTION = "## EvoGym 1.0 PPO against paper (studies/e1_ppo.py)"
TASKS = ("Carrier-v0", "Pusher-v0")
SIZE = 5
SEEDS = (0, 1, 2)
SIDES = ("e1-ik", "paper")
UPDATES = 1000
"""E1's ``TerminationCondition(1000)``: updates j = 0 … 1000 run, the loop returns after j = 1000."""
E1_ARGS = ["--algo", "ppo", "--use-gae", "--lr", "2.5e-4", "--clip-param", "0.1", "--value-loss-coef", "0.5",
           "--num-processes", "4", "--num-steps", "128", "--num-mini-batch", "4", "--log-interval", "100",
           "--use-linear-lr-decay", "--entropy-coef", "0.01", "--eval-interval", "50"]
"""EvoGym 1.0.0's examples/README.md command line (run_ga.py / run_group_ppo.py), less --env-name."""


def log(msg: str) -> None:
    print(f"[{dt.datetime.now().strftime('%H:%M:%S')}] {msg}", flush=True)


# ---------------------------------------------------------------------------------------------
# One training (runs in a child process)
# ---------------------------------------------------------------------------------------------
def train_e1(task: str, grid: list[list[int]], seed: int, updates: int = UPDATES,
             eval_interval: int = 50) -> dict[str, Any]:
    """Train one body with the vendored E1/IK code; ``{fitness, curve, updates, cpu_s, wall_s}``.

    Meant for a fresh process: it puts ``studies/vendor/e1_ppo`` first on ``sys.path`` (its ``gym`` shim, ``ppo``,
    ``a2c_ppo_acktr``, ``stable_baselines3``) and seeds torch's global generator, as E1's ``run_ppo`` does.
    ``fitness`` is ``run_ppo``'s ``max_determ_avg_reward`` (None when no evaluation happened: E1 evaluates only
    once two training episodes have finished, which a budget of a few updates never reaches).  ``updates`` is the
    last update j (E1's ``TerminationCondition``: j = 0 … updates run); ``eval_interval`` other than E1's 50 only
    for smoke tests.
    """
    sys.path.insert(0, str(VENDOR))
    import torch
    from evogym.utils import get_full_connectivity
    from ppo.arguments import get_args
    from ppo.run import run_ppo

    class TerminationCondition:  # E1 examples/utils/algo_utils.py:35-44, verbatim but for the docstring
        def __init__(self, max_iters):
            self.max_iters = max_iters

        def __call__(self, iters):
            return iters >= self.max_iters

    body = np.asarray(grid, dtype=float)
    structure = (body, get_full_connectivity(body))
    curve: list[tuple[int, float]] = []
    t0, c0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="e1-ppo-") as tmp:
        argv = [*E1_ARGS[:-1], str(eval_interval)]  # E1_ARGS ends with "--eval-interval", "50"
        args = get_args([*argv, "--env-name", task, "--seed", str(seed), "--no-cuda",
                         "--log-dir", os.path.join(tmp, "log"), "--save-dir", os.path.join(tmp, "save")])
        fitness = run_ppo(structure, TerminationCondition(updates), (tmp, "body"), override_env_name=task,
                          verbose=False, args=args, eval_curve=curve)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    fit = None if fitness is None or not math.isfinite(float(fitness)) else float(fitness)
    return {"fitness": fit, "curve": [[int(j), float(r)] for j, r in curve], "updates": updates,
            "cpu_s": round(cpu, 2), "wall_s": round(wall, 2), "torch_threads": torch.get_num_threads(),
            "autorobotist_loaded": sorted(m for m in sys.modules if m.split(".")[0] == "autorobotist")}


def train_paper(task: str, body_text: str, seed: int) -> dict[str, Any]:
    """The project's ``paper`` protocol on one body and seed."""
    from autorobotist.design.body import Body
    from autorobotist.evaluation.protocols import make_protocol

    t0 = time.perf_counter()
    out = make_protocol("paper").evaluate(Body.from_text(body_text), task, SIZE, seed)
    d = out.details
    return {"fitness": float(out.fitness), "curve": [[int(j), float(r)] for j, r in d["eval_curve"]],
            "updates": d["n_updates"] - 1, "cpu_s": d.get("cpu_s"), "wall_s": round(time.perf_counter() - t0, 2),
            "params": d.get("params"), "versions": d.get("versions")}


def _child(side: str, task: str, body_text: str, grid: list[list[int]], seed: int, updates: int) -> dict[str, Any]:
    """Run one training in a fresh interpreter (so the E1 side never shares a process with autorobotist)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "train", "--side", side, "--task", task, "--seed", str(seed),
           "--body", body_text, "--grid", json.dumps(grid), "--updates", str(updates)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{side} {task} seed {seed} failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1])


# ---------------------------------------------------------------------------------------------
# The queue
# ---------------------------------------------------------------------------------------------
def bodies() -> list[dict[str, Any]]:
    """Per task the fidelity panel's two 5×5 samples: ``[{task, name, body}]``."""
    from fidelity import panel

    return [e for e in panel() if e["size"] == SIZE and e["task"] in TASKS and e["kind"] == "sample"]


def planned_jobs() -> list[tuple[dict[str, Any], str, int]]:
    """(body entry, side, seed) in run order: seed by seed, round bodies and tasks, each pair e1-ik then paper."""
    entries = bodies()
    by_task = {t: [e for e in entries if e["task"] == t] for t in TASKS}
    per_task = min(len(v) for v in by_task.values())
    return [(by_task[t][i], side, seed) for seed in SEEDS for i in range(per_task) for t in TASKS for side in SIDES]


def _key(task: str, body_hash: str, side: str, seed: int) -> str:
    return json.dumps([task, body_hash, side, seed])


def read_rows(path: Path | None = None) -> list[dict[str, Any]]:
    """The rows of ``path`` (default :data:`DATA`), each flattened (``_results.flat_row``: its params and
    figures also at the top level)."""
    from _results import flat_row, read_jsonl

    return [flat_row(r) for r in read_jsonl(DATA if path is None else path)]


def todo_jobs(rows: list[dict[str, Any]]) -> list[tuple[dict[str, Any], str, int]]:
    """The planned trainings (:func:`planned_jobs`) that no row with a fitness among ``rows`` (shared-format
    rows, flattened or not) has done."""
    from _results import flat_row

    done = {_key(r["task"], r["hash"], r["side"], r["seed"]) for r in map(flat_row, rows)
            if r.get("fitness") is not None}
    return [(e, s, seed) for e, s, seed in planned_jobs() if _key(e["task"], e["body"].hash, s, seed) not in done]


def _commit() -> str:
    out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True, cwd=HERE)
    return out.stdout.strip() or "unknown"


def run(workers: int, limit: int | None) -> None:
    from concurrent.futures import ThreadPoolExecutor

    from _results import append_row, load_average, make_row

    todo = todo_jobs(read_rows())
    done = len(planned_jobs()) - len(todo)
    if limit is not None:
        todo = todo[:limit]
    commit = _commit()
    log(f"{len(todo)} trainings to run ({done} done before), {workers} workers, commit {commit}")

    def one(job: tuple[dict[str, Any], str, int]) -> tuple[tuple[dict[str, Any], str, int], dict[str, Any]]:
        e, side, seed = job
        return job, _child(side, e["task"], e["body"].to_text(), e["body"].grid.astype(int).tolist(), seed, UPDATES)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for k, ((e, side, seed), res) in enumerate(pool.map(one, todo), 1):
            params = {"task": e["task"], "size": SIZE, "name": e["name"], "hash": e["body"].hash,
                      "body": e["body"].to_text(), "side": side, "seed": seed}
            figures = {"fitness": res["fitness"], "curve": res["curve"], "updates": res["updates"],
                       "cpu_s": res["cpu_s"], "wall_s": res["wall_s"]}
            extra = {}
            if side == "paper":
                params["protocol_params"], extra["versions"] = res.get("params"), res.get("versions")
            # the CPU and load are this machine's, which ran the training
            append_row(DATA, make_row(WHAT, params, figures, commit=commit, load=round(load_average(), 2), **extra))
            fit = "none" if res["fitness"] is None else f"{res['fitness']:.3f}"
            log(f"{k}/{len(todo)} {side} seed {seed} {e['task']} {e['name']}: {fit} in {res['cpu_s']:.0f} CPU-s; "
                f"elapsed {time.perf_counter() - t0:.0f} s")
    log("done")


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def cells(rows: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, dict[int, dict[str, Any]]]]:
    """``{(task, body hash): {side: {seed: flat row}}}`` over ``rows`` (shared-format rows, flattened or not)
    with a fitness; the newest row of a key wins."""
    from _results import flat_row

    out: dict[tuple[str, str], dict[str, dict[int, dict[str, Any]]]] = {}
    for r in map(flat_row, rows):
        if r.get("fitness") is None:
            continue
        out.setdefault((r["task"], r["hash"]), {s: {} for s in SIDES}).setdefault(r["side"], {})[r["seed"]] = r
    return out


def _sd(x: list[float]) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else math.nan


def body_stats(cell: dict[str, dict[int, dict[str, Any]]]) -> dict[str, Any]:
    """Both sides over the seeds present on both (paired): n, means, ranges, SDs, difference e1 − paper and its SE."""
    seeds = sorted(set(cell.get(SIDES[0], {})) & set(cell.get(SIDES[1], {})))
    st: dict[str, Any] = {"n": len(seeds), "seeds": seeds}
    if not seeds:
        return st
    for side in SIDES:
        v = [float(cell[side][s]["fitness"]) for s in seeds]
        st[side] = {"mean": float(np.mean(v)), "min": min(v), "max": max(v), "sd": _sd(v), "values": v}
    st["diff"] = st[SIDES[0]]["mean"] - st[SIDES[1]]["mean"]
    n = len(seeds)
    st["se"] = math.sqrt((st[SIDES[0]]["sd"] ** 2 + st[SIDES[1]]["sd"] ** 2) / n) if n > 1 else math.nan
    st["ranges_overlap"] = not (st[SIDES[0]]["min"] > st[SIDES[1]]["max"] or st[SIDES[1]]["min"] > st[SIDES[0]]["max"])
    return st


def task_stats(per_body: list[dict[str, Any]]) -> dict[str, Any]:
    """A task's difference: the mean of its bodies' differences, SE = sqrt(Σ SE_b²) / B; verdict at 2 SE."""
    ok = [b for b in per_body if b["n"] >= 2]
    if not ok:
        return {"bodies": 0, "verdict": "no data (a body needs 2 paired seeds)"}
    d = float(np.mean([b["diff"] for b in ok]))
    se = math.sqrt(sum(b["se"] ** 2 for b in ok)) / len(ok)
    differ = abs(d) > 2 * se
    return {"bodies": len(ok), "diff": d, "se": se, "differ": differ,
            "verdict": ("differ beyond the seeds' spread" if differ else "no difference beyond the seeds' spread")}


def mean_curve(cell: dict[str, dict[int, dict[str, Any]]], side: str, seeds: list[int]) -> dict[int, float]:
    """Per evaluated update, the mean return over ``seeds`` (updates evaluated by all of them)."""
    curves = [{int(j): float(r) for j, r in cell[side][s]["curve"]} for s in seeds]
    common = set.intersection(*(set(c) for c in curves)) if curves else set()
    return {j: float(np.mean([c[j] for c in curves])) for j in sorted(common)}


def _f(x: float | None, nd: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def report() -> str:
    rows = read_rows()
    cs = cells(rows)
    cpus = sorted({r["cpu"] for r in rows})
    loads = [r["load"] for r in rows if r.get("load") is not None]
    cpu_by_side = {s: [r["cpu_s"] for r in rows if r["side"] == s and r.get("cpu_s")] for s in SIDES}
    cost = "; ".join(f"`{s}` median {_f(float(np.median(v)) / 60, 1)} core-minutes"
                     for s, v in cpu_by_side.items() if v)
    lines = [
        f"{len(rows)} trainings in `studies/data/e1-ppo.jsonl` ({', '.join(cpus) or 'none'}; load average during them "
        f"{_f(min(loads) if loads else None, 1)}–{_f(max(loads) if loads else None, 1)}; {cost or 'no timings'}). "
        "Both sides: 1001 updates (j = 0 … 1000) of 4 envs × 128 steps (512,512 steps), one deterministic episode "
        "after every 50th update once two training episodes have ended, fitness = the best of those (E1's "
        "`max_determ_avg_reward`); EvoGym 2.0 environments. `e1-ik` = EvoGym 1.0's PPO code (IK 41332b7 + E1 "
        "1.0.0 wrappers, vendored in `studies/vendor/e1_ppo/`, E1's README arguments); `paper` = the project's "
        "protocol. "
        "PPO seeds 0, 1, 2 per side (the two sides' random streams differ, so a seed pairs nothing but the "
        "body). Difference = mean `e1-ik` − mean `paper` over the seeds both sides have; SE = √((sd²₁ + sd²₂)/n) "
        "with sample SDs over seeds; a task's difference is the mean over its bodies, SE √(Σ SE²)/B; a task "
        "differs beyond the seeds' spread when |difference| > 2 SE (with 3 seeds a crude band).",
        "",
        "| task | body | seeds | `e1-ik` mean [range] | `paper` mean [range] | difference ± SE | ranges overlap |",
        "|---|---|---|---|---|---|---|",
    ]
    per_task: dict[str, list[dict[str, Any]]] = {t: [] for t in TASKS}
    names = {(r["task"], r["hash"]): r["name"] for r in rows}
    for (task, h), cell in sorted(cs.items()):
        st = body_stats(cell)
        if task not in per_task:
            continue
        per_task[task].append(st)
        if not st["n"]:
            continue
        a, b = st[SIDES[0]], st[SIDES[1]]
        lines.append(
            f"| {task} | {names[(task, h)]} | {st['n']} | {_f(a['mean'])} [{_f(a['min'])}, {_f(a['max'])}] | "
            f"{_f(b['mean'])} [{_f(b['min'])}, {_f(b['max'])}] | {_f(st['diff'])} ± {_f(st['se'])} | "
            f"{'yes' if st['ranges_overlap'] else 'no'} |")
    lines += ["", "| task | bodies | difference ± SE | verdict |", "|---|---|---|---|"]
    for t in TASKS:
        ts = task_stats(per_task[t])
        lines.append(f"| {t} | {ts['bodies']} | {_f(ts.get('diff'))} ± {_f(ts.get('se'))} | {ts['verdict']} |")
    # mean curves
    for (task, h), cell in sorted(cs.items()):
        st = body_stats(cell)
        if not st["n"]:
            continue
        ce = mean_curve(cell, SIDES[0], st["seeds"])
        cp = mean_curve(cell, SIDES[1], st["seeds"])
        js = sorted(set(ce) | set(cp))
        if not js:
            continue
        lines += ["", f"Mean evaluation curve, {task} {names[(task, h)]} (seeds {', '.join(map(str, st['seeds']))}; "
                  "return of the deterministic episode after update j):", "",
                  "| update | " + " | ".join(str(j) for j in js) + " |", "|---|" + "---|" * len(js),
                  "| `e1-ik` | " + " | ".join(_f(ce.get(j)) for j in js) + " |",
                  "| `paper` | " + " | ".join(_f(cp.get(j)) for j in js) + " |"]
    total = len(planned_jobs())
    have = sum(1 for e, s, seed in planned_jobs()
               if (e["task"], e["body"].hash) in cs and seed in cs[(e["task"], e["body"].hash)].get(s, {}))
    if have < total:
        lines += ["", f"Missing: {total - have} of {total} trainings (`run` continues where it stopped)."]
    return "\n".join(lines)


def train_main(argv: list[str]) -> None:
    """``train``: one training in this process, its result printed as one JSON line.  Parsed here, apart from
    ``run`` / ``report``: the ``e1-ik`` side's process imports nothing of autorobotist (nor bench/_results)."""
    import argparse

    t = argparse.ArgumentParser(prog="e1_ppo.py train", description="one training in this process")
    t.add_argument("--side", choices=SIDES, required=True, help="e1-ik (EvoGym 1.0's code) or paper")
    t.add_argument("--task", required=True, help="the task, e.g. Carrier-v0")
    t.add_argument("--seed", type=int, required=True, help="the PPO seed")
    t.add_argument("--body", required=True, help="the body's text (paper side)")
    t.add_argument("--grid", required=True, help="the body's voxel grid as JSON (e1-ik side)")
    t.add_argument("--updates", type=int, default=UPDATES, help="last update j (e1-ik side)")
    t.add_argument("--eval-interval", type=int, default=50, help="e1-ik side; E1's 50 except in smoke tests")
    args = t.parse_args(argv)
    if args.side == "e1-ik":
        res = train_e1(args.task, json.loads(args.grid), args.seed, args.updates, args.eval_interval)
    else:
        res = train_paper(args.task, args.body, args.seed)
    print(json.dumps(res), flush=True)


def main() -> None:
    if sys.argv[1:2] == ["train"]:
        train_main(sys.argv[2:])
        return
    from _results import run_report_parser, run_then_report

    ap, sub = run_report_parser(__doc__, "trainings")
    sub.add_parser("train", help="one training in this process; prints one JSON line (train --help: its options)")
    run_then_report(ap.parse_args(), run, report, RESULTS, SECTION)


if __name__ == "__main__":
    main()
