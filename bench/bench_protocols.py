"""Benchmark of the fitness protocols on 5×5 Walker bodies; writes a section of bench/RESULTS.md.

Parts (sub-commands):

- ``timing``: (a) wall and CPU time of one ``open-loop`` evaluation (default parameters) on the four
  sample bodies; ``ppo-short`` and ``paper`` are extrapolated from the per-step cost of a 20,480-step
  run of the recipe (512k steps are not run here; the fidelity panel, ``studies/fidelity.py``,
  measures whole ``paper`` runs); (b) PPO overhead = PPO training time per env step ÷ simulation
  time per step with uniform random actions on the same body (measured before and after, averaged),
  for EvoGym 1.0's recipe and, side by side in the same run, for the same code with the action
  offset and both normalisations switched off, so the cost of the offset and normalisation is their
  ratio.  About 4 minutes.
- ``report``: (re)write the section from whatever results exist.

How well each cheaper protocol ranks bodies against the full ``paper`` fitness is the fidelity
panel's job (``studies/fidelity.py``).  The section is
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
    from autorobotist.tasks.envs import make_env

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


PPO_VARIANTS: dict[str, dict[str, Any]] = {
    "evogym1": {},
    "no offset, no normalisation": {"action_offset": 0.0, "normalize_observations": False,
                                    "normalize_rewards": False},
}
"""The recipe, and the same code without what EvoGym 1.0 added to plain PPO (for the cost of those)."""


def _ppo_costs(d: dict[str, Any], sim_before: tuple[float, float], sim_after: tuple[float, float]) -> dict[str, Any]:
    """Per-step costs of one PPO probe run (``details``), wall and CPU, against pure-simulation times."""
    n, n_eval = d["env_steps"], len(d["eval_curve"])
    p: dict[str, Any] = {"probe_steps": n}
    for unit, key_total, key_sim, key_eval, idx in (
        ("wall", "wall_s", "sim_s", "eval_s", 0),
        ("cpu", "cpu_s", "sim_cpu_s", "eval_cpu_s", 1),
    ):
        sim_random = (sim_before[idx] + sim_after[idx]) / 2
        train = (d[key_total] - d[key_eval]) / n
        eval_episode = d[key_eval] / n_eval
        paper = 512_512 * train + 20 * eval_episode
        p[unit] = {
            "sim_random_ms": sim_random * 1e3,
            "sim_random_before_ms": sim_before[idx] * 1e3,
            "sim_random_after_ms": sim_after[idx] * 1e3,
            "train_ms_per_step": train * 1e3,
            "sim_in_ppo_ms_per_step": d[key_sim] / n * 1e3,
            "learner_ms_per_step": (d[key_total] - d[key_sim] - d[key_eval]) / n * 1e3,
            "eval_episode_s": eval_episode,
            "overhead": train / sim_random,
            "overhead_with_eval": paper / (512_512 * sim_random),
            "paper_extrapolated_s": paper,
            "short_extrapolated_s": 102_912 * train + 4 * eval_episode,
        }
    return p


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
    res["ppo_variants"] = {}
    for variant, extra in PPO_VARIANTS.items():
        sim_before = sim_seconds_per_step(body)
        o = make_protocol("ppo-short", {"total_timesteps": PPO_PROBE_STEPS, **extra}).evaluate(body, TASK, SIZE, SEED)
        sim_after = sim_seconds_per_step(body)
        res["ppo_variants"][variant] = _ppo_costs(o.details, sim_before, sim_after)
        log(f"PPO {variant}: {json.dumps(res['ppo_variants'][variant], indent=1)}")
    p = res["ppo_variants"]["evogym1"]
    res["ppo"] = p
    res["load_after"] = load_average()
    log(f"PPO: {json.dumps(p, indent=1)}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "timing.json").write_text(json.dumps(res, indent=1))
    return res


# ---------------------------------------------------------------------------------------------
# RESULTS.md section
# ---------------------------------------------------------------------------------------------
def section_text(out: Path) -> str:
    """The section's body (without its ``## `` heading) from the raw results in ``out``."""
    lines: list[str] = []
    timing_file = out / "timing.json"
    if timing_file.exists():
        t = json.loads(timing_file.read_text())
        variants = t.get("ppo_variants") or {"evogym1": t["ppo"]}
        pw, pc = variants["evogym1"]["wall"], variants["evogym1"]["cpu"]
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
            f"| ppo-short (201 updates = 102,912 steps), extrapolated | biped | 102,912 + 4 × 500 eval | "
            f"{pw['short_extrapolated_s']:.0f} s | {pc['short_extrapolated_s']:.0f} s | |",
            f"| paper (1001 updates = 512,512 steps), extrapolated | biped | 512,512 + 20 × 500 eval | "
            f"{pw['paper_extrapolated_s'] / 60:.1f} min | {pc['paper_extrapolated_s'] / 60:.1f} min | |",
            "",
            f"open-loop: median {float(np.median([r['wall_s'] for r in ol])):.1f} s wall, "
            f"{float(np.median([r['cpu_s'] for r in ol])):.1f} s CPU per body. "
            f"PPO rows are extrapolated, not run: a {variants['evogym1']['probe_steps']:,}-step `ppo-short` run "
            f"of the `paper` recipe (EvoGym 1.0's, version 2) cost {pc['train_ms_per_step']:.3f} ms CPU per "
            "training env step "
            f"(simulation {pc['sim_in_ppo_ms_per_step']:.3f}, learner {pc['learner_ms_per_step']:.3f}) "
            f"and {pc['eval_episode_s']:.2f} s CPU per 500-step deterministic evaluation episode; "
            "total = steps × per-step cost + evaluations × per-episode cost.",
            "",
            "**(b) PPO overhead**: training time per env step ÷ simulation time per step with uniform "
            "random actions on the same body (goal ≤ 1.25), for the recipe and, in the same run, for the same "
            "code without the +1 offset and the observation/reward normalisation",
            "",
            "| recipe | measure | pure sim ms/step (before, after) | PPO training ms/step | learner ms/step "
            "| overhead | with the paper's 20 evaluations | vs the run's own simulation |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for variant, v in variants.items():
            for unit in ("cpu", "wall"):
                q = v[unit]
                lines.append(
                    f"| {variant} | {unit.upper() if unit == 'cpu' else unit} | {q['sim_random_ms']:.3f} "
                    f"({q['sim_random_before_ms']:.3f}, {q['sim_random_after_ms']:.3f}) | {q['train_ms_per_step']:.3f} "
                    f"| {q['learner_ms_per_step']:.3f} | **{q['overhead']:.2f}** | {q['overhead_with_eval']:.2f} "
                    f"| {q['train_ms_per_step'] / q['sim_in_ppo_ms_per_step']:.2f} |"
                )
        if len(variants) > 1:
            base = variants["no offset, no normalisation"]["cpu"]["train_ms_per_step"]
            extra = (pc["train_ms_per_step"] / base - 1) * 100
            lines += ["", f"The offset and the normalisation cost **{extra:+.1f} %** CPU per training step "
                      "(recipe ÷ the same code without them)."]
        lines += [
            "",
            "CPU is the headline: the wall rows divide by a pure-simulation time measured at a different "
            "moment of a shared machine (see the before/after spread), so they are only a sanity check. The "
            "learner is policy inference during rollouts, the normaliser, GAE and SGD (torch, one thread). "
            "The last column divides by the simulation time inside the same PPO run: a policy's actions make "
            "the simulator slower per step than uniform random actions do, which the 'overhead' column "
            "charges to PPO. On a loaded 2-vCPU machine (load 5-7 here) even CPU seconds inflate when the "
            "sibling hyperthread is busy, so differences of a few per cent between the rows are noise.",
            "",
        ]
    lines += ["**(c) Rank agreement with the full `paper` fitness**: see the fidelity panel "
              "(`studies/fidelity.py`, section *Fidelity panel* of `studies/RESULTS.md`). The ρ = 0.003 (open-loop vs "
              "ppo-short, n = 18) reported here before was measured against PPO version 1 (sb3 defaults, no "
              "action offset, no normalisation: most bodies never left the fully contracted start) and is "
              "withdrawn with that recipe.", ""]
    return "\n".join(lines)


def write_section(out: Path, results_md: Path = RESULTS_MD) -> None:
    """Replace (or append) this benchmark's section; RESULTS.md is re-read right before writing."""
    from _results import write_section as replace_section  # bench/_results.py, shared by the benchmarks

    replace_section(results_md, SECTION, section_text(out))
    log(f"wrote {SECTION!r} in {results_md}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=["timing", "report"])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder for raw results and resume state")
    ap.add_argument("--no-write", action="store_true", help="do not touch bench/RESULTS.md")
    args = ap.parse_args(argv)
    if args.part == "timing":
        run_timing(args.out)
    if not args.no_write:
        write_section(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
