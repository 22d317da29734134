"""Benchmark of the fitness protocols on 5×5 Walker bodies: rows for a section of bench/RESULTS.md.

``timing`` measures: (a) wall and CPU time of one ``open-loop`` evaluation (default parameters) on the four
  sample bodies; ``ppo-short`` and ``paper`` are extrapolated from the per-step cost of a 20,480-step
  run of the recipe (512k steps are not run here; the fidelity panel, ``studies/fidelity.py``,
  measures whole ``paper`` runs); (b) PPO overhead = PPO training time per env step ÷ simulation
  time per step with uniform random actions on the same body (measured before and after, averaged),
  for EvoGym 1.0's recipe and, side by side in the same run, for the same code with the action
  offset and both normalisations switched off, so the cost of the offset and normalisation is their
  ratio.  About 4 minutes.

The run appends its rows (``bench/_results.make_row``: ``protocol-time`` per open-loop body,
``protocol-time-extrapolated`` per PPO protocol, ``ppo-overhead`` per recipe and clock) to
``bench/data/protocols.jsonl`` (``--no-write``: not) and its raw results to ``--out``/timing.json;
:func:`report` renders the section "Fitness protocols" of bench/RESULTS.md from the newest run's rows.
How well each cheaper protocol ranks bodies against the full ``paper`` fitness is the fidelity panel's
job (``studies/fidelity.py``).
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import (  # noqa: E402  (bench/_results.py, shared by the benchmarks)
    append_rows,
    make_row,
    newest_run_of,
    rows_table,
    run_stamp,
)
from _results import load_average as load_1min  # noqa: E402

TASK, SIZE, SEED = "Walker-v0", 5, 0
SECTION = "## Fitness protocols (bench/bench_protocols.py)"
DATA = Path(__file__).resolve().parent / "data" / "protocols.jsonl"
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
                           "load_before": load_average(), "load_start": load_1min()}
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
    res["load_end"] = load_1min()
    log(f"PPO: {json.dumps(p, indent=1)}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "timing.json").write_text(json.dumps(res, indent=1))
    return res


# ---------------------------------------------------------------------------------------------
# Rows and the section of bench/RESULTS.md
# ---------------------------------------------------------------------------------------------
OVERHEAD_FIGURES = ("sim_random_ms", "sim_random_before_ms", "sim_random_after_ms", "train_ms_per_step",
                    "sim_in_ppo_ms_per_step", "learner_ms_per_step", "eval_episode_s", "overhead", "overhead_with_eval")
EXTRAPOLATED = {"ppo-short": (201, 102_912, 4, "short_extrapolated_s"), "paper": (1001, 512_512, 20,
                                                                                 "paper_extrapolated_s")}
"""PPO protocol: (updates, training steps, evaluation episodes, the timing result's key)."""


def rows_of(res: dict[str, Any]) -> list[dict]:
    """The rows of one timing run (:func:`run_timing`'s result)."""
    common = {"run": run_stamp(), "load": res.get("load_start"), "load_end": res.get("load_end")}
    where = {"task": TASK, "size": SIZE}
    rows = [make_row("protocol-time", {"protocol": "open-loop", "body": r["body"], **where},
                     {k: r[k] for k in ("env_steps", "wall_s", "cpu_s", "fitness", "n_candidates")}, **common)
            for r in res["open_loop"]]
    recipe = res["ppo_variants"]["evogym1"]
    for proto, (updates, steps, evals, key) in EXTRAPOLATED.items():
        rows.append(make_row("protocol-time-extrapolated",
                             {"protocol": proto, "body": "biped", **where, "updates": updates, "train_steps": steps,
                              "eval_episodes": evals, "probe_steps": recipe["probe_steps"]},
                             {"wall_s": recipe["wall"][key], "cpu_s": recipe["cpu"][key]}, **common))
    for variant, v in res["ppo_variants"].items():
        for unit in ("cpu", "wall"):
            q = v[unit]
            rows.append(make_row("ppo-overhead", {"recipe": variant, "measure": unit, "probe_steps": v["probe_steps"],
                                                  "body": "biped", **where},
                                 {**{k: q[k] for k in OVERHEAD_FIGURES},
                                  "train_over_own_sim": q["train_ms_per_step"] / q["sim_in_ppo_ms_per_step"]},
                                 **common))
    return rows


def _duration(s: float) -> str:
    return f"{s / 60:.1f} min" if s >= 600 else f"{s:.1f} s" if s < 100 else f"{s:.0f} s"


def render(rows: list[dict]) -> str:
    """The section's text from one run's rows."""
    timed = [r for r in rows if r["what"] == "protocol-time"]
    extra = [r for r in rows if r["what"] == "protocol-time-extrapolated"]
    ovh = [r for r in rows if r["what"] == "ppo-overhead"]
    out = ["One core per evaluation (torch 1 thread). Wall times on a shared machine are upper bounds; process CPU "
           "times are not inflated by waiting for a core and are the better estimate of the cost on an idle core.",
           "", "**(a) Time of one evaluation, 5×5 Walker-v0**", ""]

    def protocol(r: dict) -> str:
        p = r["params"]
        if r["what"] == "protocol-time":
            return f"{p['protocol']} (defaults)"
        return f"{p['protocol']} ({p['updates']} updates = {p['train_steps']:,} steps), extrapolated"

    def steps(r: dict) -> str:
        p = r["params"]
        return str(r["figures"]["env_steps"]) if r["what"] == "protocol-time" else \
            f"{p['train_steps']:,} + {p['eval_episodes']} × 500 eval"

    out.append(rows_table(timed + extra, [
        ("protocol", protocol), ("body", lambda r: r["params"]["body"]), ("env steps", steps),
        ("wall", lambda r: _duration(r["figures"]["wall_s"])), ("CPU", lambda r: _duration(r["figures"]["cpu_s"])),
        ("fitness", lambda r: f"{r['figures']['fitness']:.3f}" if "fitness" in r["figures"] else "")]))
    if timed:
        wall, cpu = (float(np.median([r["figures"][k] for r in timed])) for k in ("wall_s", "cpu_s"))
        out += ["", f"open-loop: median of the rows above {wall:.1f} s wall, {cpu:.1f} s CPU per body."]
    base = next((r for r in ovh if (r["params"]["recipe"], r["params"]["measure"]) == ("evogym1", "cpu")), None)
    if base is not None:
        f = base["figures"]
        out[-1] += (f" PPO rows are extrapolated, not run: a {base['params']['probe_steps']:,}-step `ppo-short` run of "
                    f"the `paper` recipe (EvoGym 1.0's) cost {f['train_ms_per_step']:.3f} ms CPU per training env step "
                    f"(simulation {f['sim_in_ppo_ms_per_step']:.3f}, learner {f['learner_ms_per_step']:.3f}) and "
                    f"{f['eval_episode_s']:.2f} s CPU per 500-step deterministic evaluation episode; total = steps × "
                    "per-step cost + evaluations × per-episode cost.")
    if ovh:
        out += ["", "**(b) PPO overhead**: training time per env step ÷ simulation time per step with uniform random "
                "actions on the same body (goal ≤ 1.25), for the recipe and, in the same run, for the same code "
                "without the +1 offset and the observation/reward normalisation", "",
                rows_table(ovh, [
                    ("recipe", lambda r: r["params"]["recipe"]),
                    ("measure", lambda r: "CPU" if r["params"]["measure"] == "cpu" else "wall"),
                    ("pure sim ms/step (before, after)",
                     lambda r: f"{r['figures']['sim_random_ms']:.3f} ({r['figures']['sim_random_before_ms']:.3f}, "
                               f"{r['figures']['sim_random_after_ms']:.3f})"),
                    ("PPO training ms/step", lambda r: f"{r['figures']['train_ms_per_step']:.3f}"),
                    ("learner ms/step", lambda r: f"{r['figures']['learner_ms_per_step']:.3f}"),
                    ("overhead", lambda r: f"**{r['figures']['overhead']:.2f}**"),
                    ("with the paper's 20 evaluations", lambda r: f"{r['figures']['overhead_with_eval']:.2f}"),
                    ("vs the run's own simulation", lambda r: f"{r['figures']['train_over_own_sim']:.2f}")])]
        cpu = {r["params"]["recipe"]: r["figures"]["train_ms_per_step"] for r in ovh if r["params"]["measure"] == "cpu"}
        if {"evogym1", "no offset, no normalisation"} <= set(cpu):
            share = (cpu["evogym1"] / cpu["no offset, no normalisation"] - 1) * 100
            out += ["", f"The offset and the normalisation cost **{share:+.1f} %** CPU per training step (recipe ÷ "
                        "the same code without them)."]
        out += ["", "CPU is the headline: the wall rows divide by a pure-simulation time measured at a different "
                "moment of a shared machine (see the before/after spread), so they are only a sanity check. The "
                "learner is policy inference during rollouts, the normaliser, GAE and SGD (torch, one thread). The "
                "last column divides by the simulation time inside the same PPO run: a policy's actions make the "
                "simulator slower per step than uniform random actions do, which the 'overhead' column charges to "
                "PPO. On a loaded 2-vCPU machine even CPU seconds inflate when the sibling hyperthread is busy, so "
                "differences of a few per cent between the rows are noise."]
    out += ["", "**(c) Rank agreement with the full `paper` fitness**: the fidelity panel "
                "(`studies/fidelity.py`)."]
    return "\n".join(out)


def report() -> str:
    """The body of the section "Fitness protocols" of bench/RESULTS.md, from the newest run's rows."""
    rows, line = newest_run_of(DATA)
    return f"{line}\n\n{render(rows)}" if rows else line


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=["timing"])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder for the raw results (timing.json)")
    ap.add_argument("--no-write", action="store_true", help=f"append no rows to {DATA.name}")
    args = ap.parse_args(argv)
    rows = rows_of(run_timing(args.out))
    print(render(rows))
    if not args.no_write:
        append_rows(DATA, rows)
        log(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")
    return 0


if __name__ == "__main__":
    sys.exit(main())
