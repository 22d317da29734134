"""The fitness protocols benchmark's rows and section (bench/bench_protocols.py), on a synthetic timing run."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_protocols as b


def _costs(train: float, sim: float) -> dict:
    one = {"sim_random_ms": sim, "sim_random_before_ms": sim, "sim_random_after_ms": sim, "train_ms_per_step": train,
           "sim_in_ppo_ms_per_step": train / 2, "learner_ms_per_step": 0.4, "eval_episode_s": 0.9,
           "overhead": train / sim, "overhead_with_eval": train / sim + 0.01, "paper_extrapolated_s": 1800.0,
           "short_extrapolated_s": 300.0}
    return {"probe_steps": 20_992, "cpu": one, "wall": {**one, "paper_extrapolated_s": 3600.0}}


def _timing() -> dict:
    return {"load_start": 1.0, "load_end": 2.0,
            "open_loop": [{"body": name, "wall_s": w, "cpu_s": w / 2, "env_steps": 6600, "fitness": 1.0,
                           "n_candidates": 30} for name, w in (("biped", 20.0), ("block", 30.0), ("tripod", 40.0))],
            "ppo_variants": {"evogym1": _costs(2.0, 1.6), "no offset, no normalisation": _costs(2.5, 1.6)}}


def test_a_timing_run_gives_rows_for_each_body_ppo_protocol_recipe_and_clock():
    rows = b.rows_of(_timing())
    assert [r["what"] for r in rows].count("protocol-time") == 3
    extra = {r["params"]["protocol"]: r["figures"] for r in rows if r["what"] == "protocol-time-extrapolated"}
    assert extra == {"ppo-short": {"wall_s": 300.0, "cpu_s": 300.0}, "paper": {"wall_s": 3600.0, "cpu_s": 1800.0}}
    ovh = [r for r in rows if r["what"] == "ppo-overhead"]
    assert len(ovh) == 4 and all(r["figures"]["train_over_own_sim"] == 2.0 for r in ovh)
    assert {(r["load"], r["load_end"]) for r in rows} == {(1.0, 2.0)} and len({r["run"] for r in rows}) == 1


def test_the_section_renders_times_medians_and_the_cost_of_offset_and_normalisation(rows_in):
    rows_in(b, b.rows_of(_timing()))
    text = b.report()
    assert "| paper (1001 updates = 512,512 steps), extrapolated | biped | 512,512 + 20 × 500 eval | 60.0 min | " \
           "30.0 min |  |" in text
    assert "open-loop: median of the rows above 30.0 s wall, 15.0 s CPU per body." in text
    assert "cost 2.000 ms CPU per training env step (simulation 1.000, learner 0.400)" in text
    assert "cost **-20.0 %** CPU per training step" in text
    assert "| evogym1 | CPU | 1.600 (1.600, 1.600) | 2.000 | 0.400 | **1.25** | 1.26 | 2.00 |" in text
