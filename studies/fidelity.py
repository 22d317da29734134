"""The fidelity panel: what every cheaper fitness protocol preserves of the full ``paper`` PPO fitness.

A fixed, seeded panel (:func:`panel`), six bodies per task cell: two sample bodies, two GA mutants of
them (EvoGym mutation, rate 0.2) and two random bodies.  The cells: all seven tasks at 5×5 (the first
panel, Walker-v0, Carrier-v0 and Pusher-v0, plus BridgeWalker-v0, Balancer-v0, Climber-v0 and
Jumper-v0) and Walker-v0 and Carrier-v0 at 10×10 (samples tiled 2×2).  Every body runs

- ``open-loop`` (default parameters, seed 0);
- ``paper`` (EvoGym 1.0's PPO, 1001 updates, seed 0) with its whole evaluation curve (every 50
  updates), so the 64k / 128k / 256k-step prefixes come for free (the best evaluation after at most
  that many training steps);
- ``paper`` with a second seed (1), to show seed noise: the seed-0 vs seed-1 ρ per task is what a
  second full run reproduces (the seed ceiling);
- on the first panel only, ``ppo-short`` (102,400 steps) for real on 3 bodies: with the default
  learning-rate schedule it is bit for bit the first 201 updates of the ``paper`` run
  (``tests/evaluation/test_ppo.py``), so elsewhere its fitness is read off the ``paper`` curve.

The queue runs cheapest results first (:func:`planned_jobs`): open-loop for every new body, ``paper``
seed 0 on Balancer, Climber, Jumper (one task after another), then BridgeWalker, then 10×10 (Walker,
then Carrier), then seed 1 in the same order.
Each finished evaluation is appended as one row (bench/_results.py's shared format, ``what``
``protocol-evaluation``) to ``studies/data/fidelity-panel.jsonl``: params body, task, size, protocol, its
parameters (``protocol_params``), seed; figures fitness, error, curve, CPU and wall time, environment steps;
the commit, CPU model, load and time of the evaluation, and next to them the library and simulator
versions.  A rerun skips what is there, so an interrupted panel resumes (an
evaluation killed in flight is simply redone).  ``report`` writes studies/RESULTS.md's section
``## Fidelity panel (studies/fidelity.py)`` from whatever is there, stating n per task and what is
missing: per-task and pooled ρ with exact / permutation p and bootstrap intervals, the seed ceiling,
prefixes against open-loop, open-loop screening of a 25-body generation, fitness levels.

    PYTHONPATH=src nohup nice -n 19 .venv/bin/python studies/fidelity.py run --workers 2 \
        >> /tmp/fidelity-panel.log 2>&1 &
    PYTHONPATH=src .venv/bin/python studies/fidelity.py report

``paper`` costs about 6 CPU-minutes per 5×5 body on the patched simulator (BridgeWalker about 20,
10×10 12–28).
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
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # the shared _results
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import (  # noqa: E402
    append_row,
    bootstrap_ci,
    flat_row,
    make_row,
    pooled_permutation_p,
    pooled_spearman,
    read_jsonl,
    screen_gaussian,
    screen_resample,
    spearman,
    spearman_p_exact,
    write_section,
)

from autorobotist.design.body import Body  # noqa: E402
from autorobotist.design.ops import mutate, sample_body, upsample  # noqa: E402
from autorobotist.design.samples import sample  # noqa: E402
from autorobotist.evaluation.protocols import make_protocol  # noqa: E402

TASKS = ("Walker-v0", "Carrier-v0", "Pusher-v0")
"""The first panel's tasks (5×5), in the order their bodies were drawn: their 57 results must never change."""
NEW_TASKS = ("BridgeWalker-v0", "Balancer-v0", "Climber-v0", "Jumper-v0")
"""The four 5×5 tasks beyond the first panel (their own seeded generator, so the first panel is untouched)."""
LARGE_TASKS = ("Walker-v0", "Carrier-v0")
"""The tasks run at 10×10: upsampled samples, their mutants and random 10×10 bodies."""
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
WHAT = "protocol-evaluation"
"""What every row of :data:`DATA` measured (its ``what``)."""
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
SECTION = "## Fidelity panel (studies/fidelity.py)"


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
    then seed 1 in the same order.  Open-loop is interleaved across tasks; the full runs go one task at a
    time, so that each task reaches n ≥ 5 (where a conclusion is possible) before the next starts.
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
    # full runs one task after another, so that tasks reach a decidable n (≥ 5) one by one
    cheap5 = [e for t in ("Balancer-v0", "Climber-v0", "Jumper-v0") for e in interleave((t,), SIZE)]
    bridge = interleave(("BridgeWalker-v0",), SIZE)
    large = [e for t in LARGE_TASKS for e in interleave((t,), LARGE)]
    jobs += [(e, "open-loop", open_loop, 0) for e in interleave(NEW_TASKS, SIZE) + interleave(LARGE_TASKS, LARGE)]
    for seed in (0, 1):
        jobs += [(e, "paper", paper, seed) for e in cheap5 + bridge + large]
    return jobs


