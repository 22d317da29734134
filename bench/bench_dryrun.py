"""What ``autorobotist experiment paper-table1 / paper-table2 --dry-run`` estimates.

For each shipped paper config: core-hours, the critical path (the longest chain of runs, each
generation waiting for its slowest body and then its LLM calls) and the wall time on 16 / 64 / 256
workers = max(core-hours / workers, critical path), with the patched and the stock simulator, at LLM
latencies 0 / 30 / 60 s per call, with the agent's Propose calls one at a time
(``llm_concurrency: 1``) against the default 5, and with 2 and 4 cores per evaluation.  Nothing is run:
this is the cost model of ``experiment/cost.py`` applied to the plans, so its numbers are the dry-run's.

Usage: .venv/bin/python bench/bench_dryrun.py [--results bench/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import write_section

from autorobotist.experiment import ExperimentSpec, find_config, plan_experiment
from autorobotist.experiment.cost import format_duration
from autorobotist.experiment.plan import estimate

CONFIGS = ("paper-table1", "paper-table2")
WORKERS = (16, 64, 256)


def _spec(name: str, concurrency: int | None) -> ExperimentSpec:
    spec = ExperimentSpec.load(find_config(name))
    if concurrency is not None:
        for v in spec.variants:
            if v.method == "auto":
                v.options["llm_concurrency"] = concurrency
    return spec


def row(name: str, simulator: str, latency: float, concurrency: int | None, out: Path, cores: int = 1) -> str:
    os.environ["AUTOROBOTIST_SIMULATOR"] = simulator
    spec = _spec(name, concurrency)
    spec.cores_per_eval = cores
    est = estimate(spec, plan_experiment(spec, out / name), latency)
    walls = " | ".join(format_duration(est.wall_s(n)) for n in WORKERS)
    chain = " → ".join(est.chain)
    conc = "default (5)" if concurrency is None else str(concurrency)
    held = f"{est.held_s_todo / 3600:,.1f}" if cores > 1 else "–"
    return (f"| {name} | {simulator} | {latency:g} s | {conc} | {cores} | {est.core_s / 3600:,.1f} | {held} | "
            f"{format_duration(est.critical_s)} | {walls} | {chain} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--results", type=Path, default=None)
    args = ap.parse_args()
    saved = os.environ.get("AUTOROBOTIST_SIMULATOR")
    lines = ["| config | simulator | LLM latency | llm_concurrency | cores_per_eval | core-hours | core-hours held | "
             "critical path | 16 workers | 64 workers | 256 workers | critical chain |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for name in CONFIGS:
            for simulator, latency, conc, cores in (("patched", 30.0, None, 1), ("patched", 0.0, None, 1),
                                                    ("patched", 60.0, None, 1), ("patched", 30.0, 1, 1),
                                                    ("patched", 30.0, None, 2), ("patched", 30.0, None, 4),
                                                    ("stock", 30.0, None, 1)):
                lines.append(row(name, simulator, latency, conc, Path(tmp), cores))
    if saved is None:
        os.environ.pop("AUTOROBOTIST_SIMULATOR", None)
    else:
        os.environ["AUTOROBOTIST_SIMULATOR"] = saved
    table = "\n".join(lines)
    print(table)
    if args.results:
        write_section(args.results, "## Dry-run wall time (bench/bench_dryrun.py)",
                      "The cost model of `experiment/cost.py` (calibration table there: the simulator's speeds "
                      "from the reference machine, a 2-CPU Intel Xeon, the PPO loop's learner and env side and the "
                      "2-core terms from the project's 2-vCPU AMD EPYC VM) applied to the shipped paper configs, as "
                      "`autorobotist experiment NAME --dry-run [--llm-latency S]` prints it (`cores_per_eval` set "
                      "in the config); nothing is run. Wall = max(core-hours / workers, critical path); with "
                      "`cores_per_eval` c each evaluation holds c cores for its wall, so the work-bound walls "
                      "spread the core-hours held. The 2-core terms were measured; at 4 cores the model extends "
                      "them (the lock-step barrier then waits for more groups: optimistic).\n\n" + table + "\n")


if __name__ == "__main__":
    main()
