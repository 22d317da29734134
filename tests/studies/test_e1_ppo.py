"""EvoGym 1.0's PPO beside ``paper`` (studies/e1_ppo.py): the queue, the report's statistics on synthetic rows,
and the vendored IK/E1 code (studies/vendor/e1_ppo) training a Walker 5×5 body in a process of its own."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "studies"))

import e1_ppo as b  # noqa: E402

BIPED = [[1, 1, 1, 1, 1], [1, 3, 3, 3, 1], [1, 4, 0, 4, 1], [1, 4, 0, 4, 1], [3, 3, 0, 3, 3]]
"""``RRRRR/RHHHR/RV.VR/RV.VR/HH.HH`` as EvoGym voxel types (rigid 1, horizontal 3, vertical 4, empty 0)."""


def _row(task: str, h: str, side: str, seed: int, fit: float | None, curve: list | None = None) -> dict:
    """A row in the shared format (bench/_results.py) as the study writes it."""
    return {"what": b.WHAT, "params": {"task": task, "size": 5, "name": f"body-{h}", "hash": h, "side": side,
                                       "seed": seed},
            "commit": "c", "cpu": "AMD EPYC (AVX2)", "load": 2.0, "time": "2026-01-01T00:00:00+00:00",
            "figures": {"fitness": fit, "curve": curve if curve is not None else [[50, 0.0], [100, fit or 0.0]],
                        "cpu_s": 600.0}}


def test_the_queue_pairs_sides_round_the_bodies_and_tasks_seed_by_seed() -> None:
    jobs = b.planned_jobs()
    assert len(jobs) == 24  # 2 tasks x 2 sample bodies x 3 seeds x 2 sides
    for (e1, s1, k1), (e2, s2, k2) in zip(jobs[::2], jobs[1::2], strict=True):
        assert (s1, s2) == ("e1-ik", "paper") and k1 == k2 and e1["body"].hash == e2["body"].hash
    assert [e["task"] for e, _, _ in jobs[:4:2]] == list(b.TASKS)
    assert [k for _, _, k in jobs] == [0] * 8 + [1] * 8 + [2] * 8
    assert {e["kind"] for e, _, _ in jobs} == {"sample"}


def test_a_rerun_skips_the_planned_trainings_that_rows_with_a_fitness_hold() -> None:
    jobs = b.planned_jobs()
    rows = [_row(e["task"], e["body"].hash, side, seed, 1.0) for e, side, seed in jobs[:3]]
    rows.append(_row(jobs[3][0]["task"], jobs[3][0]["body"].hash, jobs[3][1], jobs[3][2], None))  # failed: redone
    assert b.todo_jobs(rows) == jobs[3:]


def test_body_stats_pair_the_seeds_both_sides_have_and_the_newest_row_wins() -> None:
    rows = [_row("Carrier-v0", "a", "e1-ik", s, v) for s, v in ((0, 1.0), (1, 2.0), (2, 3.0))]
    rows += [_row("Carrier-v0", "a", "paper", s, v) for s, v in ((0, 0.5), (1, 9.0))]
    rows += [_row("Carrier-v0", "a", "paper", 1, 1.5)]  # computed again: the newest wins
    rows += [_row("Carrier-v0", "a", "paper", 2, None)]  # an error row counts for nothing
    st = b.body_stats(b.cells(rows)[("Carrier-v0", "a")])
    assert st["n"] == 2 and st["seeds"] == [0, 1]
    assert st["e1-ik"]["mean"] == pytest.approx(1.5) and st["paper"]["mean"] == pytest.approx(1.0)
    assert (st["e1-ik"]["min"], st["e1-ik"]["max"]) == (1.0, 2.0)
    assert st["diff"] == pytest.approx(0.5)
    sd = math.sqrt(0.5)  # sample SD of {1, 2} and of {0.5, 1.5}
    assert st["se"] == pytest.approx(math.sqrt((sd**2 + sd**2) / 2))
    assert st["ranges_overlap"]


def test_task_verdict_separates_a_shift_beyond_the_seed_spread_from_noise() -> None:
    shifted = [_row("Pusher-v0", h, side, s, base + (3.0 if side == "e1-ik" else 0.0) + 0.1 * s)
               for h, base in (("a", 1.0), ("b", 5.0)) for side in b.SIDES for s in b.SEEDS]
    per = [b.body_stats(c) for c in b.cells(shifted).values()]
    ts = b.task_stats(per)
    assert ts["bodies"] == 2 and ts["diff"] == pytest.approx(3.0) and ts["differ"]
    assert all(not p["ranges_overlap"] for p in per)
    noisy = [_row("Pusher-v0", "a", side, s, v)
             for side, vals in (("e1-ik", (1.0, 4.0, 2.0)), ("paper", (3.0, 0.5, 2.6)))
             for s, v in zip(b.SEEDS, vals, strict=True)]
    ts = b.task_stats([b.body_stats(c) for c in b.cells(noisy).values()])
    assert not ts["differ"] and ts["verdict"] == "no difference beyond the seeds' spread"
    assert b.task_stats([])["bodies"] == 0


def test_mean_curves_average_the_updates_all_seeds_evaluated() -> None:
    rows = [_row("Carrier-v0", "a", "paper", 0, 2.0, [[50, 1.0], [100, 2.0]]),
            _row("Carrier-v0", "a", "paper", 1, 4.0, [[50, 3.0], [100, 4.0], [150, 9.0]])]
    cell = b.cells(rows)[("Carrier-v0", "a")]
    assert b.mean_curve(cell, "paper", [0, 1]) == {50: 2.0, 100: 3.0}


def test_report_writes_means_ranges_verdicts_and_curves(tmp_path, monkeypatch) -> None:
    data = tmp_path / "e1-ppo.jsonl"
    entries = b.bodies()
    rows = [_row(e["task"], e["body"].hash, side, s, 1.0 + s + (0.5 if side == "paper" else 0.0))
            for e in entries[:1] for side in b.SIDES for s in b.SEEDS]
    for r in rows:
        r["params"]["name"] = entries[0]["name"]
    data.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    monkeypatch.setattr(b, "DATA", data)
    text = b.report()
    cell = "| 3 | 2.00 [1.00, 3.00] | 2.50 [1.50, 3.50] | -0.50 ± 0.82 |"  # SE = sqrt((1 + 1) / 3)
    assert f"| {entries[0]['task']} | {entries[0]['name']} {cell}" in text
    assert "no difference beyond the seeds' spread" in text
    assert "| `paper` | 0.00 | 2.50 |" in text  # mean curve at updates 50, 100 (curve: [[50, 0], [100, fitness]])
    assert "Missing: 18 of 24 trainings" in text


def _train_e1(updates: int, eval_interval: int) -> dict:
    cmd = [sys.executable, str(ROOT / "studies" / "e1_ppo.py"), "train", "--side", "e1-ik", "--task", "Walker-v0",
           "--seed", "0", "--body", "RRRRR/RHHHR/RV.VR/RV.VR/HH.HH", "--grid", json.dumps(BIPED),
           "--updates", str(updates), "--eval-interval", str(eval_interval)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("{")][-1])


def test_vendored_ik_ppo_runs_two_updates_on_a_walker_body() -> None:
    res = _train_e1(2, 50)
    assert res["updates"] == 2 and res["torch_threads"] == 1 and res["cpu_s"] > 0
    assert res["autorobotist_loaded"] == []  # independent: the E1 side never imports the project
    # E1 evaluates only once two training episodes have ended (Walker: 500 steps, 128 per update and env)
    assert res["curve"] == [] and res["fitness"] is None


@pytest.mark.slow
def test_vendored_ik_ppo_evaluates_deterministically_once_episodes_have_ended() -> None:
    res = _train_e1(6, 5)  # episodes end at update 3; E1's condition j % 5 == 0 first holds at j = 5
    assert [j for j, _ in res["curve"]] == [5]
    assert res["fitness"] == res["curve"][0][1] and math.isfinite(res["fitness"])
