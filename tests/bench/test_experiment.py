"""The experiment benchmark's section (bench/bench_experiment.py), on synthetic rows."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_experiment as b


def test_the_section_gives_utilisation_ray_overhead_and_every_whole_experiment(row, rows_in):
    whole = row("experiment-end-to-end", {"config": "quick-table1", "runs": 14, "evaluations": 1400,
                                          "protocol": "light open-loop", "executor": "pool", "workers": 2},
                {"wall_s": 1991, "cpu_s": 2400, "core_hours": 0.67, "cores_used": 1.21, "dry_run_core_hours": 0.72},
                run="r1", note="by hand")
    util = row("experiment-utilisation", {"executor": "pool", "workers": 2, "protocol": "debug, delay 0.2 s",
                                          "runs_in_flight": 2, "runs": 4, "budget": 50},
               {"evaluations": 200, "wall_s": 20.64, "eval_ms": 204.6, "util": 0.9925, "util_total": 0.8,
                "dispatch_ms": 1.44},
               run="r2")
    ovh = [row("ray-overhead", {"path": path, "in_flight": n, "evaluations": 300}, {"wall_ms": ms}, run="r2")
           for path, n, ms in (("inline", 1, 0.2), ("ray", 1, 3.7), ("ray", 2, 3.5))]
    rows_in(b, [whole, util, *ovh])
    lines = b.report().splitlines()
    assert "| pool | 2 | debug, delay 0.2 s | 4 | 2 | 200 | 20.6 | 205 | 99.2% (80.0%) | 1.4 |" in lines
    assert "| in-process (`InlineExecutor`) | 0.20 ms | — |" in lines
    assert "| Ray task, one at a time (round trip) | 3.70 ms | 3.50 ms |" in lines
    assert "| Ray tasks, 2 in flight (throughput) | 3.50 ms | 3.30 ms |" in lines
    assert any(line.startswith("| `quick-table1` | 14, 1,400 light open-loop | pool, 2 workers | 33 min 11 s |")
               for line in lines)
