"""The two learning-rate schedules side by side: ``paper`` (EvoGym 1.0's code) against ``paper-decay``.

``paper`` decays the learning rate over EvoGym 1.0's 10M-step default horizon (2.5e-4 → 2.37e-4 over
the run), which is what the code behind the paper's numbers ran; ``paper-decay`` decays it linearly to 0
over the run, which is what the paper's Appendix B table states.  Everything else is the same recipe.

The bodies are the fidelity panel's 5×5 Walker-v0, Carrier-v0 and Pusher-v0 bodies
(``fidelity.panel()``: per task two samples, two mutants, two random bodies), each with PPO seeds
0 and 1 under both schedules, on this machine (bits are per CPU kind, so both schedules of a pair always
run on the same machine).  The queue runs in pairs — one (body, seed) under ``paper`` then under
``paper-decay`` — going round the tasks, three bodies per task under both seeds before the next three, so
an interrupted run leaves complete pairs over all three tasks.  Each finished evaluation is appended as
one row (bench/_results.py's shared format, ``what`` ``protocol-evaluation``) to
``studies/data/lr-schedule.jsonl``: params body, task, size, protocol, its ``lr_schedule``, seed; figures
fitness, error, curve, CPU and wall time; the commit, CPU model, load and time of the evaluation, and next to
them the library and simulator versions.  A rerun skips what is there.

``report`` writes studies/RESULTS.md's section ``## Learning-rate schedules (studies/lr_schedule.py)``
from the complete pairs there: per task and pooled, the mean fitness under each schedule, the mean
paired difference (decay − paper) with a bootstrap interval over pairs, the rank agreement of the two
schedules (Spearman ρ over the pairs) beside the seed-to-seed ρ of ``paper`` itself, and the verdict.

    PYTHONPATH=src nohup nice -n 10 .venv/bin/python studies/lr_schedule.py run --workers 1 \\
        >> /tmp/lr-schedule.log 2>&1 &
    PYTHONPATH=src .venv/bin/python studies/lr_schedule.py report

Each evaluation costs about 4–6 core-minutes on the patched simulator (72 in all).
"""

from __future__ import annotations

import datetime as dt
import json
import math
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
    git_commit,
    load_average,
    make_row,
    read_jsonl,
    run_report_parser,
    run_then_report,
    spearman,
)
from fidelity import SIZE, TASKS, panel  # noqa: E402

from autorobotist.evaluation.protocols import make_protocol  # noqa: E402

SCHEDULES = ("paper", "paper-decay")
"""The two protocols compared; they differ in ``lr_schedule`` only."""
SEEDS = (0, 1)
DATA = Path(__file__).resolve().parent / "data" / "lr-schedule.jsonl"
WHAT = "protocol-evaluation"
"""What every row of :data:`DATA` measured (its ``what``)."""
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
SECTION = "## Learning-rate schedules (studies/lr_schedule.py)"
DECIDE_AT = 18
"""Complete pairs needed before the report states a verdict (the study's floor: 18 evaluations per side)."""
BLOCK = 3
"""Bodies per task that run under both seeds before the next ones start (3 tasks × 3 bodies × 2 seeds = 18)."""


def log(msg: str) -> None:
    print(f"[{dt.datetime.now().strftime('%H:%M:%S')}] {msg}", flush=True)




Job = tuple[dict[str, Any], str, int]


def planned_jobs() -> list[Job]:
    """(panel entry, protocol, seed) in run order: pairs of schedules, round the tasks.

    The panel's bodies go in blocks of :data:`BLOCK` per task: a block's bodies run under seed 0, then
    under seed 1, before the next block starts, so the first :data:`DECIDE_AT` pairs hold three bodies
    per task with both seeds each.
    """
    entries = [e for e in panel() if e["size"] == SIZE and e["task"] in TASKS]
    by_task = {t: [e for e in entries if e["task"] == t] for t in TASKS}
    per_task = min(len(v) for v in by_task.values())
    jobs: list[Job] = []
    for start in range(0, per_task, BLOCK):
        for seed in SEEDS:
            for i in range(start, min(start + BLOCK, per_task)):
                for t in TASKS:
                    jobs += [(by_task[t][i], proto, seed) for proto in SCHEDULES]
    return jobs


def _key(body_hash: str, task: str, protocol: str, seed: int) -> str:
    return json.dumps([body_hash, task, protocol, seed])


def read_rows(path: Path | None = None) -> list[dict[str, Any]]:
    """The rows of ``path`` (default :data:`DATA`), each flattened (``_results.flat_row``: its params and
    figures also at the top level)."""
    return [flat_row(r) for r in read_jsonl(DATA if path is None else path)]


