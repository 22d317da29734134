"""The fidelity panel: what every cheaper fitness protocol preserves of the full ``paper`` PPO fitness.

A fixed, seeded panel of 5×5 bodies on three tasks (Walker-v0, Carrier-v0, Pusher-v0), six per task:
two sample bodies, two GA mutants of samples (EvoGym mutation, rate 0.2) and two random bodies
(:func:`panel`).  Every body runs

- ``paper`` (EvoGym 1.0's PPO, 1001 updates, seed 0) with its whole evaluation curve (every 50
  updates), so the 64k / 128k / 256k-step prefixes come for free (the best evaluation after at most
  that many training steps);
- ``open-loop`` (default parameters, seed 0);
- ``ppo-short`` (102,400 steps): with the default learning-rate schedule a ``ppo-short`` run is bit
  for bit the first 201 updates of the ``paper`` run (tested in ``tests/evaluation/test_ppo.py``), so
  its fitness is read off the ``paper`` curve (evaluations j ≤ 200); ``--verify-short K`` also runs it
  for real on the first K bodies and the report checks the two agree exactly;
- ``paper`` with a second seed (1) on every body (the first two of each task first), to show seed noise:
  the seed-0 vs seed-1 ρ per task is the ceiling any cheaper fidelity can reach against one seed.

Each finished evaluation is appended as one JSON line to ``bench/data/fidelity-panel.jsonl`` (body,
task, protocol, its parameters, seed, fitness, curve, CPU and wall time, the library and simulator
versions, the machine); a rerun skips what is there, so an interrupted panel resumes and later work
reuses it.  ``report`` writes the ρ / top-3 table and the fitness levels into bench/RESULTS.md
(``## Fidelity panel (bench/bench_fidelity.py)``) from whatever is there, stating n.

    nohup nice -n 10 .venv/bin/python bench/bench_fidelity.py run --workers 2 >> /tmp/fidelity.log 2>&1 &
    .venv/bin/python bench/bench_fidelity.py report

About 18 × 20 CPU-minutes of ``paper`` on the stock simulator (half or less on the patched one).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", category=UserWarning)
warnings.filterwarnings("ignore", category=DeprecationWarning)
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import cpu_model, machine_line, read_jsonl, spearman, spearman_p_exact, write_section  # noqa: E402

from autorobotist.design.body import Body  # noqa: E402
from autorobotist.design.ops import mutate, sample_body, upsample  # noqa: E402
from autorobotist.design.samples import sample  # noqa: E402
from autorobotist.evaluation.protocols import make_protocol  # noqa: E402

TASKS = ("Walker-v0", "Carrier-v0", "Pusher-v0")
"""The first panel's tasks (5×5), in the order their bodies were drawn: their 57 results must never change."""
NEW_TASKS = ("BridgeWalker-v0", "Balancer-v0", "Climber-v0", "Jumper-v0")
"""The four 5×5 tasks added by issue 19 (their own seeded generator, so the first panel is untouched)."""
LARGE_TASKS = ("Walker-v0", "Carrier-v0")
"""The tasks run at 10×10 (issue 19): upsampled samples, their mutants and random 10×10 bodies."""
SIZE = 5
LARGE = 10
PER_TASK = 6
PANEL_SEED = 2026
SAMPLES = {
    "Walker-v0": ("biped", "tripod"), "Carrier-v0": ("block", "biped"), "Pusher-v0": ("crawler", "biped"),
    "BridgeWalker-v0": ("biped", "tripod"), "Balancer-v0": ("block", "tripod"),
    "Climber-v0": ("block", "crawler"), "Jumper-v0": ("block", "biped"),
}
"""The two sample bodies of each task's panel (10×10: the same samples tiled 2×2)."""
SECOND_SEED_PER_TASK = 6
"""Bodies per task that also run `paper` with seed 1 (all six: the seed-to-seed ρ is the noise ceiling)."""
VERIFY_SHORT = 3
PREFIXES = (("64k", 64_000), ("128k", 128_000), ("256k", 256_000))
SHORT_STEPS = 102_400
PAPER_GA_MAX = {
    ("Walker-v0", 5): 9.54, ("BridgeWalker-v0", 5): 3.65, ("Balancer-v0", 5): 0.13, ("Carrier-v0", 5): 6.40,
    ("Climber-v0", 5): 0.57, ("Jumper-v0", 5): 5.58, ("Pusher-v0", 5): 8.45,
    ("Walker-v0", 10): 9.31, ("BridgeWalker-v0", 10): 2.46, ("Balancer-v0", 10): 0.09, ("Carrier-v0", 10): 1.38,
    ("Climber-v0", 10): 0.63, ("Jumper-v0", 10): 5.94, ("Pusher-v0", 10): 8.47,
}
"""The paper's GA maxima, for scale ('paper' PPO fitness, EvoGym 1.0 environments): 5×5 from its Table
"5×5 cold-start skill discovery" (GA column, budget 250–750 evaluations by task), 10×10 from its Table
"10×10 cross-scale transfer" (GA, full search, 1,000 evaluations)."""
WALKER_TRACK_END = 10.5
"""5×5 Walker-v0 runs that reach the end of the track all score 10.56–10.58 (seeds 0 and 1): a body at or
above this is capped, and its rank among capped bodies is noise."""
DATA = Path(__file__).resolve().parent / "data" / "fidelity-panel.jsonl"
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
SECTION = "## Fidelity panel (bench/bench_fidelity.py)"


