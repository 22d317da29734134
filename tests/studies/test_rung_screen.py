"""studies/rung_screen.py: rung fitness, screen survival and the second-seed floor on synthetic
panels with known answers; the rows file (skip on rerun) and its report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "studies"))

import rung_screen as rs
from _results import ROW_FIELDS


def test_rung_fitness_is_the_best_evaluation_up_to_the_rung() -> None:
    curve = [[50, 1.0], [100, 3.0], [150, 2.0], [200, 5.0]]
    assert rs.rung_fitness(curve, 50) == 1.0
    assert rs.rung_fitness(curve, 149) == 3.0
    assert rs.rung_fitness(curve, 150) == 3.0
    assert rs.rung_fitness(curve, 10_000) == 5.0
    with pytest.raises(ValueError, match="no evaluation at or before update 10"):
        rs.rung_fitness(curve, 10)


def test_cost_fraction_continue_and_restart() -> None:
    # rung a quarter of the budget, 5 of 25 promoted: (0.25 * 25 + 0.75 * 5) / 25 = 0.40; restarting: 0.45
    assert rs.cost_fraction(100, 400, 5, 25) == pytest.approx(0.40)
    assert rs.cost_fraction(100, 400, 5, 25, restart=True) == pytest.approx(0.45)
    assert rs.cost_fraction(400, 400, 7, 25) == pytest.approx(1.0)  # a rung at the full budget saves nothing


def _draws(n_bodies: int, n_gen: int = 4000, seed: int = 0) -> tuple[np.ndarray, ...]:
    return rs.draws(n_bodies, n_gen, 25, np.random.default_rng(seed))


def test_a_perfect_rung_keeps_the_best_and_a_blind_one_keeps_it_k_in_25() -> None:
    rng = np.random.default_rng(1)
    full = rng.standard_normal((100_000, 2))  # many bodies: generations rarely share a run
    d = _draws(100_000)
    perfect = rs.screen(full, full.copy(), 1, d)
    assert perfect["best_kept"] == 1.0 and perfect["lost_z"] == 0.0
    assert rs.screen(full, full.copy(), 5, d)["top_kept"] == pytest.approx(1.0, abs=0.01)
    blind = rs.screen(full, rng.standard_normal((100_000, 2)), 8, d)
    assert blind["best_kept"] == pytest.approx(8 / 25, abs=0.03)
    assert blind["top_kept"] == pytest.approx(8 / 25, abs=0.03)
    assert blind["lost_z"] > 0.3
    everything = rs.screen(full, rng.standard_normal((100_000, 2)), 25, d)
    assert everything["best_kept"] == 1.0 and everything["top_kept"] == 1.0 and everything["lost_z"] == 0.0
    with pytest.raises(ValueError, match=r"k must be in 1\.\.25"):
        rs.screen(full, full, 26, d)


def test_second_seed_floor_at_the_extremes() -> None:
    rng = np.random.default_rng(2)
    same = np.repeat(rng.standard_normal((5000, 1)), 2, axis=1)  # seed 1 reproduces seed 0 exactly
    d = _draws(5000)
    s = rs.second_seed(same, d)
    assert s["best_changes"] == 0.0 and s["top_overlap"] == 1.0 and s["winner_drop_z"] == 0.0
    noise = rs.second_seed(rng.standard_normal((5000, 2)), d)  # seeds independent: pure noise
    assert noise["best_changes"] == pytest.approx(24 / 25, abs=0.02)
    assert noise["top_overlap"] == pytest.approx(5 / 25, abs=0.03)
    assert noise["winner_drop_z"] < -1.5  # the maximum of 25 normals is about 2 SD; its other seed averages 0


def test_repeated_panel_bodies_count_as_one() -> None:
    full = np.array([[3.0, 3.0], [1.0, 1.0], [0.0, 0.0]])
    rung = np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]])
    # rows 0 and 1 are the same panel body under ``identity``: the second seed never changes "its" best
    ident = np.array([0, 0, 2])
    d = _draws(3, 200)
    two = np.array([[3.0, 0.5], [0.5, 3.0], [0.0, 0.0]])
    assert rs.second_seed(two, d, identity=ident)["best_changes"] == 0.0
    assert rs.second_seed(two, d)["best_changes"] > 0.0
    assert np.isnan(rs.second_seed(two, d)["top_overlap"])  # never 5 distinct bodies among 3
    # the rung ranks body 2 first; with k = 1 of a generation holding every body, the best is lost
    kept = rs.screen(full, rung, 1, d)
    assert kept["best_kept"] < 0.05 and kept["lost_z"] > 0


def _panel_row(params: dict, figures: dict) -> str:
    """A fidelity panel row in the shared format (bench/_results.py), one JSON line."""
    return json.dumps({"what": "protocol-evaluation", "params": params, "commit": None, "cpu": "Test CPU",
                       "load": None, "time": "2026-01-01T00:00:00+00:00", "figures": figures})


def _row(task: str, h: str, seed: int, curve: list[list[float]]) -> str:
    return _panel_row({"task": task, "size": 5, "hash": h, "protocol": "paper",
                       "protocol_params": {"n_envs": 4, "n_steps": 128}, "seed": seed},
                      {"fitness": max(v for _, v in curve), "eval_curve": curve, "env_steps": 512_512})


def test_load_cells_keeps_bodies_with_both_seeds(tmp_path) -> None:
    p = tmp_path / "panel.jsonl"
    lines = [_row("Walker-v0", h, s, [[50, float(i + s)], [100, float(i + s + 1)]])
             for i, h in enumerate("abc") for s in (0, 1)]
    lines.append(_row("Walker-v0", "d", 0, [[50, 9.0]]))  # seed 0 only: left out
    lines.append(_panel_row({"task": "Walker-v0", "hash": "e", "protocol": "open-loop", "seed": 0}, {"fitness": 1.0}))
    p.write_text("\n".join(lines) + "\n")
    (cell,) = rs.load_cells(p)
    assert cell.label == "Walker-v0 5×5" and cell.hashes == ["a", "b", "c"]
    assert cell.steps_per_update == 512 and cell.full_steps == 512_512
    assert cell.full.tolist() == [[1.0, 2.0], [2.0, 3.0], [3.0, 4.0]]
    assert cell.rung(50).tolist() == [[0.0, 1.0], [1.0, 2.0], [2.0, 3.0]]


def test_the_real_panel_full_fitness_is_its_curves_maximum() -> None:
    cells = rs.load_cells()
    assert len(cells) == 9 and all(len(c.hashes) == 6 for c in cells)
    for c in cells:
        assert np.array_equal(c.rung(1000), c.full)
        assert (c.rung(250) <= c.full).all()
        assert c.full_steps == 512_512 and c.steps_per_update == 512


def test_rows_are_skipped_on_rerun_and_reported(tmp_path, monkeypatch) -> None:
    panel = tmp_path / "panel.jsonl"
    rng = np.random.default_rng(4)
    lines = []
    for task in ("Walker-v0", "Carrier-v0"):
        for i in range(6):
            base = rng.normal(0, 2)
            for s in (0, 1):
                vals = np.maximum.accumulate(base + rng.normal(0, 0.5, 20) + np.linspace(0, 2, 20))
                lines.append(_row(task, f"{task}{i}", s, [[50 * (j + 1), float(v)] for j, v in enumerate(vals)]))
    panel.write_text("\n".join(lines) + "\n")
    out, results = tmp_path / "rows.jsonl", tmp_path / "RESULTS.md"
    for name, value in (("PANEL", panel), ("DATA", out), ("RESULTS", results), ("RUNGS", (250,)), ("KS", (5, 8)),
                        ("N_OUTER", 5), ("N_GEN_OUTER", 50), ("ROOT", tmp_path)):
        monkeypatch.setattr(rs, name, value)
    n = rs.run(500)
    # per estimate (pooled + 2 cells): 1 second-seed row + 1 rung x 2 k; plus 2 spread rows
    assert n == 3 * 3 + 2
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert all(set(ROW_FIELDS) <= set(r) and r["what"] in ("screen", "second-seed", "spread") for r in rows)
    rows = [rs.flat(r) for r in rows]
    assert len(rows) == n and all(r["data_sha256"] == rs.panel_sha(panel) for r in rows)
    pooled = [r for r in rows if r["estimate"] == "pooled" and r["kind"] == "screen"]
    assert all("ci" in r and r["ci"]["best_kept"][0] <= r["best_kept"] + 0.2 for r in pooled)
    assert rs.run(500) == 0  # nothing new to compute
    text = rs.report()
    assert "### Pooled (500 generations per row)" in text and "### Recommendation" in text
    assert "| 250, 129k | 5 |" in text and "Walker-v0 5×5" in text


def test_recommendation_is_the_cheapest_setting_clearly_under_the_floor() -> None:
    def row(kept: float, top: float, cost: float, hi: float) -> dict:
        return {"best_kept": kept, "top_kept": top, "cost_continue": cost, "ci": {"loss_minus_second": (-0.5, hi)}}

    pooled = {(100, 5): row(0.5, 0.7, 0.3, 0.10),  # cheapest, but its interval includes 0
              (250, 8): row(0.8, 0.7, 0.5, -0.05),
              (500, 10): row(0.9, 0.9, 0.7, -0.20)}
    assert rs.recommendation(pooled, {"best_changes": 0.8, "top_overlap": 0.6}) == (250, 8)
    assert rs.recommendation(pooled, {"best_changes": 0.8, "top_overlap": 0.8}) == (500, 10)
    assert rs.recommendation(pooled, {"best_changes": 0.8, "top_overlap": 0.95}) is None
    assert rs.recommendation({(100, 5): {"best_kept": 0.5, "top_kept": 0.7, "cost_continue": 0.3}},
                             {"best_changes": 0.8, "top_overlap": 0.6}) is None  # no interval: no claim


def test_copies_of_a_body_in_a_generation_share_its_seed() -> None:
    body, seed, _ = rs.draws(3, 300, 25, np.random.default_rng(9))
    for g in range(300):
        for b in range(3):
            assert len(set(seed[g][body[g] == b].tolist())) <= 1
    assert 0.4 < seed.mean() < 0.6  # seed 0 or 1 at random
    # under an identity map, rows that are the same panel body share the seed too
    ident = np.array([0, 0, 1])
    body, seed, _ = rs.draws(3, 300, 25, np.random.default_rng(9), identity=ident)
    for g in range(300):
        assert len(set(seed[g][body[g] < 2].tolist())) <= 1


def test_docs_noise_quotes_the_rows() -> None:
    """docs/noise.md's rung-screen and seed-spread numbers are those of studies/data/rung-screen.jsonl."""
    doc = " ".join((Path(__file__).resolve().parents[2] / "docs" / "noise.md").read_text().split())
    rows = list(rs.current(rs.read_rows(), rs.panel_sha()).values())
    assert rows, "no rows for the current panel data"
    pooled = {(r["rung_updates"], r["k"]): r for r in rows if r["kind"] == "screen" and r["estimate"] == "pooled"}
    second = next(r for r in rows if r["kind"] == "second-seed" and r["estimate"] == "pooled")
    rec = rs.recommendation(pooled, second)
    assert rec is not None
    r = pooled[rec]
    lo, hi = r["ci"]["best_kept"]
    assert f"**rung {rec[0]} updates ({r['rung_steps'] / 1000:.0f}k steps), k = {rec[1]}**" in doc
    assert f"{r['best_kept']:.2f} [{lo:.2f}, {hi:.2f}]" in doc and f"{r['cost_continue']:.2f} of the training" in doc
    assert f"changes the generation's best body in {second['best_changes']:.2f}" in doc
    assert f"scores {-second['winner_drop_z']:.2f} within-cell SDs lower" in doc
    for s in (r for r in rows if r["kind"] == "spread"):
        assert f"| {s['estimate']} | {s['pooled_sd']:.3f} | {s['sd_over_cell_sd']:.2f} |" in doc
