"""The dry-run benchmark's rows and section (bench/bench_dryrun.py)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_dryrun as b


def test_a_row_holds_the_dry_runs_estimate_and_the_section_renders_it(tmp_path, monkeypatch, rows_in):
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "patched")
    one = b.row("paper-table1", "patched", 30.0, None, tmp_path, 1, run="r1")
    two = b.row("paper-table1", "patched", 30.0, None, tmp_path, 2, run="r1")
    f = one["figures"]
    assert f["core_hours"] > 0 and f["held_core_hours"] is None and f["critical_chain"]
    assert f["wall_s"]["16"] >= f["wall_s"]["256"] >= f["critical_path_s"] > 0
    assert two["figures"]["held_core_hours"] >= two["figures"]["core_hours"]
    rows_in(b, [one, two])
    lines = b.report().splitlines()
    body = [line for line in lines if line.startswith("| paper-table1 |")]
    assert len(body) == 2 and body[0].split(" | ")[6] == "–" and body[1].split(" | ")[6] != "–"
    assert body[0].split(" | ")[5] == f"{f['core_hours']:,.1f}"
    assert f"| {' → '.join(f['critical_chain'])} |" in body[0]