def _key(body_hash: str, task: str, size: int, protocol: str, params: dict[str, Any], seed: int) -> str:
    return json.dumps([body_hash, task, size, protocol, params, seed], sort_keys=True)


def read_rows(path: Path | None = None) -> list[dict[str, Any]]:
    """The rows of ``path`` (default :data:`DATA`), each flattened (``_results.flat_row``: its params and
    figures also at the top level, so ``r["task"]``, ``r["protocol_params"]``, ``r["fitness"]``)."""
    return [flat_row(r) for r in read_jsonl(DATA if path is None else path)]


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------
def run(workers: int, verify_short: int, limit: int | None) -> None:
    from autorobotist.evaluation.engine import PoolExecutor
    from autorobotist.evaluation.types import EvalJob

    DATA.parent.mkdir(parents=True, exist_ok=True)
    done = {_key(r["hash"], r["task"], r.get("size", SIZE), r["protocol"], r["protocol_params"], r["seed"])
            for r in read_rows() if r.get("fitness") is not None}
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
            params = {"task": r.job.task, "size": r.job.size, "name": e["name"], "kind": e["kind"],
                      "hash": r.job.body.hash, "body": r.job.body.to_text(), "protocol": r.job.protocol,
                      "protocol_params": r.job.protocol_params, "seed": r.job.seed}
            figures = {"fitness": r.fitness, "error": r.error, "wall_s": round(r.wall_s, 2), "cpu_s": d.get("cpu_s"),
                       "sim_cpu_s": d.get("sim_cpu_s"), "env_steps": d.get("env_steps"),
                       "eval_curve": d.get("eval_curve"), "best_update": d.get("best_update")}
            # one line per finished evaluation, flushed at once; the commit, CPU and load are this machine's,
            # which ran it
            append_row(DATA, make_row(WHAT, params, figures, versions=d.get("versions")))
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
OPEN_LOOP = "open-loop"
MIN_N = 5
"""Bodies a task needs (with both numbers) before the report draws a conclusion for it: at n = 5 a perfect
ρ has exact p = 0.017; at n = 4 no ρ reaches p < 0.05."""
N_BOOT = 1000
N_PERM = 5000
STATS_SEED = 19
"""Seed of every bootstrap, permutation and screening draw of the report (results are reproducible)."""
SCREEN_KS = (5, 8, 12)
GENERATION = 25
NEAR = 0.10
"""'Near the seed ceiling': open-loop's ρ at most this far below the seed-0 vs seed-1 ρ."""


def units() -> list[tuple[str, int]]:
    """The (task, size) cells of the panel, in report order."""
    return [(t, SIZE) for t in (*TASKS, *NEW_TASKS)] + [(t, LARGE) for t in LARGE_TASKS]


def unit_label(task: str, size: int) -> str:
    return task if size == SIZE else f"{task} {size}×{size}"


def _rho_stats(vals: dict[str, float], ref: dict[str, float], seed: int) -> dict[str, Any]:
    """n, ρ, exact p, bootstrap interval and top-3 agreement of ``vals`` against ``ref`` (common bodies)."""
    common = sorted(set(vals) & set(ref))
    a, b = [vals[h] for h in common], [ref[h] for h in common]
    n = len(common)
    out: dict[str, Any] = {"n": n, "rho": None, "p": None, "ci": None, "top3": None}
    if n >= 3:
        out["rho"] = spearman(a, b)
        out["p"] = spearman_p_exact(a, b) if n <= 8 else None
        lo, hi, _ = bootstrap_ci([[a, b]], lambda g: spearman(g[0][0], g[0][1]), N_BOOT, seed)
        out["ci"] = (lo, hi)
    if n >= 4:
        out["top3"] = _top3(dict(zip(common, a, strict=True)), dict(zip(common, b, strict=True)))
    return out


