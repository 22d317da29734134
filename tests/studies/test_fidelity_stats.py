"""The statistics behind studies/RESULTS.md's fidelity panel (bench/_results.py, studies/fidelity.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "studies"))

from _results import spearman, spearman_p_exact


def test_exact_spearman_p_counts_permutations() -> None:
    # n = 3: only the identity and the reversal reach |ρ| = 1, so p = 2 / 3! exactly
    assert spearman_p_exact([1, 2, 3], [10, 20, 30]) == pytest.approx(2 / 6)
    # n = 6, perfect agreement: 2 of 720 orders
    assert spearman_p_exact(list(range(6)), [x * 2.0 for x in range(6)]) == pytest.approx(2 / 720)
    # a middling ρ has a large p, and p is symmetric in the sign of ρ
    a, b = [1, 2, 3, 4, 5, 6], [2, 1, 4, 3, 6, 5]
    p = spearman_p_exact(a, b)
    assert 0.0 < p < 1.0 and spearman(a, b) > 0.8
    assert spearman_p_exact(a, [-x for x in b]) == pytest.approx(p)
    assert math.isnan(spearman_p_exact([1, 2, 3], [5, 5, 5]))
    with pytest.raises(ValueError, match="n <= 9"):
        spearman_p_exact(list(range(10)), list(range(10)))


def test_prefix_fitness_reads_the_curve_by_training_steps() -> None:
    from fidelity import prefix_fitness

    curve = [[50, 1.0], [100, 3.0], [150, 2.0]]
    assert prefix_fitness(curve, 51 * 512) == 1.0  # the evaluation after update 50 follows 51 × 512 steps
    assert prefix_fitness(curve, 51 * 512 - 1) is None
    assert prefix_fitness(curve, 10**9) == 3.0


def test_pooled_spearman_is_the_size_weighted_mean_of_per_group_rho() -> None:
    from _results import pooled_spearman, standardised_ranks

    z = standardised_ranks([3.0, 1.0, 2.0, 2.0])
    assert z.mean() == pytest.approx(0.0) and z.std() == pytest.approx(1.0)
    assert list(standardised_ranks([5.0, 5.0, 5.0])) == [0.0, 0.0, 0.0]
    g1 = ([1, 2, 3, 4, 5, 6], [2, 1, 4, 3, 6, 5])  # ρ ≈ 0.83
    g2 = ([1, 2, 3, 4], [4, 3, 2, 1])  # ρ = -1
    want = (6 * spearman(*g1) + 4 * spearman(*g2)) / 10
    assert pooled_spearman([g1, g2]) == pytest.approx(want)
    # ranks are within groups: shifting one group's values by a constant changes nothing
    g2_shifted = ([x + 100 for x in g2[0]], [y - 50 for y in g2[1]])
    assert pooled_spearman([g1, g2_shifted]) == pytest.approx(want)
    assert math.isnan(pooled_spearman([([1, 2, 3], [7, 7, 7])]))


def test_pooled_permutation_p_is_small_for_agreement_and_large_for_none() -> None:
    from _results import pooled_permutation_p

    agree = [(list(range(6)), list(range(6))) for _ in range(3)]
    p = pooled_permutation_p(agree, n_perm=2000, seed=1)
    assert p < 0.002  # exact: (1/360)^3 -> only the +1 of (hits + 1) / (n + 1) survives
    assert pooled_permutation_p(agree, n_perm=2000, seed=1) == p  # seeded
    mixed = [([1, 2, 3, 4, 5, 6], [1, 2, 3, 4, 5, 6]), ([1, 2, 3, 4, 5, 6], [6, 5, 4, 3, 2, 1])]
    assert pooled_permutation_p(mixed, n_perm=500, seed=1) == 1.0  # pooled ρ = 0: every permutation reaches it


def test_bootstrap_ci_is_seeded_and_brackets_the_estimate() -> None:
    from _results import bootstrap_ci

    rng = __import__("numpy").random.default_rng(3)
    a = list(rng.normal(size=20))
    b = [x + 0.5 * e for x, e in zip(a, rng.normal(size=20), strict=True)]

    def stat(groups: list[list[list[float]]]) -> float:
        return spearman(groups[0][0], groups[0][1])

    lo, hi, n = bootstrap_ci([[a, b]], stat, n_boot=300, seed=7)
    assert lo < spearman(a, b) < hi and hi - lo > 0.05 and n == 300
    assert bootstrap_ci([[a, b]], stat, n_boot=300, seed=7) == (lo, hi, n)
    assert bootstrap_ci([[a, b]], stat, n_boot=300, seed=8) != (lo, hi, n)
    # a degenerate statistic drops every replicate
    lo, hi, n = bootstrap_ci([[[1.0, 1.0, 1.0], [1.0, 2.0, 3.0]]], stat, n_boot=20, seed=0)
    assert n == 0 and math.isnan(lo) and math.isnan(hi)


def test_screen_resample_keeps_the_best_when_cheap_agrees_and_loses_it_when_reversed() -> None:
    from _results import screen_resample

    full = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    same = screen_resample(full, full, k=5, seed=0, n_gen=500)
    assert same["best"] == 1.0 and same["lost"] == 0.0
    reverse = screen_resample([-x for x in full], full, k=5, seed=0, n_gen=500)
    assert reverse["best"] < 0.05 and reverse["top3"] < same["top3"] and reverse["lost"] > 1.0
    everything = screen_resample([-x for x in full], full, k=25, seed=0, n_gen=200)
    assert everything["best"] == 1.0 and everything["top3"] == 1.0
    with pytest.raises(ValueError, match="k must be"):
        screen_resample(full, full, k=26)
    with pytest.raises(ValueError, match="at least 2 bodies"):
        screen_resample([1.0], [1.0], k=1)


def test_screen_gaussian_matches_the_limits() -> None:
    from _results import screen_gaussian

    assert screen_gaussian(1.0, k=5, n_gen=2000)["best"] == 1.0
    blind = screen_gaussian(0.0, k=5, n_gen=20000, seed=2)
    assert blind["best"] == pytest.approx(5 / 25, abs=0.02) and blind["top3"] == pytest.approx(5 / 25, abs=0.02)
    mid = screen_gaussian(0.8, k=5, n_gen=5000)
    assert 0.2 < mid["best"] < 1.0 and screen_gaussian(0.8, k=12, n_gen=5000)["best"] > mid["best"]
    with pytest.raises(ValueError, match="rho must be"):
        screen_gaussian(1.5, k=5)


def test_the_extended_plan_keeps_the_first_panel_and_its_results() -> None:
    import json

    import fidelity as bf

    jobs = bf.planned_jobs(bf.VERIFY_SHORT)
    first = {bf._key(e["body"].hash, e["task"], e["size"], p, prm, s) for e, p, prm, s in jobs[:57]}
    rows = [r for r in bf.read_rows() if r.get("size", 5) == 5 and r["task"] in bf.TASKS]
    assert len(rows) == 57
    keys = {bf._key(r["hash"], r["task"], r.get("size", 5), r["protocol"], r["protocol_params"], r["seed"])
            for r in rows}
    assert keys == first
    later = jobs[57:]
    assert len(later) == 4 * 6 * 3 + 2 * 6 * 3  # open-loop, seed 0, seed 1 for 24 bodies at 5×5 and 12 at 10×10
    assert len({json.dumps([e["body"].hash, e["task"], e["size"], p, s]) for e, p, _, s in jobs}) == len(jobs)
    # every body gets open-loop and paper seed 0 before any new body runs seed 1
    first_seed1 = next(i for i, (_, p, _, s) in enumerate(later) if p == "paper" and s == 1)
    assert all(s == 0 for _, _, _, s in later[:first_seed1])
    assert sum(1 for _, p, _, s in later[:first_seed1] if p == "paper") == 36
    assert {e["size"] for e, *_ in later} == {5, 10} and all(e["body"].shape == (e["size"],) * 2 for e, *_ in later)


def test_report_states_a_partial_panel(tmp_path, monkeypatch) -> None:
    import json

    import fidelity as bf
    from _results import read_jsonl

    rows = [r for r in read_jsonl(bf.DATA) if r["params"]["task"] == "Walker-v0" and r["params"].get("size", 5) == 5]
    keep = {r["params"]["hash"] for r in rows if r["params"]["protocol"] == "paper" and r["params"]["seed"] == 0}
    keep = set(sorted(keep)[:4])  # four Walker bodies: numbers, but no conclusion
    data = tmp_path / "panel.jsonl"
    data.write_text("".join(json.dumps(r) + "\n" for r in rows if r["params"]["hash"] in keep))
    monkeypatch.setattr(bf, "DATA", data)
    monkeypatch.setattr(bf, "N_BOOT", 50)
    monkeypatch.setattr(bf, "N_PERM", 50)
    text = bf.report()
    assert "| Walker-v0 | 4/6 | 4/6 | 4/6 |" in text
    assert "| Walker-v0 | 4 | " in text and "too few bodies (n = 4 < 5): no conclusion" in text
    assert "Still missing results: Walker-v0, Carrier-v0, Pusher-v0, BridgeWalker-v0" in text
