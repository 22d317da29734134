"""One real generation under the rung screen and under the full ``paper`` protocol, same bodies, same seed.

The generation is the first one a GA run proposes (``autorobotist run --method ga --task Walker-v0
--size 5 --seed 0``: 25 random feasible bodies, :func:`generation`). Each body is evaluated twice on
the run's seed:

- the rung job, which is what a screened run evaluates first (``ppo-short`` with the ``paper``
  parameters and ``total_timesteps = R``, :meth:`~autorobotist.run.loop.EvalSettings.rung_job`);
- the full ``paper`` job, which is what an unscreened run evaluates, and also what a screened run
  evaluates for a promoted body (bit for bit the same job).

So both runs' records follow from these 50 evaluations with no third one: the unscreened run stores
the full fitness of all 25, and the screened run stores the full fitness of the best ``k`` by rung
fitness (:meth:`~autorobotist.run.rung.RungScreen.promote`) and the rung fitness of the others. The
queue runs every rung first and then the full jobs in the order of the rung ranking, so an interrupted
run has the screened run's records complete first. Each finished evaluation is appended as one row to
``studies/data/rung-generation.jsonl`` in bench/_results.py's shared format (``what`` ``rung-generation``):
params task, size, seed, position, body, job (``rung`` or ``full``), protocol, total_timesteps; figures fitness,
error, curve, CPU and wall time, environment steps; the commit, CPU model, load and time of the evaluation, and
next to them the library and simulator versions.  A rerun skips what is there.

``report`` writes studies/RESULTS.md's section ``## Rung screen on one real generation
(studies/rung_generation.py)``: whether the two runs hold the same best body and the same top 5,
the CPU ratio (rung CPU of all 25 plus full CPU of the promoted k, over full CPU of all 25), and whether
each rung's curve is its full run's curve up to the rung (the exact-prefix property, from the data).

    PYTHONPATH=src nohup nice -n 10 .venv/bin/python studies/rung_generation.py run --workers 2 \\
        >> /tmp/rung-generation.log 2>&1 &
    PYTHONPATH=src .venv/bin/python studies/rung_generation.py report

The full jobs cost about 4–6 core-minutes each on the patched simulator, the rungs a tenth of that.
"""

from __future__ import annotations

import datetime as dt
import sys
import time
import warnings
from pathlib import Path
from typing import Any

warnings.filterwarnings("ignore", category=UserWarning)
warnings.filterwarnings("ignore", category=DeprecationWarning)
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # the shared _results
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import (  # noqa: E402
    append_row,
    cpu_model,
    flat_row,
    git_commit,
    load_average,
    make_row,
    read_jsonl,
    run_report_parser,
    run_then_report,
)

from autorobotist.design.body import Body  # noqa: E402
from autorobotist.evaluation.protocols import make_protocol  # noqa: E402
from autorobotist.evaluation.types import EvalJob  # noqa: E402
from autorobotist.run.rung import RUNG_PROTOCOL, RungScreen  # noqa: E402

TASK, SIZE, SEED, POP, BUDGET = "Walker-v0", 5, 0, 25, 500
"""The run whose first generation is screened: GA, 5×5 Walker, seed 0, 25 bodies a generation, 500 in all."""
FULL = "paper"
SCREEN = RungScreen(51_200, 10)
"""The screen docs/noise.md recommends from the fidelity panel: rung 100 updates, the best 10 of 25 promoted."""
TOP = 5
DATA = Path(__file__).resolve().parent / "data" / "rung-generation.jsonl"
WHAT = "rung-generation"
"""What every row of :data:`DATA` measured (its ``what``)."""
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
SECTION = "## Rung screen on one real generation (studies/rung_generation.py)"


def log(msg: str) -> None:
    print(f"[{dt.datetime.now().strftime('%H:%M:%S')}] {msg}", flush=True)


def generation(task: str = TASK, size: int = SIZE, seed: int = SEED, pop: int = POP, budget: int = BUDGET,
               protocol: str = FULL) -> list[Body]:
    """The first generation the GA run ``(task, size, seed, pop, budget)`` proposes, shape (pop,)."""
    from autorobotist.run.config import RunConfig, RunContext
    from autorobotist.run.searchers import build_searcher

    cfg = RunConfig(task, size, "ga", budget, protocol, make_protocol(protocol).params(), seed, pop, {}, None)
    return [c.body for c in build_searcher(cfg, RunContext()).ask()]