def summary() -> dict[str, Any]:
    """Every number of the report, computed from the finished rows of the data file."""
    rows = [r for r in read_rows() if r.get("fitness") is not None]

    def pick(task: str, size: int, protocol: str, seed: int) -> dict[str, dict[str, Any]]:
        return {r["hash"]: r for r in rows if r["task"] == task and r.get("size", SIZE) == size
                and r["protocol"] == protocol and r["seed"] == seed}

    out: dict[str, Any] = {"n_rows": len(rows), "units": {}}
    for k, (task, size) in enumerate(units()):
        p0, p1, ol = pick(task, size, "paper", 0), pick(task, size, "paper", 1), pick(task, size, "open-loop", 0)
        f0 = {h: r["fitness"] for h, r in p0.items()}
        f1 = {h: r["fitness"] for h, r in p1.items()}
        cheaper: dict[str, dict[str, float]] = {}
        for label, steps in (*PREFIXES, ("ppo-short (102k)", SHORT_STEPS + 512)):
            vals = {h: prefix_fitness(r["eval_curve"], steps) for h, r in p0.items()}
            cheaper[label] = {h: v for h, v in vals.items() if v is not None}
        cheaper[OPEN_LOOP] = {h: r["fitness"] for h, r in ol.items()}
        cheaper[SEED_ROW] = f1
        mean2 = {h: (f0[h] + f1[h]) / 2.0 for h in f0 if h in f1}  # the two-seed mean: a less noisy reference
        stats = {}
        for j, (label, vals) in enumerate(cheaper.items()):
            st = _rho_stats(vals, f0, STATS_SEED + 100 * k + j)
            both = sorted(set(vals) & set(mean2))
            st["rho2"] = (spearman([vals[h] for h in both], [mean2[h] for h in both])
                          if len(both) >= 3 and label != SEED_ROW else None)
            stats[label] = st
        capped = None
        if task == "Walker-v0":
            below = {h: v for h, v in f0.items() if v < WALKER_TRACK_END}
            capped = {"n_capped": len(f0) - len(below),
                      "stats": {label: _rho_stats(cheaper[label], below, STATS_SEED + 100 * k + 50 + j)
                                for j, label in enumerate((OPEN_LOOP, SEED_ROW, "128k", "256k"))}}
        # per body, for the cross-seed comparisons: prefixes of each seed's curve, both full runs, open-loop
        bodies = {}
        for h in sorted(set(f0) & set(ol)):
            b = {"ol": cheaper[OPEN_LOOP][h], "f0": f0[h], "f1": f1.get(h)}
            for label, steps in PREFIXES:
                b[f"{label}@0"] = prefix_fitness(p0[h]["eval_curve"], steps)
                b[f"{label}@1"] = prefix_fitness(p1[h]["eval_curve"], steps) if h in p1 else None
            bodies[h] = b
        out["units"][(task, size)] = {
            "label": unit_label(task, size), "n_ol": len(ol), "n_p0": len(f0), "n_p1": len(f1),
            "stats": stats, "capped": capped, "bodies": bodies,
            "levels": {"paper": sorted(f0.values(), reverse=True), "open-loop": sorted(cheaper[OPEN_LOOP].values(),
                                                                                       reverse=True)},
            "seed_pairs": [(f0[h], f1[h]) for h in sorted(f1) if h in f0],
        }
    out["pooled"] = _pooled(out["units"])
    out["prefix_vs_open_loop"] = _prefix_vs_open_loop(out["units"])
    out["screening"] = _screening(out["units"], out["pooled"])
    full = {(r["task"], r["hash"]): r for r in rows if r["protocol"] == "paper" and r["seed"] == 0}
    checks = []  # ppo-short run for real vs read off the paper curve
    for r in rows:
        if r["protocol"] == "ppo-short" and (r["task"], r["hash"]) in full:
            checks.append((r["fitness"], prefix_fitness(full[(r["task"], r["hash"])]["eval_curve"], SHORT_STEPS + 512)))
    out["short_checks"] = checks
    out["paper_cpu_min"] = {}
    for label, cond in (("5×5 (not BridgeWalker)",
                         lambda r: r.get("size", SIZE) == SIZE and r["task"] != "BridgeWalker-v0"),
                        ("BridgeWalker-v0", lambda r: r["task"] == "BridgeWalker-v0"),
                        ("10×10", lambda r: r.get("size", SIZE) == LARGE)):
        cpu = [r["cpu_s"] for r in rows if r["protocol"] == "paper" and r.get("cpu_s") and cond(r)]
        if cpu:
            out["paper_cpu_min"][label] = (float(np.median(cpu)) / 60.0, len(cpu))
    out["simulators"] = sorted({str((r.get("versions") or {}).get("simulator", "stock (unrecorded)")) for r in rows})
    return out


