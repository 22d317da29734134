"""The statistics behind bench/RESULTS.md's fidelity panel (bench/_results.py, bench/bench_fidelity.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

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
    from bench_fidelity import prefix_fitness

    curve = [[50, 1.0], [100, 3.0], [150, 2.0]]
    assert prefix_fitness(curve, 51 * 512) == 1.0  # the evaluation after update 50 follows 51 × 512 steps
    assert prefix_fitness(curve, 51 * 512 - 1) is None
    assert prefix_fitness(curve, 10**9) == 3.0
