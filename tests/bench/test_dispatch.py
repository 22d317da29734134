"""The Ray dispatch benchmark's section (bench/bench_dispatch.py), on synthetic rows."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_dispatch as b


def _row(row, label: str, run: str, nodes: int, depth: int | None, ms: float) -> dict:
    return row("ray-dispatch", {"label": label, "nodes": nodes, "slots": 4, "tasks_per_slot": depth, "jobs": 400,
                                "delay_s": 0.05}, {"dispatch_ms": ms, "util": 0.9}, run=run)


def test_the_section_shows_the_newest_run_of_each_label_one_node_first(row, rows_in):
    rows_in(b, [_row(row, "old", "r1", 2, None, 20.0), _row(row, "old", "r1", 1, None, 11.0),
                _row(row, "new", "r2", 1, 2, 99.0), _row(row, "new", "r3", 2, 2, 6.5),
                _row(row, "new", "r3", 1, 1, 7.5)])
    text = b.report()
    assert "99.0" not in text
    body = [line for line in text.splitlines() if line.startswith(("| old", "| new"))]
    assert body == ["| old | 1 | 4 | 1 (fixed) | 1 | 11.0 | 90.0% | commit abc1234, Test CPU, load 0.50, r1 |",
                    "| new | 1 | 4 | 1 | 1 | 7.5 | 90.0% | commit abc1234, Test CPU, load 0.50, r3 |",
                    "| old | 2 | 4 | 1 (fixed) | 1 | 20.0 | 90.0% | commit abc1234, Test CPU, load 0.50, r1 |",
                    "| new | 2 | 4 | 2 | 1 | 6.5 | 90.0% | commit abc1234, Test CPU, load 0.50, r3 |"]


def test_no_rows_say_so(rows_in):
    rows_in(b, [])
    assert b.report() == "No rows yet in `bench/data/bench_dispatch-DATA.jsonl`."