def _columns(u: dict[str, Any], keys: tuple[str, ...]) -> list[list[float]]:
    """Per-body columns of the given keys over the bodies of a unit that have all of them."""
    hs = [h for h, b in u["bodies"].items() if all(b.get(k) is not None for k in keys)]
    return [[u["bodies"][h][k] for h in hs] for k in keys]


def _pooled(us: dict[tuple[str, int], dict[str, Any]]) -> dict[str, Any]:
    """Per fidelity: ρ pooled over all bodies with per-task ranks (tasks with n ≥ 3), its permutation p and
    stratified bootstrap interval; the mean of per-task ρ over tasks with n ≥ MIN_N, with its interval."""
    out: dict[str, Any] = {}
    keys = {"64k": "64k@0", "128k": "128k@0", "256k": "256k@0", OPEN_LOOP: "ol", SEED_ROW: "f1"}
    for j, (label, key) in enumerate(keys.items()):
        groups = [g for u in us.values() if len((g := _columns(u, (key, "f0")))[0]) >= 3]
        big = [g for g in groups if len(g[0]) >= MIN_N]
        if not groups:
            out[label] = None
            continue

        def pooled(gs: list[list[list[float]]]) -> float:
            return pooled_spearman([(g[0], g[1]) for g in gs])

        def mean_rho(gs: list[list[list[float]]]) -> float:
            vals = [spearman(g[0], g[1]) for g in gs]
            return float(np.nanmean(vals)) if any(v == v for v in vals) else float("nan")

        seed = STATS_SEED + 7 * j
        out[label] = {
            "n": sum(len(g[0]) for g in groups), "tasks": len(groups),
            "rho": pooled(groups), "p": pooled_permutation_p([(g[0], g[1]) for g in groups], N_PERM, seed),
            "ci": bootstrap_ci(groups, pooled, N_BOOT, seed)[:2],
            "mean_tasks": len(big),
            "mean": mean_rho(big) if big else None,
            "mean_ci": bootstrap_ci(big, mean_rho, N_BOOT, seed + 1)[:2] if big else None,
            "top3": float(np.mean([_top3(dict(enumerate(g[0])), dict(enumerate(g[1]))) for g in big])) if big else None,
        }
    return out


def _prefix_vs_open_loop(us: dict[tuple[str, int], dict[str, Any]]) -> dict[str, Any]:
    """Does a PPO run's best-so-far at 64k / 128k / 256k rank bodies as well as open-loop?

    ``same``: against `paper` seed 0 on all bodies with seed 0 (flatters the prefixes: they are the
    first part of the very run they are compared with).  ``cross``: the prefix of one seed's curve
    against the other seed's full run, mean of both directions, next to open-loop against both seeds
    (bodies with both seeds): no shared noise on either side.  ``diff_ci``: paired stratified bootstrap
    interval of prefix ρ − open-loop ρ."""
    out: dict[str, Any] = {"same": {}, "cross": {}}
    for j, (label, _) in enumerate(PREFIXES):
        pk = f"{label}@0"
        groups = [g for u in us.values() if len((g := _columns(u, (pk, "ol", "f0")))[0]) >= 3]
        if groups:
            def diff_same(gs: list[list[list[float]]]) -> float:
                return (pooled_spearman([(g[0], g[2]) for g in gs]) - pooled_spearman([(g[1], g[2]) for g in gs]))

            out["same"][label] = {"n": sum(len(g[0]) for g in groups),
                                  "prefix": pooled_spearman([(g[0], g[2]) for g in groups]),
                                  "open_loop": pooled_spearman([(g[1], g[2]) for g in groups]),
                                  "diff_ci": bootstrap_ci(groups, diff_same, N_BOOT, STATS_SEED + 31 + j)[:2]}
        keys = (f"{label}@0", f"{label}@1", "ol", "f0", "f1")
        groups = [g for u in us.values() if len((g := _columns(u, keys))[0]) >= 3]
        if groups:
            def cross(gs: list[list[list[float]]]) -> tuple[float, float]:
                pre = (pooled_spearman([(g[0], g[4]) for g in gs]) + pooled_spearman([(g[1], g[3]) for g in gs])) / 2
                ol = (pooled_spearman([(g[2], g[3]) for g in gs]) + pooled_spearman([(g[2], g[4]) for g in gs])) / 2
                return pre, ol

            pre, ol = cross(groups)
            out["cross"][label] = {"n": sum(len(g[0]) for g in groups), "tasks": len(groups), "prefix": pre,
                                   "open_loop": ol,
                                   "diff_ci": bootstrap_ci(groups, lambda gs: (lambda a, b: a - b)(*cross(gs)),
                                                           N_BOOT, STATS_SEED + 41 + j)[:2]}
    return out