def read_rows(path: Path | None = None) -> list[dict[str, Any]]:
    """The rows of ``path`` (default :data:`DATA`), each flattened (``_results.flat_row``: its params and
    figures also at the top level); what :func:`jobs_for`, :func:`outcome` and :func:`report` read."""
    return [flat_row(r) for r in read_jsonl(DATA if path is None else path)]


def jobs_for(bodies: list[Body], full_params: dict[str, Any], screen: RungScreen, rows: list[dict[str, Any]],
             protocol: str = FULL, task: str = TASK, size: int = SIZE,
             seed: int = SEED) -> list[tuple[int, str, EvalJob]]:
    """``[(position, "rung" | "full", job)]`` still to run: every rung, then the full jobs best rung first
    (ties: the earlier position; a body whose rung is not measured yet goes last).  ``rows``: shared-format
    rows, flattened or not."""
    rows = [flat_row(r) for r in rows]
    done = {(r["pos"], r["job"]) for r in rows if r.get("fitness") is not None}
    out = [(i, "rung", EvalJob(b, task, size, RUNG_PROTOCOL, screen.params(full_params), seed))
           for i, b in enumerate(bodies) if (i, "rung") not in done]
    rung = latest(rows, "rung")
    order = sorted(range(len(bodies)), key=lambda i: (rung.get(i) is None, -(rung.get(i) or 0.0), i))
    out += [(i, "full", EvalJob(bodies[i], task, size, protocol, dict(full_params), seed))
            for i in order if (i, "full") not in done]
    return out


def newest(rows: list[dict[str, Any]]) -> dict[tuple[int, str], dict[str, Any]]:
    """(position, job) → the newest successful row of it (flattened) on this machine's CPU model; ``rows``:
    shared-format rows, flattened or not."""
    cpu = cpu_model()
    return {(r["pos"], r["job"]): r for r in map(flat_row, rows)
            if r.get("fitness") is not None and r.get("cpu") == cpu}


def latest(rows: list[dict[str, Any]], job: str) -> dict[int, float]:
    """Position → the newest successful fitness of ``job`` ("rung" or "full") on this machine's CPU model."""
    return {pos: float(r["fitness"]) for (pos, kind), r in newest(rows).items() if kind == job}


def run(workers: int, limit: int | None) -> None:
    from autorobotist.evaluation.engine import PoolExecutor

    bodies = generation()
    params = make_protocol(FULL).params()
    todo = jobs_for(bodies, params, SCREEN, [r for r in read_rows() if r.get("cpu") == cpu_model()])
    if limit is not None:
        todo = todo[:limit]
    commit = git_commit()
    log(f"{len(todo)} evaluations to run, {workers} workers, commit {commit}")
    t0 = time.perf_counter()
    with PoolExecutor(workers) as pool:
        for k, (n, r) in enumerate(pool.run([j for _, _, j in todo]), 1):
            pos, kind, _ = todo[n]
            d = r.details
            prm = {"task": r.job.task, "size": r.job.size, "seed": r.job.seed, "pos": pos, "hash": r.job.body.hash,
                   "body": r.job.body.to_text(), "job": kind, "protocol": r.job.protocol,
                   "total_timesteps": r.job.protocol_params.get("total_timesteps")}
            figures = {"fitness": r.fitness, "error": r.error, "wall_s": round(r.wall_s, 2), "cpu_s": d.get("cpu_s"),
                       "env_steps": d.get("env_steps"), "eval_curve": d.get("eval_curve")}
            # one line per finished evaluation, flushed at once; the CPU and load are this machine's, which ran it
            append_row(DATA, make_row(WHAT, prm, figures, commit=commit, load=round(load_average(), 2),
                                      versions=d.get("versions")))
            fit = "error: " + str(r.error) if r.fitness is None else f"{r.fitness:.3f}"
            log(f"{k}/{len(todo)} {kind} body {pos}: {fit} in {r.wall_s:.0f} s; "
                f"elapsed {time.perf_counter() - t0:.0f} s")
    log("done")


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def outcome(rows: list[dict[str, Any]], n: int = POP, screen: RungScreen = SCREEN, top: int = TOP) -> dict[str, Any]:
    """The two runs' records and their comparison, from the newest row of each (position, job) on this CPU.

    ``complete`` is False until every rung and every full job of the ``n`` bodies is measured."""
    rung, full = latest(rows, "rung"), latest(rows, "full")
    best_rows = newest(rows)
    out: dict[str, Any] = {"rungs": len(rung), "fulls": len(full), "n": n,
                           "complete": len(rung) == n and len(full) == n}
    if len(rung) < n:
        return out
    promoted = screen.promote([rung[i] for i in range(n)])
    out["promoted"] = promoted
    if not all(i in full for i in promoted):
        return out
    screened = {i: (full[i] if i in promoted else rung[i]) for i in range(n)}
    out["screened_top"] = sorted(range(n), key=lambda i: (-screened[i], i))[:top]
    cpu = {k: float(v.get("cpu_s") or 0.0) for k, v in best_rows.items()}
    out["screened_cpu_s"] = sum(cpu[(i, "rung")] for i in range(n)) + sum(cpu[(i, "full")] for i in promoted)
    if not out["complete"]:
        return out
    out["full_top"] = sorted(range(n), key=lambda i: (-full[i], i))[:top]
    out["same_best"] = out["full_top"][0] == out["screened_top"][0]
    out["same_top"] = set(out["full_top"]) == set(out["screened_top"])
    out["top_overlap"] = len(set(out["full_top"]) & set(out["screened_top"]))
    out["full_cpu_s"] = sum(cpu[(i, "full")] for i in range(n))
    out["cpu_ratio"] = out["screened_cpu_s"] / out["full_cpu_s"] if out["full_cpu_s"] else float("nan")
    last = screen.steps // 512
    out["prefix_exact"] = sum(best_rows[(i, "rung")]["eval_curve"] == [p for p in best_rows[(i, "full")]["eval_curve"]
                                                                    if p[0] <= last] for i in range(n))
    out["fitness"] = {"rung": [rung[i] for i in range(n)], "full": [full[i] for i in range(n)]}
    return out