def todo_jobs(rows: list[dict[str, Any]]) -> list[Job]:
    """The planned jobs (:func:`planned_jobs`) that no row with a fitness among ``rows`` (shared-format rows,
    flattened or not) has done."""
    done = {_key(r["hash"], r["task"], r["protocol"], r["seed"]) for r in map(flat_row, rows)
            if r.get("fitness") is not None}
    return [(e, p, s) for e, p, s in planned_jobs() if _key(e["body"].hash, e["task"], p, s) not in done]


def run(workers: int, limit: int | None) -> None:
    from autorobotist.evaluation.engine import PoolExecutor
    from autorobotist.evaluation.types import EvalJob

    DATA.parent.mkdir(parents=True, exist_ok=True)
    rows = read_rows()
    todo = todo_jobs(rows)
    done = len(planned_jobs()) - len(todo)
    if limit is not None:
        todo = todo[:limit]
    entries = {(e["body"].hash, e["task"]): e for e, *_ in todo}
    jobs = [EvalJob(e["body"], e["task"], SIZE, p, make_protocol(p).params(), seed=s) for e, p, s in todo]
    commit = git_commit()
    log(f"{len(jobs)} evaluations to run ({done} done before), {workers} workers, commit {commit}")
    t0 = time.perf_counter()
    with PoolExecutor(workers) as pool:
        for k, (_, r) in enumerate(pool.run(jobs), 1):
            e = entries[(r.job.body.hash, r.job.task)]
            d = r.details
            params = {"task": r.job.task, "size": r.job.size, "name": e["name"], "kind": e["kind"],
                      "hash": r.job.body.hash, "body": r.job.body.to_text(), "protocol": r.job.protocol,
                      "lr_schedule": r.job.protocol_params.get("lr_schedule"), "seed": r.job.seed}
            figures = {"fitness": r.fitness, "error": r.error, "wall_s": round(r.wall_s, 2), "cpu_s": d.get("cpu_s"),
                       "eval_curve": d.get("eval_curve"), "best_update": d.get("best_update")}
            # one line per finished evaluation, flushed at once; the CPU and load are this machine's, which ran it
            append_row(DATA, make_row(WHAT, params, figures, commit=commit, load=round(load_average(), 2),
                                      versions=d.get("versions")))
            fit = "error: " + str(r.error) if r.fitness is None else f"{r.fitness:.3f}"
            log(f"{k}/{len(jobs)} {r.job.protocol} seed {r.job.seed} {r.job.task} {e['name']}: {fit} "
                f"in {r.wall_s:.0f} s; elapsed {time.perf_counter() - t0:.0f} s")
    log("done")


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def pairs(rows: list[dict[str, Any]]) -> dict[str, list[tuple[float, float, str, int]]]:
    """Per task ``[(paper fitness, paper-decay fitness, body hash, seed)]``: the complete pairs.

    A pair needs both schedules of one (body, seed) computed on the same CPU model (bits are per CPU
    kind); the newest row wins where a result was computed twice.  ``rows``: shared-format rows (flattened
    or not).
    """
    latest: dict[tuple[str, str, int, str, str], float] = {}
    for r in map(flat_row, rows):
        if r.get("fitness") is not None:
            latest[(r["task"], r["hash"], r["seed"], r["cpu"], r["protocol"])] = float(r["fitness"])
    out: dict[str, list[tuple[float, float, str, int]]] = {t: [] for t in TASKS}
    for (task, h, seed, cpu, proto), fit in sorted(latest.items()):
        if proto == SCHEDULES[0] and (task, h, seed, cpu, SCHEDULES[1]) in latest and task in out:
            out[task].append((fit, latest[(task, h, seed, cpu, SCHEDULES[1])], h, seed))
    return out


def _mean_diff(groups: list[list[list[float]]]) -> float:
    d = [b - a for cols in groups for a, b in zip(cols[0], cols[1], strict=True)]
    return float(np.mean(d)) if d else math.nan


