"""The agent overhead benchmark's section (bench/bench_agent.py), on synthetic rows."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_agent as b


def test_the_section_gives_overhead_per_grid_and_prompt_sizes_per_operation(row, rows_in):
    params = {"budget": 50, "task": "Walker-v0", "backend": "offline", "protocol": "debug"}

    def one(size: int, run: str, overhead: float, prompts: dict) -> dict:
        return row("agent-overhead", {"size": size, **params},
                   {"generations": 2, "overhead_median_ms": overhead, "overhead_max_ms": 2 * overhead,
                    "llm_calls_per_generation": 9.25, "backend_s": 1.5, "prompt_chars_median": prompts}, run=run)

    rows_in(b, [one(5, "r1", 999.0, {"add": 1}),
                one(10, "r2", 30.4, {"add": 800, "merge": 40}), one(5, "r2", 12.6, {"add": 400})])
    text = b.report()
    assert "999 ms" not in text and "(1 earlier run in the file)" in text
    lines = text.splitlines()
    grid = [line for line in lines if line.startswith(("| 5×5", "| 10×10"))]
    assert grid == ["| 5×5 | 2 | 13 ms, 25 ms | 9.2 | 1.50 s |", "| 10×10 | 2 | 30 ms, 61 ms | 9.2 | 1.50 s |"]
    assert "| operation | 5×5 chars | 5×5 ≈tokens | 10×10 chars | 10×10 ≈tokens |" in lines
    assert "| add | 400 | 100 | 800 | 200 |" in lines and "| merge | 0 | 0 | 40 | 10 |" in lines
