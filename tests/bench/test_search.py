"""The search-run benchmark's section (bench/bench_search.py), on synthetic rows."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_search as b


def test_the_section_labels_each_measurement_with_its_value_and_goal(row, rows_in):
    rows_in(b, [row("ga-bookkeeping", {"population": 25, "generations": 40}, {"ms_per_generation": 9.0}, run="r1"),
                row("ga-bookkeeping", {"population": 30, "generations": 40}, {"ms_per_generation": 2.345}, run="r2"),
                row("pool-scaling", {"evaluations": 8, "protocol": "open-loop", "task": "Walker-v0", "size": 5},
                    {"wall_1_worker_s": 90.0, "wall_2_workers_s": 50.0, "ratio": 1.8}, run="r2"),
                row("something-else", {}, {}, run="r2")])
    lines = b.report().splitlines()
    assert "| GA bookkeeping per generation (ask + tell, population 30) | 2.35 ms | < 10 ms |" in lines
    assert "| pool scaling, 8 open-loop evaluations | 1.80× (1 worker 90.0 s, 2 workers 50.0 s) | ≥ 1.8× |" in lines
    assert sum(line.startswith("| ") for line in lines) == 3  # the head and two measurements
