"""The learning-rate schedule study's queue and statistics (studies/lr_schedule.py), on synthetic rows."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "studies"))

import lr_schedule as b


def _row(task: str, h: str, seed: int, proto: str, fit: float | None, cpu: str = "AMD EPYC (AVX2)") -> dict:
    """A row in the shared format (bench/_results.py) as the study writes it."""
    return {"what": b.WHAT, "params": {"task": task, "hash": h, "seed": seed, "protocol": proto}, "commit": "c",
            "cpu": cpu, "load": 1.0, "time": "2026-01-01T00:00:00+00:00", "figures": {"fitness": fit}}


def test_the_queue_runs_both_schedules_of_a_pair_back_to_back_round_the_tasks() -> None:
    jobs = b.planned_jobs()
    assert len(jobs) == 72  # 3 tasks x 6 bodies x 2 seeds x 2 schedules
    for (e1, p1, s1), (e2, p2, s2) in zip(jobs[::2], jobs[1::2], strict=True):
        assert (p1, p2) == ("paper", "paper-decay") and s1 == s2 and e1["body"].hash == e2["body"].hash
    assert [e["task"] for e, _, _ in jobs[:6:2]] == list(b.TASKS)
    assert [s for _, _, s in jobs[::18]] == [0, 1, 0, 1]  # blocks of 3 bodies x 3 tasks, seed 0 then 1
    first = jobs[:2 * b.DECIDE_AT]  # the pairs the verdict waits for: 3 bodies per task, both seeds each
    bodies = {(e["task"], e["body"].hash) for e, _, _ in first}
    assert len(bodies) == 9 and {(e["task"], e["body"].hash, s) for e, _, s in first} == {
        (t, h, s) for t, h in bodies for s in b.SEEDS}


def test_a_rerun_skips_the_planned_jobs_that_rows_with_a_fitness_hold() -> None:
    jobs = b.planned_jobs()
    rows = [_row(e["task"], e["body"].hash, s, p, 1.0) for e, p, s in jobs[:5]]
    rows.append(_row(jobs[5][0]["task"], jobs[5][0]["body"].hash, jobs[5][2], jobs[5][1], None))  # failed: redone
    assert b.todo_jobs(rows) == jobs[5:]


def test_pairs_need_both_schedules_on_one_cpu_and_the_newest_row_wins() -> None:
    rows = [
        _row("Walker-v0", "a", 0, "paper", 1.0), _row("Walker-v0", "a", 0, "paper-decay", 2.0),
        _row("Walker-v0", "a", 0, "paper-decay", 3.0),  # computed again: the newest wins
        _row("Walker-v0", "b", 0, "paper", 1.0),  # no decay partner
        _row("Walker-v0", "c", 0, "paper", 1.0), _row("Walker-v0", "c", 0, "paper-decay", 2.0, cpu="Xeon"),
    ]
    assert b.pairs(rows)["Walker-v0"] == [(1.0, 3.0, "a", 0)]


def test_summary_finds_a_known_shift_and_the_verdict_waits_for_enough_pairs() -> None:
    rows = []
    for i in range(20):  # decay = paper + 1 (+ small noise): the interval must exclude 0
        rows += [_row("Carrier-v0", f"h{i}", 0, "paper", float(i)),
                 _row("Carrier-v0", f"h{i}", 0, "paper-decay", i + 1.0 + 0.01 * (i % 3))]
    s = b.summary(rows)
    assert s["Carrier-v0"]["n"] == 20 and s["pooled"]["n"] == 20 and s["Walker-v0"]["n"] == 0
    assert s["pooled"]["diff"] == pytest.approx(1.01, abs=0.01)
    lo, hi = s["pooled"]["diff_ci"]
    assert 0.99 <= lo <= hi <= 1.03
    assert s["pooled"]["rho"] == pytest.approx(1.0)
    assert "scores higher" in b.verdict(s["pooled"])
    few = b.summary(rows[:10])
    assert "No verdict yet: 5 of the 18" in b.verdict(few["pooled"])
    same = [dict(r, figures={"fitness": float(i // 2 % 7)}) for i, r in enumerate(rows)]  # no shift at all
    assert "No difference" in b.verdict(b.summary(same)["pooled"])
