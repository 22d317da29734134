"""The simulator speed benchmark's rows and section (bench/bench_sim.py), on synthetic rows."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_sim as b


def test_a_run_gives_one_row_per_cell_with_the_median_and_range_of_the_per_body_ratios():
    args = argparse.Namespace(bodies=3, steps=100, seed=0)
    rates = {("Walker-v0", 5): {"stock": [100.0, 200.0, 300.0], "patched": [300.0, 400.0, 1200.0]}}
    rows = b.run_rows(args, {"stock": "stock", "patched": "p1"}, rates, {("Walker-v0", 5): 2}, None,
                      {"stock": 10.0, "patched": 4.0}, (1.0, 2.0))
    speed = [r for r in rows if r["what"] == "sim-speed"]
    assert len(speed) == 1 and len({r["run"] for r in rows}) == 1
    f = speed[0]["figures"]
    assert (f["stock_steps_per_s"], f["patched_steps_per_s"]) == (200.0, 400.0)
    assert (f["speedup_median"], f["speedup_min"], f["speedup_max"], f["unstable"]) == (3.0, 2.0, 4.0, 2)
    assert (speed[0]["load"], speed[0]["load_end"]) == (1.0, 2.0)
    assert [r["figures"]["core_hours"] for r in rows if r["what"] == "sim-table1-core-hours"] == [10.0, 4.0]


def _run(row, run: str, speedup: float) -> list[dict]:
    builds = {"stock": "stock", "patched": "p1"}
    return [row("sim-speed", {"task": "Walker-v0", "size": 5, "bodies": 2, "steps": 50, "seed": 0, "builds": builds},
                {"stock_steps_per_s": 100, "patched_steps_per_s": 100 * speedup, "speedup_median": speedup,
                 "speedup_min": speedup - 0.5, "speedup_max": speedup + 0.5, "unstable": 0}, run=run),
            row("sim-ppo-short", {"build": "stock", "train_steps": 1024, "body": "biped", "task": "Walker-v0",
                                  "size": 5},
                {"train_cpu_ms_per_step": 3.0, "eval_cpu_s_per_episode": 1.0, "paper_cpu_min_extrapolated": 30.0,
                 "fitness": 0.25}, run=run),
            row("sim-ppo-short", {"build": "p1", "train_steps": 1024, "body": "biped", "task": "Walker-v0", "size": 5},
                {"train_cpu_ms_per_step": 1.5, "eval_cpu_s_per_episode": 0.0, "paper_cpu_min_extrapolated": 10.0,
                 "fitness": 0.5}, run=run)]


def test_the_section_shows_the_newest_run_and_the_stock_speeds_the_cost_model_reads(row, rows_in):
    rows_in(b, _run(row, "r1", 2.0) + _run(row, "r2", 3.0))
    rows_in(b, [row("sim-speed-stock", {"task": "Jumper-v0", "size": 10, "bodies": 5, "steps": 1000},
                    {"steps_per_s_median": 314, "steps_per_s_min": 278, "steps_per_s_max": 359}),
                row("sim-speedup", {"task": "Jumper-v0", "size": 10}, {"speedup_median": 2.36})], attr="SOURCES")
    text = b.report()
    assert "(1 earlier run in the file)" in text
    assert "**3.00×** (2.50–3.50)" in text and "**2.00×**" not in text
    assert "| training CPU ms per env step | 3.000 | 1.500 | 2.00× |" in text
    assert "| CPU s per 500-step evaluation episode | 1.00 | 0.00 | n/a |" in text
    assert "| fitness of this run | 0.25 | 0.5 | DIFFERENT |" in text
    assert "| Jumper-v0 | 10×10 | 5 × 1000 | 314 (278–359) |" in text
    assert text.count("### Stock speeds the cost model uses") == 1


def test_ratios_a_row_states_take_the_place_of_those_of_its_rounded_figures(row):
    rows = _run(row, "r1", 2.0)
    rows[1]["figures"]["ratios"] = {"train_cpu_ms_per_step": 2.04}
    assert "| training CPU ms per env step | 3.000 | 1.500 | 2.04× |" in b.render(rows)
