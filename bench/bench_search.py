"""Search-run benchmarks.

1. GA bookkeeping per generation, excluding evaluation (ask + tell at population 25, instant fitness);
2. run-store overhead per evaluation record (one transactional write, synchronous=FULL, WAL);
3. pool scaling: throughput of 8 open-loop evaluations with 2 workers over 1 worker (goal ≥ 1.8);
4. a GA run on Walker-v0 5×5, open-loop protocol, 100 evaluations on 2 workers: wall time and
   evaluations per hour.

Each measurement is one row (``bench/_results.make_row``) appended to ``bench/data/search.jsonl``
(``--no-write``: printed only); :func:`report` renders the section "Search runs" of bench/RESULTS.md from
the newest run's rows.

Usage: .venv/bin/python bench/bench_search.py [--skip-run] [--no-write]
Run it on an otherwise idle machine: 3 and 4 measure wall time.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import append_rows, make_row, newest_run_of, rows_table, run_stamp

from autorobotist.design import sample_body
from autorobotist.evaluation import EvalJob, PoolExecutor, evaluate
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.runner import RunConfig, start_run
from autorobotist.search.base import Evaluated
from autorobotist.search.ga import GAConfig, GeneticAlgorithm
from autorobotist.store.run import EvalRecord, RunStore

DATA = Path(__file__).resolve().parent / "data" / "search.jsonl"
SECTION = "## Search runs (bench/bench_search.py)"


def ga_bookkeeping(gens: int = 40) -> float:
    """Median ms per generation of ask + tell (population 25), fitness given instantly."""
    ga = GeneticAlgorithm(GAConfig(size=5), 25 * gens * 3, np.random.default_rng(0))
    times = []
    idx = 0
    for _ in range(gens):
        t = time.perf_counter()
        batch = ga.ask()
        ev = [Evaluated(c, float(c.body.n_actuators), None, idx + i) for i, c in enumerate(batch)]
        ga.tell(ev)
        times.append(time.perf_counter() - t)
        idx += len(batch)
    return statistics.median(times[1:]) * 1000


def store_overhead(n: int = 300) -> float:
    """Median ms per evaluation record written (one transaction each)."""
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as d:
        store = RunStore.create(Path(d) / "r", {"bench": True})
        times = []
        for i in range(n):
            b = sample_body(5, rng)
            rec = EvalRecord(i, i // 25, i % 25, b.to_list(), b.hash, None, "mutation", {"path": "B"}, 1.0, None,
                             "open-loop", {"n_random": 8}, 0, 10.0, False, {"env_steps": 6000})
            t = time.perf_counter()
            store.write_evaluation(rec)
            times.append(time.perf_counter() - t)
        store.close()
    return statistics.median(times) * 1000


def pool_scaling(n: int = 8) -> tuple[float, float, float]:
    """(wall with 1 worker, wall with 2 workers, ratio) for n open-loop evaluations."""
    proto = make_protocol("open-loop")
    rng = np.random.default_rng(1)
    jobs = [EvalJob(sample_body(5, rng), "Walker-v0", 5, proto.name, proto.params(), 0) for _ in range(n)]
    walls = []
    for workers in (1, 2):
        with PoolExecutor(workers) as pool:
            evaluate(jobs[:1], pool)  # start the workers (spawn + imports) outside the timing
            if workers == 2:
                evaluate(jobs[1:3], pool)
            t = time.perf_counter()
            evaluate(jobs, pool)
            walls.append(time.perf_counter() - t)
    return walls[0], walls[1], walls[0] / walls[1]


def ga_run(budget: int = 100) -> tuple[float, float]:
    proto = make_protocol("open-loop")
    cfg = RunConfig("Walker-v0", 5, "ga", budget, proto.name, proto.params(), 0)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        out = start_run(cfg, Path(d) / "r", workers=2, progress=False)
        wall = time.perf_counter() - t
    return wall, out.evaluations / wall * 3600


MEASURES = {
    "ga-bookkeeping": (lambda p: f"GA bookkeeping per generation (ask + tell, population {p['population']})",
                       lambda f: f"{f['ms_per_generation']:.2f} ms", "< 10 ms"),
    "store-write": (lambda p: "run-store write per evaluation record", lambda f: f"{f['ms_per_record']:.2f} ms",
                    "< 5 ms"),
    "pool-scaling": (lambda p: f"pool scaling, {p['evaluations']} {p['protocol']} evaluations",
                     lambda f: f"{f['ratio']:.2f}× (1 worker {f['wall_1_worker_s']:.1f} s, 2 workers "
                               f"{f['wall_2_workers_s']:.1f} s)", "≥ 1.8×"),
    "ga-run": (lambda p: f"GA, {p['task']} {p['size']}×{p['size']}, {p['protocol']}, {p['budget']} evaluations, "
                         f"{p['workers']} workers",
               lambda f: f"{f['wall_s']:.0f} s wall, {f['evaluations_per_hour']:.0f} evaluations/hour", ""),
}
"""Row ``what``: (the measurement's label from its params, its value from its figures, the goal)."""


def render(rows: list[dict]) -> str:
    """The section's table from search rows."""
    return rows_table([r for r in rows if r["what"] in MEASURES], [
        ("measurement", lambda r: MEASURES[r["what"]][0](r["params"])),
        ("value", lambda r: MEASURES[r["what"]][1](r["figures"])),
        ("goal", lambda r: MEASURES[r["what"]][2])])


def report() -> str:
    """The body of the section "Search runs" of bench/RESULTS.md, from the newest run's rows."""
    rows, line = newest_run_of(DATA)
    return f"{line}\n\n{render(rows)}" if rows else line


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-run", action="store_true", help="skip the 100-evaluation GA run")
    ap.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
    args = ap.parse_args()
    run = run_stamp()
    rows = [make_row("ga-bookkeeping", {"population": 25, "generations": 40},
                     {"ms_per_generation": ga_bookkeeping()}, run=run),
            make_row("store-write", {"records": 300}, {"ms_per_record": store_overhead()}, run=run)]
    w1, w2, ratio = pool_scaling()
    rows.append(make_row("pool-scaling", {"evaluations": 8, "protocol": "open-loop", "task": "Walker-v0", "size": 5},
                         {"wall_1_worker_s": w1, "wall_2_workers_s": w2, "ratio": ratio}, run=run))
    if not args.skip_run:
        wall, per_hour = ga_run()
        rows.append(make_row("ga-run", {"task": "Walker-v0", "size": 5, "protocol": "open-loop", "budget": 100,
                                        "workers": 2}, {"wall_s": wall, "evaluations_per_hour": per_hour}, run=run))
    print(render(rows))
    if not args.no_write:
        append_rows(DATA, rows)
        print(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")


if __name__ == "__main__":
    main()
