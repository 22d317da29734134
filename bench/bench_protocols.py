"""Benchmark of the fitness protocols on 5×5 Walker bodies; writes a section of bench/RESULTS.md.

Parts (sub-commands):

- ``timing``: (a) wall time of one ``open-loop`` evaluation (default parameters) on the four sample
  bodies; ``ppo-short`` and ``paper`` are extrapolated from the per-step cost of a 20,480-step run
  with the paper's hyperparameters (512k steps are not run); (b) PPO overhead = PPO training wall
  time per env step ÷ simulation time per step with uniform random actions on the same body
  (measured before and after the PPO run, averaged).  About 3 minutes.
- ``spearman``: Spearman ρ between ``open-loop`` and ``ppo-short`` (102,400 steps) fitness over
  ``--bodies`` varied 5×5 Walker bodies (the samples, mutants of them, random bodies), evaluated
  by the project's engine on ``--workers`` processes, body by body (``--protocols`` picks which
  protocols run).  Every result is appended to ``<out>/spearman.jsonl`` as it arrives, and a rerun
  skips evaluations already done, so an interrupted run can be resumed.  About an hour with 18 bodies
  on 2 cores shared with other jobs (~18 × 240 CPU-s of PPO); run it in the background::

      nohup .venv/bin/python bench/bench_protocols.py spearman > /tmp/autorobotist-bench/spearman.log 2>&1 &

- ``report``: (re)write the section from whatever results exist (partial results state n).

Each of ``timing`` and ``spearman`` ends with ``report``.  The section is
``## Fitness protocols (bench/bench_protocols.py)``; the rest of RESULTS.md is left untouched.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", category=UserWarning)
warnings.filterwarnings("ignore", category=DeprecationWarning)

from autorobotist.design.body import Body  # noqa: E402
from autorobotist.design.ops import mutate, sample_body  # noqa: E402
from autorobotist.design.samples import SAMPLES, sample  # noqa: E402
from autorobotist.evaluation.protocols import make_protocol  # noqa: E402

TASK, SIZE, SEED = "Walker-v0", 5, 0
SECTION = "## Fitness protocols (bench/bench_protocols.py)"
RESULTS_MD = Path(__file__).resolve().parent / "RESULTS.md"
DEFAULT_OUT = Path("/tmp/autorobotist-bench/protocols")
PPO_PROBE_STEPS = 20_480  # 40 updates of 512 steps


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def load_average() -> str:
    try:
        return ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


# ---------------------------------------------------------------------------------------------
# (a), (b): timing
# ---------------------------------------------------------------------------------------------
def sim_seconds_per_step(body: Body, steps: int = 5000) -> tuple[float, float]:
    """Pure simulation: uniform random actions through ``make_env`` (resets included).

    Returns (wall seconds, process CPU seconds) per step.
    """
    from autorobotist.tasks.registry import make_env

    env = make_env(TASK, SIZE, body)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(low, high))
        if terminated or truncated:
            env.reset()
    out = ((time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps)
    env.close()
    return out


def run_timing(out: Path) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    res: dict[str, Any] = {"date": dt.date.today().isoformat(), "machine": machine(),
                           "load_before": load_average()}
    open_loop = make_protocol("open-loop")
    res["open_loop"] = []
    for name in SAMPLES:
        o = open_loop.evaluate(sample(name), TASK, SIZE, SEED)
        row = {"body": name, "wall_s": o.details["wall_s"], "cpu_s": o.details["cpu_s"],
               "env_steps": o.env_steps, "fitness": o.fitness, "n_candidates": o.details["n_candidates"]}
        res["open_loop"].append(row)
        log(f"open-loop {name}: {row['wall_s']:.1f} s wall, {row['cpu_s']:.1f} s CPU, {o.env_steps} steps, "
            f"fitness {o.fitness:.3f}")

    body = sample("biped")
    make_protocol("ppo-short", {"total_timesteps": 512}).evaluate(body, TASK, SIZE, SEED)  # warm-up
    sim_before = sim_seconds_per_step(body)
    ppo = make_protocol("ppo-short", {"total_timesteps": PPO_PROBE_STEPS})
    o = ppo.evaluate(body, TASK, SIZE, SEED)
    sim_after = sim_seconds_per_step(body)
    d = o.details
    n, n_eval = d["env_steps"], len(d["eval_curve"])
    p: dict[str, Any] = {"probe_steps": n}
    for unit, key_total, key_sim, key_eval, idx in (
        ("wall", "wall_s", "sim_s", "eval_s", 0),
        ("cpu", "cpu_s", "sim_cpu_s", "eval_cpu_s", 1),
    ):
        sim_random = (sim_before[idx] + sim_after[idx]) / 2
        train = (d[key_total] - d[key_eval]) / n
        eval_episode = d[key_eval] / n_eval
        paper = 512_000 * train + 20 * eval_episode
        p[unit] = {
            "sim_random_ms": sim_random * 1e3,
            "sim_random_before_ms": sim_before[idx] * 1e3,
            "sim_random_after_ms": sim_after[idx] * 1e3,
            "train_ms_per_step": train * 1e3,
            "sim_in_ppo_ms_per_step": d[key_sim] / n * 1e3,
            "learner_ms_per_step": (d[key_total] - d[key_sim] - d[key_eval]) / n * 1e3,
            "eval_episode_s": eval_episode,
            "overhead": train / sim_random,
            "overhead_with_eval": paper / (512_000 * sim_random),
            "paper_extrapolated_s": paper,
            "short_extrapolated_s": 102_400 * train + 4 * eval_episode,
        }
    res["ppo"] = p
    res["load_after"] = load_average()
    log(f"PPO: {json.dumps(p, indent=1)}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "timing.json").write_text(json.dumps(res, indent=1))
    return res


# ---------------------------------------------------------------------------------------------
# (c): Spearman ρ between open-loop and ppo-short
# ---------------------------------------------------------------------------------------------
def spearman_bodies(n: int, seed: int = 0) -> list[tuple[str, Body]]:
    """The samples, then mutants of them (rate 0.2) up to n/2, then random bodies; distinct."""
    rng = np.random.default_rng(seed)
    out = [(f"sample:{k}", sample(k)) for k in SAMPLES][:n]
    seen = {b.hash for _, b in out}
    names = list(SAMPLES)
    i = 0
    while len(out) < n // 2:
        parent = names[i % len(names)]
        child = mutate(sample(parent), rng, rate=0.2, exclude=seen)
        out.append((f"mutant:{parent}", child))
        seen.add(child.hash)
        i += 1
    while len(out) < n:
        b = sample_body(SIZE, rng)
        if b.hash not in seen:
            out.append(("random", b))
            seen.add(b.hash)
    return out


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties get their average rank."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        if tie.sum() > 1:
            ranks[tie] = ranks[tie].mean()
    return ranks


def spearman(a: list[float], b: list[float]) -> float:
    ra, rb = _ranks(np.asarray(a, float)), _ranks(np.asarray(b, float))
    return float(np.corrcoef(ra, rb)[0, 1])


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run_spearman(out: Path, n_bodies: int, workers: int,
                 protocols: tuple[str, ...] = ("ppo-short", "open-loop")) -> None:
    from autorobotist.evaluation.engine import PoolExecutor
    from autorobotist.evaluation.types import EvalJob

    out.mkdir(parents=True, exist_ok=True)
    path = out / "spearman.jsonl"
    done = {(r["hash"], r["protocol"]) for r in read_jsonl(path) if r.get("fitness") is not None}
    bodies = spearman_bodies(n_bodies)
    (out / "spearman_bodies.json").write_text(
        json.dumps([{"kind": k, "hash": b.hash, "body": b.to_list()} for k, b in bodies])
    )
    jobs: list[EvalJob] = []
    kinds: dict[str, str] = {}
    params = {name: make_protocol(name).params() for name in protocols}
    for kind, body in bodies:  # body by body, so that a partial run has complete pairs
        kinds[body.hash] = kind
        for proto_name in protocols:
            if (body.hash, proto_name) not in done:
                jobs.append(EvalJob(body, TASK, SIZE, proto_name, params[proto_name], seed=SEED))
    log(f"{len(bodies)} bodies, {len(jobs)} jobs to run ({len(done)} done before), {workers} workers")
    t0 = time.perf_counter()
    with PoolExecutor(workers) as pool, path.open("a") as fh:
        for k, (_, r) in enumerate(pool.run(jobs), 1):
            row = {"hash": r.job.body.hash, "kind": kinds[r.job.body.hash], "protocol": r.job.protocol,
                   "fitness": r.fitness, "error": r.error, "wall_s": r.wall_s,
                   "env_steps": r.details.get("env_steps"), "body": r.job.body.to_text()}
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            fit = "error: " + str(r.error) if r.fitness is None else f"{r.fitness:.3f}"
            log(f"{k}/{len(jobs)} {r.job.protocol} {row['hash']} ({row['kind']}): {fit} "
                f"in {r.wall_s:.0f} s; elapsed {time.perf_counter() - t0:.0f} s")
    log("done")


def spearman_summary(out: Path) -> dict[str, Any] | None:
    rows = read_jsonl(out / "spearman.jsonl")
    if not rows:
        return None
    fit: dict[str, dict[str, float]] = {}
    info: dict[str, dict[str, Any]] = {}
    wall: dict[str, list[float]] = {"open-loop": [], "ppo-short": []}
    for r in rows:
        if r.get("fitness") is None:
            continue
        fit.setdefault(r["hash"], {})[r["protocol"]] = r["fitness"]
        info[r["hash"]] = {"kind": r["kind"], "body": r["body"]}
        wall[r["protocol"]].append(r["wall_s"])
    both = [h for h, f in fit.items() if {"open-loop", "ppo-short"} <= set(f)]
    planned = None
    bodies_file = out / "spearman_bodies.json"
    if bodies_file.exists():
        planned = len(json.loads(bodies_file.read_text()))
    summary: dict[str, Any] = {
        "n": len(both),
        "planned": planned,
        "errors": sum(1 for r in rows if r.get("error")),
        "wall": {k: (float(np.median(v)) if v else None) for k, v in wall.items()},
        "rows": [{"hash": h, **info[h], **fit[h]} for h in both],
    }
    if len(both) >= 3:
        a = [fit[h]["open-loop"] for h in both]
        b = [fit[h]["ppo-short"] for h in both]
        summary["rho"] = spearman(a, b)
        summary["pearson"] = float(np.corrcoef(a, b)[0, 1])
    return summary


# ---------------------------------------------------------------------------------------------
# RESULTS.md section
# ---------------------------------------------------------------------------------------------
def section_text(out: Path) -> str:
    """The section's body (without its ``## `` heading) from the raw results in ``out``."""
    lines: list[str] = []
    timing_file = out / "timing.json"
    if timing_file.exists():
        t = json.loads(timing_file.read_text())
        pw, pc = t["ppo"]["wall"], t["ppo"]["cpu"]
        ol = t["open_loop"]
        lines += [
            f"Date {t['date']}; machine: {t['machine']}; one core per evaluation (torch 1 thread). "
            f"Load average (1, 5, 15 min) before/after the timing run: {t['load_before']} / {t['load_after']}. "
            "Other jobs shared the 2 cores, so wall times are upper bounds; process CPU times are not "
            "inflated by waiting for a core and are the better estimate of the cost on an idle core.",
            "",
            "**(a) Time of one evaluation, 5×5 Walker-v0**",
            "",
            "| protocol | body | env steps | wall | CPU | fitness |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| open-loop (defaults) | {r['body']} | {r['env_steps']} | {r['wall_s']:.1f} s | {r['cpu_s']:.1f} s "
            f"| {r['fitness']:.3f} |"
            for r in ol
        ]
        lines += [
            f"| ppo-short (102,400 steps), extrapolated | biped | 102,400 + 4 × 500 eval | "
            f"{pw['short_extrapolated_s']:.0f} s | {pc['short_extrapolated_s']:.0f} s | |",
            f"| paper (512,000 steps), extrapolated | biped | 512,000 + 20 × 500 eval | "
            f"{pw['paper_extrapolated_s'] / 60:.1f} min | {pc['paper_extrapolated_s'] / 60:.1f} min | |",
            "",
            f"open-loop: median {float(np.median([r['wall_s'] for r in ol])):.1f} s wall, "
            f"{float(np.median([r['cpu_s'] for r in ol])):.1f} s CPU per body. "
            f"PPO rows are extrapolated, not run: a {t['ppo']['probe_steps']:,}-step `ppo-short` run with "
            f"the paper's hyperparameters cost {pc['train_ms_per_step']:.3f} ms CPU per training env step "
            f"(simulation {pc['sim_in_ppo_ms_per_step']:.3f}, learner {pc['learner_ms_per_step']:.3f}) "
            f"and {pc['eval_episode_s']:.2f} s CPU per 500-step deterministic evaluation episode; "
            "total = steps × per-step cost + evaluations × per-episode cost.",
            "",
            "**(b) PPO overhead**: training time per env step ÷ simulation time per step with uniform "
            "random actions on the same body (goal ≤ 1.25)",
            "",
            "| measure | pure sim ms/step (before, after) | PPO training ms/step | overhead | "
            "with the paper's 20 evaluations |",
            "|---|---|---|---|---|",
        ]
        for unit, q in (("CPU", pc), ("wall", pw)):
            lines.append(
                f"| {unit} | {q['sim_random_ms']:.3f} ({q['sim_random_before_ms']:.3f}, "
                f"{q['sim_random_after_ms']:.3f}) | {q['train_ms_per_step']:.3f} | **{q['overhead']:.2f}** | "
                f"{q['overhead_with_eval']:.2f} |"
            )
        lines += [
            "",
            "CPU is the headline: the wall row divides by a pure-simulation time measured at a different "
            "moment of a shared machine (see the before/after spread), so it is only a sanity check. The "
            "learner's share is policy inference during rollouts plus GAE and SGD (sb3, one torch thread).",
            "",
        ]
    s = spearman_summary(out)
    lines += ["**(c) Spearman ρ, open-loop vs ppo-short (102,400 steps) fitness, 5×5 Walker-v0, seed 0**", ""]
    if s is None:
        lines += ["Not run yet.", ""]
    else:
        status = "complete" if s["planned"] is not None and s["n"] >= s["planned"] else (
            f"partial: {s['n']} of {s['planned']} bodies")
        rho = f"**ρ = {s['rho']:.3f}** (Pearson r = {s['pearson']:.3f})" if "rho" in s else "ρ: too few bodies"
        lines += [
            f"{rho}, n = {s['n']} bodies ({status}; {s['errors']} failed evaluations). "
            f"Median wall time per evaluation while 2 ran at once: open-loop {s['wall']['open-loop'] or 0:.1f} s, "
            f"ppo-short {s['wall']['ppo-short'] or 0:.0f} s. Bodies: the 4 samples, mutants of them, random "
            "`sample_body` draws.",
            "",
            "| body (rows joined by /) | kind | open-loop | ppo-short |",
            "|---|---|---|---|",
        ]
        if s["rows"]:
            ol_f = [r["open-loop"] for r in s["rows"]]
            ppo_f = [r["ppo-short"] for r in s["rows"]]
            better = sum(1 for a, b in zip(ol_f, ppo_f, strict=True) if a > b)
            lines[-2:-2] = [
                f"Median fitness: open-loop {float(np.median(ol_f)):.3f} (max {max(ol_f):.3f}), ppo-short "
                f"{float(np.median(ppo_f)):.3f} (max {max(ppo_f):.3f}); open-loop is higher on {better} of "
                f"{len(ol_f)} bodies. ppo-short stays below 0.2 on {sum(1 for f in ppo_f if f < 0.2)} of "
                f"{len(ppo_f)} bodies: sb3's initial Gaussian mean is about 0, below the action bound 0.6, so "
                "the initial deterministic policy holds every actuator at 0.6 (its biped return equals the "
                "constant-0.6 return bit for bit), and 200 updates at the paper's learning rate often do "
                "not get far from it. At this budget ppo-short is a weak reference, so this ρ says little "
                "about how open-loop ranks bodies under the 512k-step `paper` protocol.",
                "",
            ]
        for r in sorted(s["rows"], key=lambda r: -r["ppo-short"]):
            lines.append(f"| `{r['body'].replace(chr(10), '/')}` | {r['kind']} | {r['open-loop']:.3f} | "
                         f"{r['ppo-short']:.3f} |")
        lines.append("")
    return "\n".join(lines)


def write_section(out: Path, results_md: Path = RESULTS_MD) -> None:
    """Replace (or append) this benchmark's section; RESULTS.md is re-read right before writing."""
    from _results import write_section as replace_section  # bench/_results.py, shared by the benchmarks

    replace_section(results_md, SECTION, section_text(out))
    log(f"wrote {SECTION!r} in {results_md}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=["timing", "spearman", "report"])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder for raw results and resume state")
    ap.add_argument("--bodies", type=int, default=18, help="bodies for the Spearman part (>= 16)")
    ap.add_argument("--workers", type=int, default=2, help="evaluation processes for the Spearman part")
    ap.add_argument("--protocols", default="ppo-short,open-loop",
                    help="comma-separated protocols to run in the Spearman part (the correlation needs both)")
    ap.add_argument("--no-write", action="store_true", help="do not touch bench/RESULTS.md")
    args = ap.parse_args(argv)
    if args.part == "timing":
        run_timing(args.out)
    elif args.part == "spearman":
        run_spearman(args.out, args.bodies, args.workers, tuple(args.protocols.split(",")))
    if not args.no_write:
        write_section(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