def seed_rho(ps: list[tuple[float, float, str, int]], which: int) -> tuple[float, int]:
    """Spearman ρ between seed 0 and seed 1 of one schedule over the bodies with both seeds paired."""
    by = {(p[2], p[3]): p[which] for p in ps}
    hashes = sorted({h for _, _, h, _ in ps if (h, 0) in by and (h, 1) in by})
    if len(hashes) < 3:
        return math.nan, len(hashes)
    return spearman([by[(h, 0)] for h in hashes], [by[(h, 1)] for h in hashes]), len(hashes)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per task and pooled: n pairs, means, mean paired difference with its interval, ρ between schedules."""
    ps = pairs(rows)
    out: dict[str, Any] = {}
    for name, group in [*((t, ps[t]) for t in TASKS), ("pooled", [p for t in TASKS for p in ps[t]])]:
        a = [p[0] for p in group]
        b = [p[1] for p in group]
        cell: dict[str, Any] = {"n": len(group)}
        if group:
            cell["paper"], cell["decay"] = float(np.mean(a)), float(np.mean(b))
            cell["diff"] = float(np.mean(np.subtract(b, a)))
            cell["decay_better"] = sum(y > x for x, y in zip(a, b, strict=True))
        if len(group) >= 3:
            lo, hi, _ = bootstrap_ci([[a, b]], _mean_diff, n_boot=2000, seed=0)
            cell["diff_ci"] = (lo, hi)
            cell["rho"] = spearman(a, b)
            cell["seed_rho_paper"], cell["seed_n"] = seed_rho(group, 0)
        out[name] = cell
    return out


def _f(x: float | None, nd: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def verdict(pooled: dict[str, Any]) -> str:
    """What the pooled pairs support, in one sentence (none before :data:`DECIDE_AT` pairs)."""
    n = pooled["n"]
    if n < DECIDE_AT:
        return (f"No verdict yet: {n} of the {DECIDE_AT} complete pairs needed; the configs keep `paper` "
                "(EvoGym 1.0's code, which produced the paper's numbers).")
    lo, hi = pooled["diff_ci"]
    if lo > 0:
        return ("`paper-decay` scores higher than `paper` (the pooled interval excludes 0): the paper's tables "
                "were produced by E1's code (`paper`), so a reproduction keeps `paper` and reports `paper-decay` "
                "as the table's stated schedule, with this gain.")
    if hi < 0:
        return ("`paper-decay` scores lower than `paper` (the pooled interval excludes 0): the configs keep "
                "`paper`, the schedule of the code that produced the paper's numbers.")
    return ("No difference the pairs can resolve (the pooled interval includes 0): the configs keep `paper`, "
            "the schedule of the code that produced the paper's numbers.")


def report() -> str:
    rows = read_rows()
    s = summary(rows)
    cpus = sorted({r["cpu"] for r in rows})
    loads = [r["load"] for r in rows if r.get("load") is not None]
    cpu_s = [r["cpu_s"] for r in rows if r.get("cpu_s")]
    lines = [
        f"{len(rows)} evaluations in `studies/data/lr-schedule.jsonl` ({', '.join(cpus) or 'none'}; load average "
        f"during them {_f(min(loads), 1) + '–' + _f(max(loads), 1) if loads else '–'}; "
        f"median {_f(float(np.median(cpu_s)) / 60 if cpu_s else None, 1)} core-minutes each). "
        "Protocols `paper` (learning rate over EvoGym 1.0's 10M-step horizon) and `paper-decay` (linear to 0 "
        "over the run), 1001 updates (512,512 steps) each, the fidelity panel's 5×5 bodies, PPO seeds 0 and 1; "
        "a pair is one body and seed under both, on one CPU model. Difference = `paper-decay` − `paper`, "
        "interval: 95 % percentile bootstrap over pairs (2,000 resamples).",
        "",
        "| task | pairs | mean `paper` | mean `paper-decay` | mean difference [95 % CI] | decay higher | "
        "ρ between schedules | ρ seed 0 vs 1 (`paper`, bodies) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in (*TASKS, "pooled"):
        c = s[name]
        ci = c.get("diff_ci")
        lines.append(
            f"| {name} | {c['n']} | {_f(c.get('paper'))} | {_f(c.get('decay'))} | {_f(c.get('diff'))} "
            f"{'[' + _f(ci[0]) + ', ' + _f(ci[1]) + ']' if ci else ''} | "
            f"{str(c.get('decay_better', '–')) + ' of ' + str(c['n']) if c['n'] else '–'} | {_f(c.get('rho'))} | "
            f"{_f(c.get('seed_rho_paper'))} ({c.get('seed_n', 0)}) |")
    lines += ["", f"**Verdict.** {verdict(s['pooled'])}"]
    done = s["pooled"]["n"]
    total = len(planned_jobs()) // 2
    if done < total:
        lines += ["", f"Missing: {total - done} of {total} pairs (`run` continues where it stopped)."]
    return "\n".join(lines)


def main() -> None:
    ap, _ = run_report_parser(__doc__)
    run_then_report(ap.parse_args(), run, report, RESULTS, SECTION)


if __name__ == "__main__":
    main()