def _screening(us: dict[tuple[str, int], dict[str, Any]], pooled: dict[str, Any]) -> dict[str, Any]:
    """Open-loop screening of a 25-body generation, full `paper` (seed 0) only for the best k: per task by
    resampling its panel bodies (tasks with n ≥ MIN_N), and under the Gaussian-copula model at the pooled
    open-loop ρ (and its interval's ends) and at the pooled seed-to-seed ρ."""
    out: dict[str, Any] = {"resample": {}, "model": {}}
    for i, u in enumerate(us.values()):
        ol, f0 = _columns(u, ("ol", "f0"))
        if len(ol) >= MIN_N:
            out["resample"][u["label"]] = {k: screen_resample(ol, f0, k, GENERATION, 2000, STATS_SEED + i)
                                           for k in SCREEN_KS}
    for label in (OPEN_LOOP, SEED_ROW):
        p = pooled.get(label)
        if p is None or p["rho"] != p["rho"]:
            continue
        lo, hi = p["ci"]
        out["model"][label] = {name: {k: screen_gaussian(max(-1.0, min(1.0, r)), k, GENERATION, 20000, STATS_SEED)
                                      for k in SCREEN_KS}
                               for name, r in (("rho", p["rho"]), ("lo", lo), ("hi", hi)) if r == r}
    return out


def _fmt(x: float | None, nd: int = 2) -> str:
    return "—" if x is None or x != x else f"{x:.{nd}f}"


def _ci(ci: tuple[float, float] | None) -> str:
    return "—" if ci is None or ci[0] != ci[0] else f"[{ci[0]:.2f}, {ci[1]:.2f}]"


def _verdict(u: dict[str, Any]) -> str:
    """Is open-loop a usable screen on this task: near the seed ceiling, below it, or not decided yet."""
    ol, ceil = u["stats"][OPEN_LOOP], u["stats"][SEED_ROW]
    if ol["n"] < MIN_N:
        return f"too few bodies (n = {ol['n']} < {MIN_N}): no conclusion"
    if ceil["n"] < MIN_N or ceil["rho"] is None:
        sig = "p < 0.05" if ol["p"] is not None and ol["p"] < 0.05 else "not significant"
        return f"open-loop ρ {_fmt(ol['rho'])} ({sig}); seed ceiling not measured yet (seed 1: n = {ceil['n']})"
    if ol["rho"] is None or ceil["rho"] is None:
        return "undefined (constant fitness)"
    if ol["rho"] >= ceil["rho"] - NEAR and ol["p"] is not None and ol["p"] < 0.05:
        return "usable screen (near the seed ceiling, p < 0.05)"
    if ol["rho"] < ceil["rho"] - NEAR and ol["ci"] is not None and ol["ci"][1] < ceil["rho"]:
        return "not a usable screen (clearly below the seed ceiling)"
    return "undecided at this n"


