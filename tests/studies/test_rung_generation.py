"""The real-generation rung-screen study (studies/rung_generation.py): its generation, queue and outcome."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "studies"))

import rung_generation as b
from _results import cpu_model

from autorobotist.evaluation.engine import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.config import RunConfig
from autorobotist.run.runner import start_run
from autorobotist.store.run import RunStore


def _row(pos: int, job: str, figures: dict, cpu: str | None = None) -> dict:
    """A row in the shared format (bench/_results.py) as the study writes it (on this machine's CPU model)."""
    return {"what": b.WHAT, "params": {"pos": pos, "job": job}, "commit": "c", "cpu": cpu or cpu_model(),
            "load": 1.0, "time": "2026-01-01T00:00:00+00:00", "figures": figures}


def _rows(rung: list[float], full: list[float], rung_cpu: float = 1.0, full_cpu: float = 10.0) -> list[dict]:
    out = []
    for i, (r, f) in enumerate(zip(rung, full, strict=True)):
        curve = [[0, r / 2], [50, r]]
        out += [_row(i, "rung", {"fitness": r, "cpu_s": rung_cpu, "eval_curve": curve}),
                _row(i, "full", {"fitness": f, "cpu_s": full_cpu, "eval_curve": [*curve, [150, f]]})]
    return out


def test_the_generation_is_the_first_one_a_real_ga_run_evaluates(tmp_path):
    cfg = RunConfig(b.TASK, b.SIZE, "ga", b.POP, "debug", make_protocol("debug").params(), b.SEED, b.POP, {}, None)
    start_run(cfg, tmp_path / "ga", executor=InlineExecutor(), progress=False)
    with RunStore.open(tmp_path / "ga", readonly=True) as store:
        stored = [r.body_hash for r in store.evaluations()]
    assert [body.hash for body in b.generation()] == stored and len(set(stored)) == b.POP


def test_the_queue_runs_every_rung_then_the_full_jobs_best_rung_first():
    bodies = b.generation()[:4]
    params = make_protocol("paper").params()
    screen = b.RungScreen(51_200, 2)
    first = b.jobs_for(bodies, params, screen, [])
    assert [(i, k) for i, k, _ in first] == [(0, "rung"), (1, "rung"), (2, "rung"), (3, "rung"),
                                             (0, "full"), (1, "full"), (2, "full"), (3, "full")]
    rung_job, full_job = first[0][2], first[4][2]
    assert rung_job.protocol == "ppo-short" and rung_job.protocol_params == {**params, "total_timesteps": 51_200}
    assert full_job.protocol == "paper" and full_job.protocol_params == params and full_job.seed == b.SEED
    rows = [_row(i, "rung", {"fitness": f}) for i, f in enumerate([0.5, 2.0, 2.0])]
    rows.append(_row(1, "full", {"fitness": 3.0}))
    # body 3's rung is still to run; the full jobs: body 2 (rung 2.0; body 1's is done), body 0, then body 3
    assert [(i, k) for i, k, _ in b.jobs_for(bodies, params, screen, rows)] == [
        (3, "rung"), (2, "full"), (0, "full"), (3, "full")]


def test_the_outcome_of_a_screen_that_keeps_the_order():
    n = b.POP
    o = b.outcome(_rows([i / 2 for i in range(n)], [float(i) for i in range(n)]))
    assert o["complete"] and o["promoted"] == list(range(n - 1, n - 11, -1))
    assert o["same_best"] and o["same_top"] and o["top_overlap"] == b.TOP
    assert o["cpu_ratio"] == pytest.approx((n * 1.0 + 10 * 10.0) / (n * 10.0))
    assert o["prefix_exact"] == n
    assert "| same best body | yes |" in b.report(_rows([i / 2 for i in range(n)], [float(i) for i in range(n)]))


def test_the_outcome_when_the_screen_prunes_the_best_body():
    n = b.POP
    rung = [float(i) for i in range(n)]
    full = [float(i) for i in range(n)]
    full[0] = 100.0  # the best body has the worst rung: pruned, it keeps its rung value
    o = b.outcome(_rows(rung, full))
    assert 0 not in o["promoted"] and not o["same_best"] and o["full_top"][0] == 0
    assert o["top_overlap"] == b.TOP - 1


def test_an_incomplete_generation_gives_no_comparison():
    rows = _rows([1.0] * b.POP, [2.0] * b.POP)
    partial = [r for r in rows if not (r["params"]["job"] == "full" and r["params"]["pos"] >= 20)]
    o = b.outcome(partial)
    assert not o["complete"] and "screened_top" in o and "same_best" not in o
    assert "No comparison yet" in b.report(partial)
    other_cpu = [dict(r, cpu="another CPU") for r in rows]
    assert b.outcome(other_cpu)["rungs"] == 0  # bits are per CPU model: rows of another machine are not mixed in
