"""Ray dispatch cost per evaluation on a one-node and a two-node cluster (``debug`` protocol).

Usage::

    .venv/bin/python bench/bench_dispatch.py [--slots 4] [--jobs 400] [--delay 0.05] [--label after]
                                             [--results bench/RESULTS.md]

A local Ray cluster (``ray.cluster_utils.Cluster``, own temp dir; a 0-CPU head plus worker nodes) with
the same number of slots either on one node or split over two nodes.  Evaluations go through the
experiment path: a :class:`~autorobotist.evaluation.shared.SharedExecutor` over the Ray executor, fed
by 4 threads (like 4 runs in flight) submitting generations of 25 ``debug`` jobs that sleep
``--delay`` s (sleeping measures scheduling only, so more slots than cores is fine).

Dispatch cost per evaluation = (slots × wall − time inside evaluations) / evaluations: the slot time
an evaluation costs beyond itself (driver round trips, node scheduling, idle slots).  With the
executor of this branch the run is repeated with ``tasks_per_slot`` 1 and 2; run it with
``PYTHONPATH`` pointing at an older checkout to measure that code (``--label``; the older executor
has no ``tasks_per_slot``).  ``--results`` appends the rows under
``## Ray dispatch cost (bench/bench_dispatch.py)``.
"""

from __future__ import annotations

import argparse
import inspect
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "evaluation"))
from _results import machine_line

HEAD = "## Ray dispatch cost (bench/bench_dispatch.py)"


def jobs_of(n: int, delay: float) -> list:
    import numpy as np

    from autorobotist.design import sample_body
    from autorobotist.evaluation import EvalJob
    from autorobotist.evaluation.protocols import make_protocol

    rng = np.random.default_rng(0)
    params = make_protocol("debug", {"delay_s": delay}).params()
    return [EvalJob(sample_body(5, rng), "Walker-v0", 5, "debug", params, seed=0, tag=f"j{i}") for i in range(n)]


def measure(address: str, jobs: list, tasks_per_slot: int | None) -> dict[str, float]:
    from autorobotist.evaluation.ray_executor import RayExecutor
    from autorobotist.evaluation.shared import SharedExecutor

    opts: dict = {"address": address}
    if tasks_per_slot is not None:
        opts.update(tasks_per_slot=tasks_per_slot, log=lambda m: None)
    elif "tasks_per_slot" in inspect.signature(RayExecutor).parameters:
        opts.update(log=lambda m: None)
    shared = SharedExecutor.create("ray", **opts)  # every slot of the cluster (no --workers cap)
    batches = [jobs[i:i + 25] for i in range(0, len(jobs), 25)]
    lock = threading.Lock()

    def feed() -> None:
        ex = shared.executor("bench")
        while True:
            with lock:
                if not batches:
                    return
                batch = batches.pop()
            for _ in ex.run(batch):
                pass

    threads = [threading.Thread(target=feed) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    u = shared.utilisation()
    shared.close()
    import ray

    ray.shutdown()
    eval_s = u["eval_fraction"] * u["slots"] * u["wall_s"]
    return {"wall_s": u["wall_s"], "jobs": u["jobs"], "slots": u["slots"],
            "dispatch_ms": 1e3 * (u["slots"] * u["wall_s"] - eval_s) / u["jobs"], "util": u["eval_fraction"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--slots", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=400)
    ap.add_argument("--delay", type=float, default=0.05)
    ap.add_argument("--label", default="this branch")
    ap.add_argument("--results", type=Path, default=None)
    args = ap.parse_args()
    from ray_cluster_util import local_cluster

    from autorobotist.evaluation.ray_executor import RayExecutor

    new = "tasks_per_slot" in inspect.signature(RayExecutor).parameters
    depths: list[int | None] = [1, 2] if new else [None]
    jobs = jobs_of(args.jobs, args.delay)
    rows = []
    for nodes in (1, 2):
        with local_cluster(head_cpus=0) as c:
            for _ in range(nodes):
                c.add_node(num_cpus=args.slots // nodes)
            for depth in depths:
                r = measure(c.address, jobs, depth)
                row = (f"| {args.label} | {nodes} | {args.slots} | {depth or '1 (fixed)'} | {int(r['jobs'])} | "
                       f"{r['wall_s']:.1f} | {r['dispatch_ms']:.1f} | {100 * r['util']:.1f}% |")
                print(row, flush=True)
                rows.append(row)
    if args.results:
        text = args.results.read_text() if args.results.exists() else ""
        head = ("| code | nodes | slots | tasks per slot | evaluations | wall s | dispatch ms/eval | utilisation |\n"
                "|---|---:|---:|---:|---:|---:|---:|---:|")
        block = f"- {machine_line()}; `--slots {args.slots} --jobs {args.jobs} --delay {args.delay}`\n\n" \
                f"{head}\n" + "\n".join(rows) + "\n"
        if HEAD not in text:
            text = text.rstrip() + f"\n\n{HEAD}\n\n"
        start = text.index(HEAD) + len(HEAD)
        nxt = text.find("\n## ", start)
        end = nxt if nxt != -1 else len(text)
        text = text[:end].rstrip() + "\n\n" + block + text[end:]
        args.results.write_text(text)


if __name__ == "__main__":
    main()
