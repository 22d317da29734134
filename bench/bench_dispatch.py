"""Ray dispatch cost per evaluation on a one-node and a two-node cluster (``debug`` protocol).

Usage::

    .venv/bin/python bench/bench_dispatch.py [--slots 4] [--jobs 400] [--delay 0.05] [--label after]
                                             [--no-write]

A local Ray cluster (``ray.cluster_utils.Cluster``, own temp dir; a 0-CPU head plus worker nodes) with
the same number of slots either on one node or split over two nodes.  Evaluations go through the
experiment path: a :class:`~autorobotist.evaluation.shared.SharedExecutor` over the Ray executor, fed
by 4 threads (like 4 runs in flight) submitting generations of 25 ``debug`` jobs that sleep
``--delay`` s (sleeping measures scheduling only, so more slots than cores is fine).

Dispatch cost per evaluation = (slots × wall − time inside evaluations) / evaluations: the slot time
an evaluation costs beyond itself (driver round trips, node scheduling, idle slots).  With the
executor of this checkout the run is repeated with ``tasks_per_slot`` 1 and 2; run it with
``PYTHONPATH`` pointing at another checkout to measure that code (``--label`` names it; an executor
without ``tasks_per_slot`` runs once per cluster).

The run appends one ``ray-dispatch`` row per cluster and depth (``bench/_results.make_row``) to
``bench/data/dispatch.jsonl`` (``--no-write``: printed only); :func:`report` renders the section
"Ray dispatch cost" of bench/RESULTS.md from the newest run of each label.
"""

from __future__ import annotations

import argparse
import inspect
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "evaluation"))
from _results import append_rows, make_row, read_jsonl, rows_table, run_stamp, runs

SECTION = "## Ray dispatch cost (bench/bench_dispatch.py)"
DATA = Path(__file__).resolve().parent / "data" / "dispatch.jsonl"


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


def render(rows: list[dict]) -> str:
    """The section's text from ``ray-dispatch`` rows."""
    p = rows[0]["params"]
    return "\n".join([
        f"A local Ray cluster (`ray.cluster_utils.Cluster`, own temp dir) with a 0-CPU head and {p['slots']} slots "
        f"either on 1 node or on 2 nodes; {p['jobs']} `debug` evaluations that sleep {p['delay_s']:g} s "
        "(scheduling only) through the experiment path (`SharedExecutor` over the Ray executor, fed by 4 threads = "
        "4 runs in flight, generations of 25). Dispatch = (slots × wall − time inside evaluations) / evaluations; "
        "utilisation = time inside evaluations / (slots × wall). The executor's default is 2 tasks in flight per "
        "slot; \"1 (fixed)\": an executor without the setting. Not measured here: separate machines (network "
        "latency adds to every round trip; queued tasks hide one of the two per evaluation).", "",
        rows_table(rows, [
            ("code", lambda r: r["params"]["label"]), ("nodes", lambda r: str(r["params"]["nodes"])),
            ("slots", lambda r: str(r["params"]["slots"])),
            ("tasks in flight per slot", lambda r: str(r["params"]["tasks_per_slot"] or "1 (fixed)")),
            ("repeat", lambda r: str(r["params"].get("repeat", 1))),
            ("dispatch ms/eval", lambda r: f"{r['figures']['dispatch_ms']:.1f}"),
            ("utilisation", lambda r: f"{100 * r['figures']['util']:.1f}%")])]
        + [f"\nNote: {n}." for n in sorted({r["note"] for r in rows if r.get("note")})])


def report() -> str:
    """The body of the section "Ray dispatch cost" of bench/RESULTS.md: the newest run of each label."""
    newest: dict[str, list[dict]] = {}
    for group in runs(read_jsonl(DATA)).values():
        for label in dict.fromkeys(r["params"]["label"] for r in group):
            newest[label] = [r for r in group if r["params"]["label"] == label]
    rows = [r for group in newest.values() for r in group]
    rows.sort(key=lambda r: (r["params"]["nodes"], r["params"]["tasks_per_slot"] or 0, r["params"]["label"] != "before",
                             r["params"].get("repeat", 1)))
    if not rows:
        return f"No rows yet in `bench/data/{DATA.name}`."
    return f"From `bench/data/{DATA.name}`, the newest run of each code label.\n\n{render(rows)}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--slots", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=400)
    ap.add_argument("--delay", type=float, default=0.05)
    ap.add_argument("--label", default="this checkout")
    ap.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
    args = ap.parse_args()
    from ray_cluster_util import local_cluster

    from autorobotist.evaluation.ray_executor import RayExecutor

    new = "tasks_per_slot" in inspect.signature(RayExecutor).parameters
    depths: list[int | None] = [1, 2] if new else [None]
    jobs = jobs_of(args.jobs, args.delay)
    run = run_stamp()
    rows = []
    for nodes in (1, 2):
        with local_cluster(head_cpus=0) as c:
            for _ in range(nodes):
                c.add_node(num_cpus=args.slots // nodes)
            for depth in depths:
                r = measure(c.address, jobs, depth)
                params = {"label": args.label, "nodes": nodes, "slots": args.slots, "tasks_per_slot": depth,
                          "jobs": args.jobs, "delay_s": args.delay}
                figures = {"evaluations": r["jobs"], "wall_s": r["wall_s"], "dispatch_ms": r["dispatch_ms"],
                           "util": r["util"]}
                rows.append(make_row("ray-dispatch", params, figures, run=run))
                print(f"{nodes} node(s), tasks per slot {depth}: {r['dispatch_ms']:.1f} ms/eval, "
                      f"{100 * r['util']:.1f}% utilisation", flush=True)
    print(render(rows))
    if not args.no_write:
        append_rows(DATA, rows)
        print(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")


if __name__ == "__main__":
    main()
