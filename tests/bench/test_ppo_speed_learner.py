"""bench/bench_ppo_speed.py ``learner``: the per-update medians the cost model's learner and env side rest on."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

bench = pytest.importorskip("bench_ppo_speed")
import _results  # noqa: E402  (bench/_results.py: the shared row format)


def test_learner_rows_split_each_update_into_learner_and_env_steps(tmp_path: Path, monkeypatch) -> None:
    data = tmp_path / "ppo-speed.jsonl"
    monkeypatch.setattr(bench, "DATA", data)
    marks_seen: list[int] = []
    real = bench._update_marks

    def spy(cfg, sim):
        cfg, marks = real(cfg, sim)
        marks_seen.append(id(marks))
        return cfg, marks

    monkeypatch.setattr(bench, "_update_marks", spy)
    assert bench.main(["learner", "--tasks", "Walker-v0", "--sizes", "5", "--updates", "4", "--skip", "1"]) == 0
    (shared,) = [json.loads(line) for line in data.read_text().splitlines()]
    assert set(_results.ROW_FIELDS) <= set(shared) and shared["what"] == "learner"
    assert shared["params"]["task"] == "Walker-v0" and "learner_us" in shared["figures"]
    row = _results.flat_row(shared)
    assert marks_seen, "the timed run went through the update marks"
    assert row["task"] == "Walker-v0" and row["size"] == 5 and row["cores"] == 1
    assert row["updates"] == 3  # updates 1..4 started: 4 marks after the skipped one, 3 intervals
    assert row["same_run"] is True  # the recording run took the timed run's actions
    assert 0 < row["learner_q1_us"] <= row["learner_us"] <= row["learner_q3_us"]
    assert row["floor_us"] > 0 and 0 < row["env_us"] < row["total_us"]
    assert row["env_side_us"] == pytest.approx(row["env_us"] - row["floor_us"])
    assert row["new_ratio"] == pytest.approx(row["total_us"] / row["floor_us"])
    # one core: the walls split the same way as the CPU, every part positive
    assert row["learner_wall_us"] > 0 and 0 < row["env_wall_us"] < row["wall_us"]


def test_update_marks_record_one_mark_per_update_started() -> None:
    cfg = bench.ShortPPOConfig(total_timesteps=512 * 3)
    clock = bench.Clock()
    cfg, marks = bench._update_marks(cfg, clock)
    clock.cpu, clock.seconds = 1.5, 2.5
    assert cfg.learning_rate_at(0) == bench.ShortPPOConfig(total_timesteps=512 * 3).learning_rate_at(0)
    assert len(marks) == 1 and marks[0][2:] == (1.5, 2.5)


def test_the_cost_models_loop_terms_are_what_the_learner_rows_give() -> None:
    """``experiment/cost.py``'s learner, env side and 2-core terms are :func:`learner_calibration` of the
    ``learner`` rows in bench/data/ppo-speed.jsonl (rounded as written there): new rows mean a recalibration."""
    from autorobotist.experiment import cost

    cal = bench.learner_calibration(bench._rows("learner"))
    us = pytest.approx  # the constants hold 4 decimals of a millisecond
    for (task, size), value in cal["learner_us"].items():
        assert cost.LEARNER_S_PER_STEP[task][0 if size == 5 else 1] == us(value * 1e-6, abs=0.06e-6), (task, size)
    for size, k in ((5, 0), (10, 1)):
        assert cost.LEARNER_S_PER_STEP_OTHER[k] == us(cal["learner_other_us"][size] * 1e-6, abs=0.06e-6)
        assert cost.ENV_SIDE_S_PER_STEP[k] == us(max(0.0, cal["env_side_us"][size]) * 1e-6, abs=0.06e-6)
        assert cost.LOCKSTEP_SHARE[k] == us(cal["lockstep"][size][0], abs=0.0006)
        for kind in ("split", "whole"):
            assert cost.MULTI_LEARNER_S_PER_STEP[kind][k] == us(
                cal["several"][(kind, size)]["learner_delta_us"] * 1e-6, abs=0.06e-6), (kind, size)