def report() -> str:
    s = summary()
    us = s["units"]
    planned = planned_jobs(VERIFY_SHORT)
    plan_n: dict[tuple[str, int, str, int], int] = {}
    for e, p, _, seed in planned:
        plan_n[(e["task"], e["size"], p, seed)] = plan_n.get((e["task"], e["size"], p, seed), 0) + 1
    lines = [
        f"Data: `studies/data/fidelity-panel.jsonl`, {s['n_rows']} finished evaluations of {len(planned)} planned: "
        f"{len(units())} task cells × {PER_TASK} bodies (2 samples, 2 GA mutants, 2 random per task; 5×5 on all "
        "seven tasks, 10×10 on Walker and Carrier with the samples tiled 2×2), each under full `paper` seed 0 "
        "(EvoGym 1.0's PPO, 1001 updates = 512,512 steps) with its curve, `open-loop` (no learning, default "
        "parameters) and full `paper` seed 1. Simulator builds: "
        f"{', '.join(s['simulators']) or '—'} (bit-identical, tests/evaluation/test_simulator.py: results mix "
        "freely). **The panel is partial where n < 6 below**; a task with fewer than "
        f"{MIN_N} bodies gets numbers but no conclusion.",
        "",
        "### Coverage",
        "",
        "| task | open-loop | `paper` seed 0 | `paper` seed 1 |",
        "|---|---:|---:|---:|",
    ]
    missing = []
    for (task, size), u in us.items():
        cells = [(u["n_ol"], plan_n.get((task, size, "open-loop", 0), 0)),
                 (u["n_p0"], plan_n.get((task, size, "paper", 0), 0)),
                 (u["n_p1"], plan_n.get((task, size, "paper", 1), 0))]
        lines.append(f"| {u['label']} | " + " | ".join(f"{a}/{b}" for a, b in cells) + " |")
        if any(a < b for a, b in cells):
            missing.append(u["label"])
    lines += ["", ("Still missing results: " + ", ".join(missing) + ".") if missing
              else "Every planned evaluation is done."]

    lines += ["", "### Is open-loop a usable screen? (per task)", "",
              "Spearman ρ against full `paper` seed 0 with its exact permutation p (n ≤ 8) and a seeded percentile "
              f"bootstrap 95% interval (bodies resampled, {N_BOOT} replicates). The seed ceiling is `paper` seed 1 "
              "against seed 0: what a second full run reproduces (a noiseless ranking of the seed-averaged fitness "
              "could reach about its square root). Verdict: usable if open-loop's ρ is within "
              f"{NEAR:.2f} of the ceiling with p < 0.05; not usable if it is more than {NEAR:.2f} below and its "
              "interval "
              "lies below the ceiling; otherwise undecided. At n = 6 the percentile bootstrap is crude (a perfect "
              "ranking gives [1.00, 1.00], one discordant pair can reach 0); read it with the exact p.", "",
              "| task | n | open-loop ρ [95% CI] | p | top-3 | seed ceiling ρ [95% CI] (n) | verdict |",
              "|---|---:|---:|---:|---:|---:|---|"]
    for u in us.values():
        ol, ce = u["stats"][OPEN_LOOP], u["stats"][SEED_ROW]
        lines.append(f"| {u['label']} | {ol['n']} | {_fmt(ol['rho'])} {_ci(ol['ci'])} | {_fmt(ol['p'], 3)} | "
                     f"{_fmt(ol['top3'])} | {_fmt(ce['rho'])} {_ci(ce['ci'])} ({ce['n']}) | {_verdict(u)} |")

    pooled = s["pooled"]
    lines += ["", "### Overall", "",
              "Pooled ρ: all bodies together with ranks taken within each task (the correlation of within-task "
              "standardised ranks, equal to the n-weighted mean of per-task ρ; tasks with n ≥ 3), its two-sided "
              f"permutation p (Monte Carlo, {N_PERM} shuffles within tasks, seeded) and a stratified bootstrap "
              f"interval; the mean of per-task ρ over tasks with n ≥ {MIN_N} and its interval; mean top-3 agreement "
              "over those tasks.", "",
              "| fidelity vs full `paper` seed 0 | bodies (tasks) | pooled ρ [95% CI] | permutation p | "
              "mean per-task ρ [95% CI] (tasks) | mean top-3 |", "|---|---:|---:|---:|---:|---:|"]
    for label, p in pooled.items():
        if p is None:
            lines.append(f"| {label} | 0 | — | — | — | — |")
            continue
        lines.append(f"| {label} | {p['n']} ({p['tasks']}) | {_fmt(p['rho'])} {_ci(p['ci'])} | {_fmt(p['p'], 4)} | "
                     f"{_fmt(p['mean'])} {_ci(p['mean_ci'])} ({p['mean_tasks']}) | {_fmt(p['top3'])} |")

    pv = s["prefix_vs_open_loop"]
    lines += ["", "### At which prefix does PPO's best-so-far rank as well as open-loop?", "",
              "Pooled ρ (per-task ranks). *Same seed*: the prefix of seed 0's curve against seed 0's full run "
              "(flatters the prefix: it is part of that run). *Cross-seed*: the prefix of one seed's curve against "
              "the other seed's full run, mean of both directions, beside open-loop against both seeds' full runs "
              "(bodies with both seeds; nothing shared on either side). Interval: paired stratified bootstrap of "
              "prefix ρ − open-loop ρ.", "",
              "| prefix | comparison | bodies | prefix ρ | open-loop ρ | prefix − open-loop [95% CI] |",
              "|---|---|---:|---:|---:|---:|"]
    for label, _ in PREFIXES:
        for kind, name in (("same", "same seed"), ("cross", "cross-seed")):
            d = pv[kind].get(label)
            if d:
                lines.append(f"| {label} | {name} | {d['n']} | {_fmt(d['prefix'])} | {_fmt(d['open_loop'])} | "
                             f"{_fmt(d['prefix'] - d['open_loop'])} {_ci(d['diff_ci'])} |")
    if pv["cross"]:
        cross = pv["cross"]
        reach = next((label for label, _ in PREFIXES if label in cross
                      and cross[label]["prefix"] >= cross[label]["open_loop"]), None)
        tie = next((label for label, _ in PREFIXES if label in cross and cross[label]["diff_ci"][1] >= 0), None)
        lines += ["", "Cross-seed: " + (f"the first prefix whose ρ reaches open-loop's is {reach}" if reach else
                                        "no prefix up to 256k reaches open-loop's ρ (point estimates)")
                  + "; " + (f"the first whose difference interval includes 0 (not distinguishable from open-loop "
                            f"at this n) is {tie}" if tie else "every prefix is below open-loop (intervals below 0)")
                  + f" ({max(d['n'] for d in cross.values())} bodies with both seeds)."]

    sc = s["screening"]
    lines += ["", f"### Screening: open-loop for all {GENERATION} bodies of a generation, full `paper` for the best k",
              "", "Two estimates. *Resampled panel* (per task with n ≥ "
              f"{MIN_N}): 2,000 generations of {GENERATION} bodies drawn with replacement from the task's panel bodies "
              "(seeded); the screen keeps the k draws best by open-loop (copies of a body tie, broken at random); "
              "reported: how often the generation's best body by `paper` seed 0 survives, and the mean surviving "
              "share of its top 3 (over distinct bodies), and in brackets the mean `paper` fitness lost (the "
              "generation's best minus the best kept, task units). Limit: a task has only 6 distinct bodies, so a "
              "generation "
              "is ~4 copies of each and k / 25 acts as the share of the panel kept, coarsely; the panel is not a "
              "GA population (2 random bodies of 6). *Model*: 25 distinct bodies whose open-loop and `paper` "
              "fitness are bivariate normal with the pooled open-loop ρ (Pearson 2 sin(πρ/6)); at the interval's "
              "ends too, and at the pooled seed-to-seed ρ for comparison (a second `paper` seed as the screen). "
              "Both are optimistic for a real GA generation: the panel spans hand-made samples to random bodies, "
              "while a generation's bodies are mutants of a few elites with a narrower fitness range, where rank "
              "agreement is likely lower (range restriction); the top bodies are those of `paper` seed 0, itself "
              "noisy. "
              f"A blind screen keeps the best body with probability k / {GENERATION}.", "",
              "| estimate | " + " | ".join(f"k = {k}: best kept, top-3 kept" for k in SCREEN_KS) + " |",
              "|---|" + "---:|" * len(SCREEN_KS)]
    for label, res in sc["resample"].items():
        lines.append(f"| resampled {label} | " + " | ".join(
            f"{res[k]['best']:.2f}, {res[k]['top3']:.2f} (lost {res[k]['lost']:.2f})" for k in SCREEN_KS) + " |")
    if sc["resample"]:
        lines.append("| resampled, mean over tasks | " + " | ".join(
            f"{np.mean([r[k]['best'] for r in sc['resample'].values()]):.2f}, "
            f"{np.mean([r[k]['top3'] for r in sc['resample'].values()]):.2f}" for k in SCREEN_KS) + " |")
    for label, m in sc["model"].items():
        for name, res in m.items():
            what = {"rho": "pooled ρ", "lo": "interval's low end", "hi": "interval's high end"}[name]
            rho = pooled[label]["rho"] if name == "rho" else pooled[label]["ci"][0 if name == "lo" else 1]
            screen = "open-loop" if label == OPEN_LOOP else "`paper` seed 1 as the screen"
            lines.append(f"| model, {screen}, {what} (ρ {rho:.2f}) | " + " | ".join(
                f"{res[k]['best']:.2f}, {res[k]['top3']:.2f}" for k in SCREEN_KS) + " |")
    lines.append("| blind (random k) | " + " | ".join(f"{k / GENERATION:.2f}, {k / GENERATION:.2f}"
                                                      for k in SCREEN_KS) + " |")

    lines += ["", "### Every fidelity, per task", "",
              "Prefixes are the best `paper` seed-0 evaluation after at most that many training steps; "
              "`ppo-short (102k)` is read off the same curve (exact, see below). ρ2: against the mean of the seed-0 "
              "and seed-1 `paper` fitness, a less noisy reference (the prefixes share seed 0's noise, so ρ flatters "
              "them).", "",
              "| task | cheaper fidelity | n | ρ vs `paper` seed 0 [95% CI] | exact p | top-3 | ρ2 vs 2-seed mean |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for u in us.values():
        for label, st in u["stats"].items():
            if st["n"]:
                lines.append(f"| {u['label']} | {label} | {st['n']} | {_fmt(st['rho'])} {_ci(st['ci'])} | "
                             f"{_fmt(st['p'], 3)} | {_fmt(st['top3'])} | {_fmt(st['rho2'])} |")

    lines += ["", f"### Walker below the track end (`paper` seed 0 < {WALKER_TRACK_END})", "",
              "5×5 Walker-v0 runs that reach the end of the track all score 10.56–10.58: their order is noise and "
              "hides ranking at the top (the same cap is applied at 10×10, where the track is the same). These "
              "rows rank only the bodies below that cap (said as such: a subset "
              "chosen by the reference itself, so small and not a random sample).", "",
              "| task | capped bodies | fidelity | n below cap | ρ [95% CI] | exact p |",
              "|---|---:|---|---:|---:|---:|"]
    for u in us.values():
        if u["capped"] is None or not u["n_p0"]:
            continue
        for label, st in u["capped"]["stats"].items():
            lines.append(f"| {u['label']} | {u['capped']['n_capped']} | {label} | {st['n']} | "
                         f"{_fmt(st['rho'])} {_ci(st['ci'])} | {_fmt(st['p'], 3)} |")

    lines += ["", "### Fitness levels", "",
              "Best first, next to the paper's GA maximum for scale (5×5: its Table \"5×5 cold-start skill "
              "discovery\", GA column; 10×10: its Table \"10×10 cross-scale transfer\", GA full search, 1,000 "
              "evaluations): the best body of a whole GA search on EvoGym 1.0's environments; ours are EvoGym "
              "2.0's (10×10: the project's own layouts, docs/tasks), so this is scale, not a comparison. † marks a "
              "panel body above it.", "",
              "| task | full `paper` (seed 0) | `open-loop` (not PPO) | paper GA max |", "|---|---|---|---:|"]
    for (task, size), u in us.items():
        lv, ga = u["levels"], PAPER_GA_MAX[(task, size)]
        lines.append(f"| {u['label']} | {', '.join(_fmt(x) + ('†' if x > ga else '') for x in lv['paper']) or '—'} | "
                     f"{', '.join(_fmt(x) for x in lv['open-loop']) or '—'} | {ga} |")
    pairs = [(u["label"], a, b) for u in us.values() for a, b in u["seed_pairs"]]
    lines += ["", "Seed noise (`paper`, seed 0 / seed 1, same body): " + (
        "; ".join(f"{u['label']} " + ", ".join(f"{_fmt(a)} / {_fmt(b)}" for a, b in u["seed_pairs"])
                  for u in us.values() if u["seed_pairs"]) if pairs else "not yet run") + "."]
    if pairs:
        rel = [abs(a - b) / max(abs(a), abs(b)) for _, a, b in pairs if max(abs(a), abs(b)) > 0]
        lines.append(f"Relative seed-to-seed difference |f0 − f1| / max(|f0|, |f1|): median {np.median(rel):.2f}, "
                     f"max {max(rel):.2f} (n = {len(rel)} bodies).")
    if s["short_checks"]:
        exact = sum(1 for a, b in s["short_checks"] if a == b)
        lines.append(f"`ppo-short` run for real vs read off the `paper` curve: {exact} of {len(s['short_checks'])} "
                     "identical bit for bit.")
    if s["paper_cpu_min"]:
        lines.append("`paper` cost, median CPU-minutes per body (nice'd, 2 workers on 2 cores shared with other "
                     "work): " + "; ".join(f"{k} {m:.1f} (n = {n})" for k, (m, n) in s["paper_cpu_min"].items()) + ".")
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
