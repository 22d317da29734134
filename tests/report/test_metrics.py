"""Metrics of Section 4.1 on hand-made curves: best_so_far, f(B), S (eq. 3), L (eq. 4), seeds."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from autorobotist.report import metrics as M
from autorobotist.report.metrics import (
    BudgetMismatchError,
    CurveError,
    align,
    best_so_far,
    compare,
    compare_curves,
    compare_seeds,
    lead_fraction,
    max_fitness,
    speedup,
    speedup_result,
    summarise,
    t_critical,
)

NEG = -np.inf
# G reaches its endpoint 5 at e=8; A reaches 5 at e=4  ->  S = 8/4 = 2.
G = np.array([1, 1, 2, 2, 3, 3, 4, 5, 5, 5], dtype=float)
A = np.array([1, 2, 3, 5, 5, 6, 6, 6, 6, 6], dtype=float)


# --------------------------------------------------------------------------- best_so_far


def test_best_so_far_with_failures() -> None:
    out = best_so_far([None, 1.0, float("nan"), 0.5, 3.0, None])
    assert out.dtype == np.float64 and out.shape == (6,)
    np.testing.assert_array_equal(out, [NEG, 1.0, 1.0, 1.0, 3.0, 3.0])


def test_best_so_far_array_input_and_idempotent() -> None:
    raw = np.array([2.0, np.nan, 1.0, 4.0])
    out = best_so_far(raw)
    np.testing.assert_array_equal(out, [2.0, 2.0, 2.0, 4.0])
    np.testing.assert_array_equal(best_so_far(out), out)
    assert np.isnan(raw[1])  # input untouched


def test_best_so_far_all_failed_and_empty() -> None:
    np.testing.assert_array_equal(best_so_far([None, None]), [NEG, NEG])
    assert best_so_far([]).shape == (0,)


def test_best_so_far_rejects_bad_input() -> None:
    with pytest.raises(CurveError, match="evaluation 2"):
        best_so_far([1.0, "x"])  # type: ignore[list-item]
    with pytest.raises(CurveError, match="1-D"):
        best_so_far(np.zeros((2, 3)))


def test_curves_are_validated() -> None:
    with pytest.raises(CurveError, match="decreases at evaluation 3"):
        max_fitness([1.0, 2.0, 1.5])
    with pytest.raises(CurveError, match="NaN"):
        max_fitness([1.0, np.nan])
    with pytest.raises(CurveError, match="empty"):
        max_fitness([])


# --------------------------------------------------------------------------- f(B), S, L


def test_max_fitness() -> None:
    assert max_fitness(G) == 5.0
    assert max_fitness(G, budget=5) == 3.0
    assert max_fitness([NEG, NEG]) == NEG
    with pytest.raises(BudgetMismatchError, match="B=11"):
        max_fitness(G, budget=11)
    with pytest.raises(BudgetMismatchError, match="at least 1"):
        max_fitness(G, budget=0)


def test_speedup_hand_example() -> None:
    sp = speedup_result(A, G)
    assert (sp.e_g, sp.e_a, sp.target, sp.budget, sp.reached) == (8, 4, 5.0, 10, True)
    assert sp.S == 2.0 and speedup(A, G) == 2.0
    assert sp.note is None


def test_lead_fraction_hand_example() -> None:
    # A > G strictly at e = 2..10 (tie at e=1)  ->  9/10.
    assert lead_fraction(A, G) == pytest.approx(0.9)


def test_speedup_slower_method() -> None:
    # G is at its endpoint from e=1, A only at e=4  ->  S = 1/4.
    assert speedup([0, 0, 0, 5], [5, 5, 5, 5]) == 0.25
    assert lead_fraction([0, 0, 0, 5], [5, 5, 5, 5]) == 0.0


def test_never_reaches_gives_zero_with_note() -> None:
    sp = speedup_result([1, 2, 3], [1, 2, 4])
    assert sp.S == 0.0 and sp.reached is False and sp.e_a is None and sp.e_g == 3
    assert "never reached" in (sp.note or "")
    c = compare_curves([1, 2, 3], [1, 2, 4])
    assert c.S == 0.0 and c.reached is False
    assert any("never reached" in n for n in c.notes)


def test_equal_curves() -> None:
    assert speedup(G, G) == 1.0
    assert lead_fraction(G, G) == 0.0
    c = compare_curves(G, G)
    assert (c.S, c.L, c.delta, c.reached, c.notes) == (1.0, 0.0, 0.0, True, ())


def test_lead_counts_strictly_ahead() -> None:
    a = [1, 1, 2, 2]
    g = [1, 1, 1, 2]  # ties at e=1, 2, 4; A ahead only at e=3
    assert lead_fraction(a, g) == 0.25
    assert speedup(a, g) == pytest.approx(4 / 3)  # target 2: G at e=4, A at e=3


def test_lead_counts_success_against_no_success() -> None:
    # A succeeds at e=1 while G has no success until e=3; -inf vs -inf is a tie.
    assert lead_fraction([1, 1, 1, 1], [NEG, NEG, 2, 2]) == 0.5
    assert lead_fraction([NEG, NEG], [NEG, NEG]) == 0.0


def test_budget_changes_the_target() -> None:
    # B=5: f_G(5)=3, G first reaches 3 at e=5, A at e=3 -> S=5/3; A ahead at e=2..5 -> L=4/5.
    assert speedup(A, G, budget=5) == pytest.approx(5 / 3)
    assert lead_fraction(A, G, budget=5) == pytest.approx(0.8)


def test_compare_with_failed_evaluations() -> None:
    c = compare([None, None, 3.0, None], [1.0, 2.0, None, 2.5])
    # curves A = [-inf, -inf, 3, 3], G = [1, 2, 2, 2.5]; target 2.5: G e=4, A e=3.
    assert (c.max_fitness_a, c.max_fitness_b, c.delta, c.budget) == (3.0, 2.5, 0.5, 4)
    assert math.isclose(c.S, 4 / 3)
    assert c.L == 0.5


def test_g_without_success_makes_s_undefined() -> None:
    c = compare([1.0, 2.0], [None, None])
    assert math.isnan(c.S) and c.reached is None
    assert math.isnan(c.delta) and c.max_fitness_b == NEG
    assert c.L == 1.0
    assert any("S undefined" in n for n in c.notes)
    assert any("G has no successful evaluation" in n for n in c.notes)
    d = c.to_dict()
    assert d["S"] is None and d["delta"] is None and d["max_fitness_b"] is None and d["reached"] is None
    json.dumps(d, allow_nan=False)


def test_a_without_success() -> None:
    c = compare([None, None], [1.0, 2.0])
    assert c.S == 0.0 and c.reached is False and c.L == 0.0
    assert any("A has no successful evaluation" in n for n in c.notes)


# --------------------------------------------------------------------------- budgets


def test_budget_mismatch_refuse() -> None:
    a = np.concatenate([A, [7.0, 7.0]])  # 12 evaluations vs 10
    with pytest.raises(BudgetMismatchError, match=r"A: 12, G: 10"):
        align(a, G)
    with pytest.raises(BudgetMismatchError, match=r"A: 12, G: 10"):
        compare(a, G)
    with pytest.raises(BudgetMismatchError):
        speedup(a, G)


def test_budget_mismatch_truncate() -> None:
    a = np.concatenate([A, [7.0, 7.0]])
    al = align(a, G, mode="truncate")
    assert al.budget == 10 and al.curve_a.shape == (10,) and al.curve_g.shape == (10,)
    assert "common prefix B=10" in al.notes[0]
    c = compare(a, G, mode="truncate")
    assert (c.budget, c.S, c.max_fitness_a) == (10, 2.0, 6.0)
    assert math.isclose(c.L, 0.9)
    assert any("A: 12, G: 10" in n for n in c.notes)


def test_explicit_budget() -> None:
    a = np.concatenate([A, [7.0, 7.0]])
    c = compare(a, G, budget=10)  # explicit budget is honoured under "refuse"
    assert (c.budget, c.S) == (10, 2.0)
    assert any("cut from 12" in n for n in c.notes)
    for mode in ("refuse", "truncate"):
        with pytest.raises(BudgetMismatchError, match=r"G covers 10 .*B=11"):
            compare(a, G, budget=11, mode=mode)
    with pytest.raises(ValueError, match="mode"):
        align(A, G, mode="pad")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- JSON


def test_compare_json_keys() -> None:
    d = compare(A, G).to_dict()
    assert list(d) == ["max_fitness_a", "max_fitness_b", "delta", "S", "L", "budget", "reached", "notes"]
    assert d == {
        "max_fitness_a": 6.0,
        "max_fitness_b": 5.0,
        "delta": 1.0,
        "S": 2.0,
        "L": pytest.approx(0.9),
        "budget": 10,
        "reached": True,
        "notes": [],
    }
    assert json.loads(json.dumps(d, allow_nan=False))["S"] == 2.0


# --------------------------------------------------------------------------- multi-seed


def test_summarise_hand_values() -> None:
    s = summarise([1.0, 2.0, 3.0, 4.0])
    std = math.sqrt(5 / 3)
    half = 3.182446305 * std / 2  # t_{0.975, 3}
    assert (s.n, s.notes) == (4, ())
    assert s.mean == 2.5 and s.std == pytest.approx(std)
    assert s.ci_low == pytest.approx(2.5 - half) and s.ci_high == pytest.approx(2.5 + half)


def test_summarise_matches_scipy() -> None:
    stats = pytest.importorskip("scipy.stats")
    vals = np.random.default_rng(0).normal(3.0, 2.0, size=7)
    s = summarise(vals)
    lo, hi = stats.t.interval(0.95, df=6, loc=vals.mean(), scale=stats.sem(vals))
    assert s.ci_low == pytest.approx(lo) and s.ci_high == pytest.approx(hi)


def test_builtin_t_table_matches_scipy() -> None:
    stats = pytest.importorskip("scipy.stats")
    for df in range(1, 201):
        assert t_critical(df, use_scipy=False) == pytest.approx(stats.t.ppf(0.975, df), abs=1e-7), df
        assert t_critical(df) == pytest.approx(stats.t.ppf(0.975, df), rel=1e-12)


def test_summarise_without_scipy(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "scipy.stats", None)  # import fails -> built-in table
    assert t_critical(3) == 3.182446305
    s = summarise([1.0, 2.0, 3.0, 4.0])
    assert s.ci_high == pytest.approx(2.5 + 3.182446305 * math.sqrt(5 / 3) / 2)
    with pytest.raises(ValueError, match="at least 1"):
        t_critical(0)


def test_summarise_edge_cases() -> None:
    one = summarise([5.0])
    assert (one.mean, one.ci_low, one.ci_high, one.n, one.std) == (5.0, 5.0, 5.0, 1, 0.0)
    assert "single seed" in one.notes
    dropped = summarise([1.0, float("nan"), 3.0])
    assert dropped.n == 2 and dropped.mean == 2.0
    assert "dropped 1 of 3 non-finite values" in dropped.notes
    none = summarise([])
    assert none.n == 0 and math.isnan(none.mean) and "no finite values" in none.notes
    json.dumps(none.to_dict(), allow_nan=False)


def test_compare_seeds() -> None:
    pairs = [
        (A, G),  # S=2,   L=0.9, delta=1
        ([1, 1, 2, 2], [1, 1, 1, 2]),  # S=4/3, L=0.25, delta=0
        ([1, 2, 3], [1, 2, 4]),  # S=0 (never reached), L=0, delta=-1
    ]
    with pytest.raises(BudgetMismatchError):
        compare_seeds(pairs, budget=4)  # third seed has only 3 evaluations
    out = compare_seeds(pairs)
    assert set(out) == {"max_fitness_a", "max_fitness_b", "delta", "S", "L"}
    assert out["S"].n == 3 and out["S"].mean == pytest.approx((2 + 4 / 3 + 0) / 3)
    assert out["L"].mean == pytest.approx((0.9 + 0.25 + 0.0) / 3)
    assert out["delta"].mean == pytest.approx(0.0)
    assert out["max_fitness_a"].mean == pytest.approx((6 + 2 + 3) / 3)
    ref = summarise([2.0, 4 / 3, 0.0])
    assert (out["S"].ci_low, out["S"].ci_high) == (ref.ci_low, ref.ci_high)
    assert any("seeds [2]" in n for n in out["S"].notes)
    with pytest.raises(ValueError, match="at least one"):
        compare_seeds([])


def test_compare_seeds_undefined_s_is_dropped() -> None:
    out = compare_seeds([(A, G), ([1.0], [None])])
    assert out["S"].n == 1 and out["S"].mean == 2.0
    assert any("undefined" in n for n in out["S"].notes)


def test_package_reexports() -> None:
    import autorobotist.report as R

    for name in R.__all__:
        assert getattr(R, name) is getattr(M, name)