def log(msg: str) -> None:
    print(f"[{dt.datetime.now().strftime('%H:%M:%S')}] {msg}", flush=True)


# ---------------------------------------------------------------------------------------------
# The panel
# ---------------------------------------------------------------------------------------------
def _group(tasks: tuple[str, ...], size: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Per task 2 samples (tiled 2×2 at 10×10), 2 mutants of them (rate 0.2), 2 random bodies, from ``rng``."""
    out: list[dict[str, Any]] = []
    for task in tasks:
        def base(k: str) -> Body:
            return sample(k) if size == SIZE else upsample(sample(k), size // SIZE)

        bodies: list[tuple[str, str, Body]] = [(f"sample:{k}", "sample", base(k)) for k in SAMPLES[task]]
        seen = {b.hash for _, _, b in bodies}
        for k in SAMPLES[task]:
            child = mutate(base(k), rng, rate=0.2, exclude=seen)
            bodies.append((f"mutant:{k}", "mutant", child))
            seen.add(child.hash)
        while len(bodies) < PER_TASK:
            b = sample_body(size, rng)
            if b.hash not in seen:
                bodies.append((f"random:{len(bodies) - 3}", "random", b))
                seen.add(b.hash)
        out += [{"task": task, "size": size, "name": n, "kind": kind, "body": b} for n, kind, b in bodies]
    return out


def panel() -> list[dict[str, Any]]:
    """``[{task, size, name, kind, body}]``: per task 2 samples, 2 mutants of samples, 2 random bodies.

    Three seeded groups, each with its own generator so that adding one never changes another: the
    first panel (Walker, Carrier, Pusher at 5×5, ``default_rng(2026)``, drawn exactly as before), the
    four further 5×5 tasks (``default_rng([2026, 5])``) and the 10×10 tasks (``default_rng([2026, 10])``).
    """
    return (_group(TASKS, SIZE, np.random.default_rng(PANEL_SEED))
            + _group(NEW_TASKS, SIZE, np.random.default_rng([PANEL_SEED, SIZE]))
            + _group(LARGE_TASKS, LARGE, np.random.default_rng([PANEL_SEED, LARGE])))


Job = tuple[dict[str, Any], str, dict[str, Any], int]


def planned_jobs(verify_short: int) -> list[Job]:
    """(panel entry, protocol, params, seed) in the order they run, cheapest results first.

    The first panel exactly as before (open-loop, ``paper`` seed 0 interleaved across tasks, the
    ``ppo-short`` checks, seed 1); then for the issue-19 bodies: open-loop for all (5×5, then 10×10),
    ``paper`` seed 0 on Balancer, Climber, Jumper, then BridgeWalker (about 3× dearer), then 10×10,
    then seed 1 in the same order.  Within a step the tasks are interleaved so n grows evenly.
    """
    entries = panel()

    def interleave(tasks: tuple[str, ...], size: int) -> list[dict[str, Any]]:
        by_task = {t: [e for e in entries if e["task"] == t and e["size"] == size] for t in tasks}
        return [by_task[t][i] for i in range(PER_TASK) for t in tasks]

    first = interleave(TASKS, SIZE)
    paper = make_protocol("paper").params()
    open_loop = make_protocol("open-loop").params()
    jobs: list[Job] = [(e, "open-loop", open_loop, 0) for e in first]
    jobs += [(e, "paper", paper, 0) for e in first]
    jobs += [(e, "ppo-short", make_protocol("ppo-short").params(), 0) for e in first[:verify_short]]
    jobs += [(e, "paper", paper, 1) for e in first[: SECOND_SEED_PER_TASK * len(TASKS)]]
    cheap5 = interleave(("Balancer-v0", "Climber-v0", "Jumper-v0"), SIZE)
    bridge = interleave(("BridgeWalker-v0",), SIZE)
    large = interleave(LARGE_TASKS, LARGE)
    jobs += [(e, "open-loop", open_loop, 0) for e in interleave(NEW_TASKS, SIZE) + large]
    for seed in (0, 1):
        jobs += [(e, "paper", paper, seed) for e in cheap5 + bridge + large]
    return jobs


def _key(body_hash: str, task: str, size: int, protocol: str, params: dict[str, Any], seed: int) -> str:
    return json.dumps([body_hash, task, size, protocol, params, seed], sort_keys=True)


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------
def run(workers: int, verify_short: int, limit: int | None) -> None:
    from autorobotist.evaluation.engine import PoolExecutor
    from autorobotist.evaluation.types import EvalJob

    DATA.parent.mkdir(parents=True, exist_ok=True)
    done = {_key(r["hash"], r["task"], r.get("size", SIZE), r["protocol"], r["params"], r["seed"])
            for r in read_jsonl(DATA) if r.get("fitness") is not None}
    todo = [(e, p, prm, s) for e, p, prm, s in planned_jobs(verify_short)
            if _key(e["body"].hash, e["task"], e["size"], p, prm, s) not in done]
    if limit is not None:
        todo = todo[:limit]
    entries = {(e["body"].hash, e["task"], e["size"]): e for e, *_ in todo}
    jobs = [EvalJob(e["body"], e["task"], e["size"], p, prm, seed=s) for e, p, prm, s in todo]
    log(f"{len(jobs)} evaluations to run ({len(done)} done before), {workers} workers")
    t0 = time.perf_counter()
    with PoolExecutor(workers) as pool:
        for k, (_, r) in enumerate(pool.run(jobs), 1):
            e = entries[(r.job.body.hash, r.job.task, r.job.size)]
            d = r.details
            row = {
                "task": r.job.task, "size": r.job.size, "name": e["name"], "kind": e["kind"], "hash": r.job.body.hash,
                "body": r.job.body.to_text(), "protocol": r.job.protocol, "params": r.job.protocol_params,
                "seed": r.job.seed, "fitness": r.fitness, "error": r.error, "wall_s": round(r.wall_s, 2),
                "cpu_s": d.get("cpu_s"), "sim_cpu_s": d.get("sim_cpu_s"), "env_steps": d.get("env_steps"),
                "eval_curve": d.get("eval_curve"), "best_update": d.get("best_update"),
                "versions": d.get("versions"), "cpu": cpu_model(), "date": dt.datetime.now(dt.UTC).isoformat(),
            }
            with DATA.open("a") as fh:  # one line per finished evaluation, flushed at once
                fh.write(json.dumps(row) + "\n")
            fit = "error: " + str(r.error) if r.fitness is None else f"{r.fitness:.3f}"
            log(f"{k}/{len(jobs)} {r.job.protocol} seed {r.job.seed} {r.job.task} {r.job.size}x{r.job.size} "
                f"{e['name']}: {fit} "
                f"in {r.wall_s:.0f} s; elapsed {time.perf_counter() - t0:.0f} s")
    log("done")


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def prefix_fitness(curve: list[list[float]], steps: int, steps_per_update: int = 512) -> float | None:
    """Best evaluation after at most ``steps`` training steps (the evaluation after update j follows
    (j + 1) × 512 steps); None if none happened by then."""
    vals = [ret for j, ret in curve if (j + 1) * steps_per_update <= steps]
    return max(vals) if vals else None


def _top3(cheap: dict[str, float], full: dict[str, float]) -> float:
    def top(d: dict[str, float]) -> set[str]:
        return set(sorted(d, key=lambda h: -d[h])[:3])

    return len(top(cheap) & top(full)) / 3.0


SEED_ROW = "`paper` seed 1 (same budget: seed noise)"
"""The ρ table's row of the full protocol with another seed: how far one seed's ranking reproduces."""


def summary() -> dict[str, Any]:
    rows = [r for r in read_jsonl(DATA) if r.get("fitness") is not None]
    full = {(r["task"], r["hash"]): r for r in rows if r["protocol"] == "paper" and r["seed"] == 0}
    out: dict[str, Any] = {"n_rows": len(rows), "tasks": {}}
    for task in TASKS:
        f = {h: r["fitness"] for (t, h), r in full.items() if t == task}
        cheaper: dict[str, dict[str, float]] = {}
        for label, steps in (*PREFIXES, ("ppo-short (102k)", SHORT_STEPS + 512)):
            vals = {h: prefix_fitness(r["eval_curve"], steps) for (t, h), r in full.items() if t == task}
            cheaper[label] = {h: v for h, v in vals.items() if v is not None}
        cheaper["open-loop"] = {r["hash"]: r["fitness"] for r in rows
                                if r["task"] == task and r["protocol"] == "open-loop" and r["hash"] in f}
        cheaper[SEED_ROW] = {r["hash"]: r["fitness"] for r in rows
                             if r["task"] == task and r["protocol"] == "paper" and r["seed"] == 1 and r["hash"] in f}
        s1 = cheaper[SEED_ROW]
        mean2 = {h: (f[h] + s1[h]) / 2.0 for h in f if h in s1}  # the two-seed mean: a less noisy reference
        stats = {}
        for label, vals in cheaper.items():
            common = sorted(set(vals) & set(f))
            both = sorted(set(vals) & set(mean2))
            stats[label] = {
                "rho2": spearman([vals[h] for h in both], [mean2[h] for h in both])
                if len(both) >= 3 and label != SEED_ROW else None,
                "n": len(common),
                "rho": spearman([vals[h] for h in common], [f[h] for h in common]) if len(common) >= 3 else None,
                "p": spearman_p_exact([vals[h] for h in common], [f[h] for h in common])
                if 3 <= len(common) <= 8 else None,
                "top3": _top3({h: vals[h] for h in common}, {h: f[h] for h in common}) if len(common) >= 4 else None,
            }
        levels = {"paper": sorted(f.values(), reverse=True),
                  "open-loop": sorted(cheaper["open-loop"].values(), reverse=True)}
        second = {(r["hash"]): r["fitness"] for r in rows
                  if r["task"] == task and r["protocol"] == "paper" and r["seed"] == 1 and r["hash"] in f}
        out["tasks"][task] = {"n_full": len(f), "stats": stats, "levels": levels,
                              "seed_pairs": [(f[h], second[h]) for h in sorted(second)]}
    # ppo-short run for real vs read off the paper curve
    checks = []
    for r in rows:
        if r["protocol"] == "ppo-short" and (r["task"], r["hash"]) in full:
            derived = prefix_fitness(full[(r["task"], r["hash"])]["eval_curve"], SHORT_STEPS + 512)
            checks.append((r["fitness"], derived))
    out["short_checks"] = checks
    cpu = [r["cpu_s"] for r in rows if r["protocol"] == "paper" and r.get("cpu_s")]
    out["paper_cpu_min"] = (float(np.median(cpu)) / 60.0, len(cpu)) if cpu else None
    out["simulators"] = sorted({str((r.get("versions") or {}).get("simulator", "stock (unrecorded)"))
                                for r in rows})
    return out


def _fmt(x: float | None, nd: int = 2) -> str:
    return "—" if x is None or x != x else f"{x:.{nd}f}"


def report() -> str:
    s = summary()
    planned = len(planned_jobs(VERIFY_SHORT))
    lines = [
        f"{machine_line()}.",
        "",
        f"Data: `bench/data/fidelity-panel.jsonl`, {s['n_rows']} finished evaluations of {planned} planned "
        f"({len(TASKS)} tasks × {PER_TASK} bodies, 5×5: 2 samples, 2 GA mutants, 2 random per task). Reference: "
        "the full `paper` protocol (EvoGym 1.0's PPO, 1001 updates = 512,512 steps, seed 0). Simulator builds: "
        f"{', '.join(s['simulators']) or '—'}. Prefixes are the best `paper` evaluation after at most that many "
        "training steps; `ppo-short (102k)` is read off the same curve (exact, see below); `open-loop` is the "
        "open-loop protocol (no learning, default parameters). n = bodies with both numbers; ρ needs n ≥ 3, "
        "top-3 agreement (shared members of the two top-3 sets / 3) n ≥ 4; p is the exact permutation p-value "
        "of ρ (all n! orders; at n = 6, ρ ≥ 0.89 is needed for p < 0.05, so read single rows with care). The "
        "simulator builds are bit-identical (tests/evaluation/test_simulator.py): results mix freely. The last "
        "column ranks against the mean of the seed-0 and seed-1 `paper` fitness, a less noisy reference (the "
        "prefixes and ppo-short share seed 0's noise, so the first ρ flatters them).",
        "",
        "| task | cheaper fidelity | n | Spearman ρ vs full `paper` | exact p (two-sided) | top-3 agreement | "
        "ρ vs 2-seed mean |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for task, t in s["tasks"].items():
        for label, st in t["stats"].items():
            lines.append(f"| {task} | {label} | {st['n']} | {_fmt(st['rho'])} | {_fmt(st['p'], 3)} | "
                         f"{_fmt(st['top3'])} | {_fmt(st['rho2'])} |")
    labels = list(next(iter(s["tasks"].values()))["stats"]) if s["tasks"] else []

    def mean_over_tasks(label: str, key: str) -> str:
        vals = [t["stats"][label][key] for t in s["tasks"].values() if t["stats"][label][key] is not None]
        return _fmt(float(np.mean(vals))) if len(vals) == len(s["tasks"]) else "—"

    lines += ["", "Mean over the three tasks, ρ vs seed 0 / vs the 2-seed mean: " + "; ".join(
        f"{label} {mean_over_tasks(label, 'rho')} / {mean_over_tasks(label, 'rho2')}" for label in labels) + "."]
    lines += ["", "Fitness levels reached (best first), next to the paper's Table 1 GA maximum for scale (the best "
              "body of the paper's whole GA search, trained on EvoGym 1.0's environments; ours are EvoGym 2.0's). "
              "† marks a panel body above it:", "",
              "| task | full `paper` (seed 0) | `open-loop` (not PPO) | paper GA max |", "|---|---|---|---:|"]
    for task, t in s["tasks"].items():
        lv = t["levels"]
        ga = PAPER_GA_MAX.get(task, float("inf"))
        lines.append(f"| {task} | {', '.join(_fmt(x) + ('†' if x > ga else '') for x in lv['paper']) or '—'} | "
                     f"{', '.join(_fmt(x) for x in lv['open-loop']) or '—'} | {PAPER_GA_MAX.get(task, '—')} |")
    pairs = [(task, a, b) for task, t in s["tasks"].items() for a, b in t["seed_pairs"]]
    lines += ["", "Seed noise (`paper`, seed 0 / seed 1, same body): " +
              ("; ".join(f"{task} " + ", ".join(f"{_fmt(a)} / {_fmt(b)}" for tt, a, b in pairs if tt == task)
                         for task in TASKS if any(tt == task for tt, _, _ in pairs)) if pairs else "not yet run") + "."]
    if pairs:
        rel = [abs(a - b) / max(abs(a), abs(b)) for _, a, b in pairs if max(abs(a), abs(b)) > 0]
        lines.append(f"Relative seed-to-seed difference |f0 − f1| / max(|f0|, |f1|): median {np.median(rel):.2f}, "
                     f"max {max(rel):.2f} (n = {len(rel)} bodies).")
    if s["short_checks"]:
        exact = sum(1 for a, b in s["short_checks"] if a == b)
        lines.append(f"`ppo-short` run for real vs read off the `paper` curve: {exact} of {len(s['short_checks'])} "
                     "identical bit for bit.")
    if s["paper_cpu_min"]:
        med, n = s["paper_cpu_min"]
        lines.append(f"`paper` cost: median {med:.1f} CPU-minutes per body (n = {n}, nice'd, 2 workers on 2 cores "
                     "shared with other work).")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--verify-short", type=int, default=VERIFY_SHORT,
                   help="run ppo-short for real on the first K bodies")
    r.add_argument("--limit", type=int, default=None, help="run at most this many evaluations")
    sub.add_parser("report")
    sub.add_parser("list")
    args = ap.parse_args()
    if args.cmd == "run":
        run(args.workers, args.verify_short, args.limit)
    if args.cmd == "list":
        for e, p, _, s in planned_jobs(VERIFY_SHORT):
            print(e["task"], f"{e['size']}x{e['size']}", e["name"], e["body"].hash, p, s)
        return
    text = report()
    write_section(RESULTS, SECTION, text)
    print(text)


if __name__ == "__main__":
    main()