def report(rows: list[dict[str, Any]] | None = None) -> str:
    rows = read_rows() if rows is None else [flat_row(r) for r in rows]
    o = outcome(rows)
    mine = [r for r in rows if r.get("cpu") == cpu_model()]
    lines = [
        f"- From `studies/data/rung-generation.jsonl`: {len(rows)} rows, {len(mine)} on this machine's CPU model "
        f"({cpu_model()}; commits {', '.join(sorted({r['commit'] for r in mine})) or '–'}; load "
        + (f"{min(r['load'] for r in mine):.1f}–{max(r['load'] for r in mine):.1f}" if mine else "–") + ").",
        f"- The generation: the first one of `autorobotist run --method ga --task {TASK} --size {SIZE} --seed "
        f"{SEED} --pop-size {POP} --budget {BUDGET}` ({POP} bodies). Full job: `{FULL}`; rung: `{RUNG_PROTOCOL}` with "
        f"the `{FULL}` parameters and total_timesteps {SCREEN.steps:,}; the best {SCREEN.keep} by rung fitness "
        "are promoted.",
        f"- Measured: {o['rungs']} of {POP} rungs, {o['fulls']} of {POP} full evaluations.",
    ]
    if not o["complete"]:
        lines.append("- No comparison yet: it needs every rung and every full evaluation (`run` continues where "
                     "it stopped).")
        return "\n".join(lines)
    fmt = ", ".join
    lines += [
        "",
        "| measure | value |",
        "|---|---|",
        f"| best body, unscreened run | position {o['full_top'][0]} |",
        f"| best body, screened run | position {o['screened_top'][0]} |",
        f"| same best body | {'yes' if o['same_best'] else 'no'} |",
        f"| top {TOP}, unscreened (positions) | {fmt(str(i) for i in o['full_top'])} |",
        f"| top {TOP}, screened (positions) | {fmt(str(i) for i in o['screened_top'])} |",
        f"| top {TOP} shared | {o['top_overlap']} of {TOP} |",
        f"| CPU, screened / unscreened | **{o['cpu_ratio']:.3f}** ({o['screened_cpu_s'] / 60:.1f} / "
        f"{o['full_cpu_s'] / 60:.1f} CPU-minutes) |",
        f"| rung curve = full curve up to the rung | {o['prefix_exact']} of {POP} bodies |",
    ]
    return "\n".join(lines)


def main() -> None:
    ap, _ = run_report_parser(__doc__)
    run_then_report(ap.parse_args(), run, report, RESULTS, SECTION)


if __name__ == "__main__":
    main()
