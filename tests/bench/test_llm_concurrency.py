"""The LLM concurrency benchmark's section (bench/bench_llm_concurrency.py), on synthetic rows."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_llm_concurrency as b


def _rows(row, same: bool) -> list[dict]:
    return [row("llm-concurrency", {"concurrency": n, "delay_s": 0.5, "task": "Walker-v0", "size": 5},
                {"ask_s": ask, "generation_s": ask + 2, "calls": {"propose": 5, "add": 1},
                 "identical_across_batched": same})
            for n, ask in ((4, 4.0), (1, 8.0), (2, 6.0))]


def test_the_section_gives_each_concurrency_against_one_at_a_time(row, rows_in):
    rows_in(b, _rows(row, True))
    text = b.report()
    body = [line for line in text.splitlines() if line[:3] in ("| 1", "| 2", "| 4")]
    assert body == ["| 1 | 8.00 s | 1.00× | 10.00 s | 1.00× |", "| 2 | 6.00 s | 0.75× | 8.00 s | 0.80× |",
                    "| 4 | 4.00 s | 0.50× | 6.00 s | 0.60× |"]
    assert "sleeping 0.5 s per call" in text
    assert "Calls of generation 1: 5 propose, 1 add. Candidates and record texts identical across the " \
           "concurrencies above 1: yes." in text


def test_the_section_says_so_when_the_batched_runs_differ(row):
    assert "concurrencies above 1: NO." in b.render(_rows(row, False))
