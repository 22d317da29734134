"""Search-run benchmarks.

1. GA bookkeeping per generation, excluding evaluation (ask + tell at population 25, instant fitness);
2. run-store overhead per evaluation record (one transactional write, synchronous=FULL, WAL);
3. pool scaling: throughput of 8 open-loop evaluations with 2 workers over 1 worker (goal ≥ 1.8);
4. a GA run on Walker-v0 5×5, open-loop protocol, 100 evaluations on 2 workers: wall time and
   evaluations per hour.

Usage: .venv/bin/python bench/bench_search.py [--skip-run] [--results bench/RESULTS.md]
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
from _results import machine_line, write_section

from autorobotist.design import sample_body
from autorobotist.evaluation import EvalJob, PoolExecutor, evaluate
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.runner import RunConfig, start_run
from autorobotist.search.base import Evaluated
from autorobotist.search.ga import GAConfig, GeneticAlgorithm
from autorobotist.store.run import EvalRecord, RunStore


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-run", action="store_true", help="skip the 100-evaluation GA run")
    ap.add_argument("--results", type=Path, default=None)
    args = ap.parse_args()
    head = machine_line()
    book = ga_bookkeeping()
    store = store_overhead()
    w1, w2, ratio = pool_scaling()
    lines = [
        "| measurement | value | goal |", "|---|---:|---:|",
        f"| GA bookkeeping per generation (ask + tell, population 25) | {book:.2f} ms | < 10 ms |",
        f"| run-store write per evaluation record | {store:.2f} ms | < 5 ms |",
        f"| pool scaling, 8 open-loop evaluations: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s | {ratio:.2f}× | ≥ 1.8× |",
    ]
    if not args.skip_run:
        wall, per_hour = ga_run()
        lines.append(f"| GA, Walker-v0 5×5, open-loop, 100 evaluations, 2 workers | {wall:.0f} s wall, "
                     f"{per_hour:.0f} evaluations/hour | |")
    table = "\n".join(lines)
    print(head)
    print(table)
    if args.results:
        write_section(args.results, "## Search runs (bench/bench_search.py)", f"{head}.\n\n{table}\n")


if __name__ == "__main__":
    main()
