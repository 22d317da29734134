"""What ``autorobotist experiment paper-table1 / paper-table2 --dry-run`` estimates.

For each shipped paper config: core-hours, the critical path (the longest chain of runs, each
generation waiting for its slowest body and then its LLM calls) and the wall time on 16 / 64 / 256
workers = max(core-hours / workers, critical path), with the patched and the stock simulator, at LLM
latencies 0 / 30 / 60 s per call, with the agent's Propose calls one at a time
(``llm_concurrency: 1``) against the default 5, and with 2 and 4 cores per evaluation.  Nothing is run:
this is the cost model of ``experiment/cost.py`` applied to the plans, so its numbers are the dry-run's.

One row per (config, setting) (``bench/_results.make_row``) is appended to ``bench/data/dryrun.jsonl``
(``--no-write``: printed only); :func:`report` renders the section "Dry-run wall time" of bench/RESULTS.md
from the newest run's rows.  The rows' commit names the calibration (``experiment/calibration.json``) used.

Usage: .venv/bin/python bench/bench_dryrun.py [--no-write]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import append_rows, make_row, newest_run_of, rows_table, run_stamp

from autorobotist.experiment import ExperimentSpec, find_config, plan_experiment
from autorobotist.experiment.cost import format_duration
from autorobotist.experiment.plan import estimate

CONFIGS = ("paper-table1", "paper-table2")
WORKERS = (16, 64, 256)
SETTINGS = (("patched", 30.0, None, 1), ("patched", 0.0, None, 1), ("patched", 60.0, None, 1), ("patched", 30.0, 1, 1),
            ("patched", 30.0, None, 2), ("patched", 30.0, None, 4), ("stock", 30.0, None, 1))
"""(simulator, LLM latency s, llm_concurrency (None: the default), cores_per_eval) of each row per config."""
DATA = Path(__file__).resolve().parent / "data" / "dryrun.jsonl"
SECTION = "## Dry-run wall time (bench/bench_dryrun.py)"
INTRO = ("The cost model of `experiment/cost.py` (its constants in `experiment/calibration.json`, computed from "
         "bench/data by `python bench/run.py calibrate`) applied to the shipped paper configs, as "
         "`autorobotist experiment NAME --dry-run [--llm-latency S]` prints it (`cores_per_eval` set in the "
         "config); nothing is run, so the rows' commit names the calibration. Wall = max(core-hours / workers, "
         "critical path); with `cores_per_eval` c each evaluation holds c cores for its wall, so the work-bound "
         "walls spread the core-hours held. The 2-core terms were measured; at 4 cores the model extends them "
         "(the lock-step barrier then waits for more groups: optimistic).")


def _spec(name: str, concurrency: int | None) -> ExperimentSpec:
    spec = ExperimentSpec.load(find_config(name))
    if concurrency is not None:
        for v in spec.variants:
            if v.method == "auto":
                v.options["llm_concurrency"] = concurrency
    return spec


def row(name: str, simulator: str, latency: float, concurrency: int | None, out: Path, cores: int = 1,
        run: str | None = None) -> dict:
    """The dry-run estimate of config ``name`` under one setting, as a row."""
    os.environ["AUTOROBOTIST_SIMULATOR"] = simulator
    spec = _spec(name, concurrency)
    spec.cores_per_eval = cores
    est = estimate(spec, plan_experiment(spec, out / name), latency)
    return make_row("dry-run", {"config": name, "simulator": simulator, "llm_latency_s": latency,
                                "llm_concurrency": concurrency, "cores_per_eval": cores},
                    {"core_hours": est.core_s / 3600, "held_core_hours": est.held_s_todo / 3600 if cores > 1 else None,
                     "critical_path_s": est.critical_s, "wall_s": {str(n): est.wall_s(n) for n in WORKERS},
                     "critical_chain": list(est.chain)}, run=run)


def render(rows: list[dict]) -> str:
    """The section's text from dry-run rows."""
    def held(r: dict) -> str:
        h = r["figures"]["held_core_hours"]
        return "–" if h is None else f"{h:,.1f}"

    walls = [(f"{n} workers", lambda r, n=n: format_duration(r["figures"]["wall_s"][str(n)])) for n in WORKERS]
    return INTRO + "\n\n" + rows_table(rows, [
        ("config", lambda r: r["params"]["config"]), ("simulator", lambda r: r["params"]["simulator"]),
        ("LLM latency", lambda r: f"{r['params']['llm_latency_s']:g} s"),
        ("llm_concurrency", lambda r: "default (5)" if r["params"]["llm_concurrency"] is None
         else str(r["params"]["llm_concurrency"])),
        ("cores_per_eval", lambda r: str(r["params"]["cores_per_eval"])),
        ("core-hours", lambda r: f"{r['figures']['core_hours']:,.1f}"), ("core-hours held", held),
        ("critical path", lambda r: format_duration(r["figures"]["critical_path_s"])), *walls,
        ("critical chain", lambda r: " → ".join(r["figures"]["critical_chain"]))])


def report() -> str:
    """The body of the section "Dry-run wall time" of bench/RESULTS.md, from the newest run's rows."""
    rows, line = newest_run_of(DATA)
    return f"{line}\n\n{render(rows)}" if rows else line


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-write", action="store_true", help=f"print the rows; append nothing to {DATA.name}")
    args = ap.parse_args()
    saved = os.environ.get("AUTOROBOTIST_SIMULATOR")
    run = run_stamp()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [row(name, simulator, latency, conc, Path(tmp), cores, run=run)
                for name in CONFIGS for simulator, latency, conc, cores in SETTINGS]
    if saved is None:
        os.environ.pop("AUTOROBOTIST_SIMULATOR", None)
    else:
        os.environ["AUTOROBOTIST_SIMULATOR"] = saved
    print(render(rows))
    if not args.no_write:
        append_rows(DATA, rows)
        print(f"appended {len(rows)} rows to {DATA}; python bench/run.py report rewrites the page")


if __name__ == "__main__":
    main()
