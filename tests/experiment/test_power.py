"""experiment/power.py on synthetic data with known answers: interval coverage, textbook sample sizes,
simulated against formula power, pooled seed spread."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autorobotist.experiment.power import (
    bootstrap_diff,
    normal_cdf,
    normal_power,
    normal_ppf,
    seed_spread,
    seeds_needed,
    simulated_power,
)


def test_normal_quantiles_match_the_tables() -> None:
    assert normal_ppf(0.975) == pytest.approx(1.959963984540054, abs=1e-12)
    assert normal_ppf(0.8) == pytest.approx(0.8416212335729143, abs=1e-12)
    assert normal_ppf(0.5) == 0.0
    assert normal_ppf(1e-6) == pytest.approx(-4.753424308822899, abs=1e-9)  # lower tail branch
    assert normal_ppf(0.999) == pytest.approx(3.090232306167813, abs=1e-9)  # upper tail branch
    for p in (1e-8, 0.01, 0.3, 0.7, 0.99):
        assert normal_cdf(normal_ppf(p)) == pytest.approx(p, rel=1e-10)
    with pytest.raises(ValueError, match="0 < p < 1"):
        normal_ppf(1.0)


def test_percentile_interval_covers_the_true_difference_at_about_the_nominal_rate() -> None:
    rng = np.random.default_rng(36)
    true, n, reps = 0.7, 30, 1000
    covered = 0
    for _ in range(reps):
        a = true + 2.0 * rng.standard_normal(n)
        b = 1.5 * rng.standard_normal(n)
        iv = bootstrap_diff(a, b, rng, n_boot=1000, level=0.95)
        covered += iv.low <= true <= iv.high
    # nominal 0.95; the percentile interval's plug-in spread makes it a little short at n = 30
    # (about 0.94); 1000 replications have a standard error of 0.007
    assert 0.925 <= covered / reps <= 0.965


@pytest.mark.parametrize(("n", "low", "high"), [(3, 0.74, 0.84), (5, 0.83, 0.91)])
def test_with_few_seeds_the_percentile_interval_covers_less_than_nominal(n, low, high) -> None:
    # what docs/noise.md says: about 0.79 at 3 seeds per method, 0.87 at 5 (1000 replications, seed 36)
    rng = np.random.default_rng(36)
    covered = 0
    for _ in range(1000):
        a = 0.7 + 2.0 * rng.standard_normal(n)
        b = 1.5 * rng.standard_normal(n)
        iv = bootstrap_diff(a, b, rng, n_boot=1000)
        covered += iv.low <= 0.7 <= iv.high
    assert low <= covered / 1000 <= high


def test_interval_is_seeded_and_centred_on_the_observed_difference() -> None:
    a, b = [3.0, 4.0, 5.5, 4.2], [1.0, 2.5, 2.0]
    one = bootstrap_diff(a, b, np.random.default_rng(1), n_boot=2000)
    two = bootstrap_diff(a, b, np.random.default_rng(1), n_boot=2000)
    assert one == two
    assert one.estimate == pytest.approx(np.mean(a) - np.mean(b))
    assert one.low < one.estimate < one.high and one.excludes_zero
    assert one.sd_a == pytest.approx(np.std(a, ddof=1)) and (one.n_a, one.n_b) == (4, 3)
    # a constant shift of both sides leaves the interval unchanged
    shifted = bootstrap_diff([x + 10 for x in a], [x + 10 for x in b], np.random.default_rng(1), n_boot=2000)
    assert shifted.low == pytest.approx(one.low) and shifted.high == pytest.approx(one.high)


def test_paired_bootstrap_removes_a_shared_seed_effect() -> None:
    rng = np.random.default_rng(5)
    shared = 5.0 * rng.standard_normal(12)  # a big per-seed effect common to both methods
    a, b = shared + 1.0 + 0.1 * rng.standard_normal(12), shared + 0.1 * rng.standard_normal(12)
    unpaired = bootstrap_diff(a, b, np.random.default_rng(0), n_boot=2000)
    paired = bootstrap_diff(a, b, np.random.default_rng(0), n_boot=2000, paired=True)
    assert paired.high - paired.low < 0.2 * (unpaired.high - unpaired.low)
    assert paired.low <= 1.0 <= paired.high and paired.excludes_zero and not unpaired.excludes_zero
    with pytest.raises(ValueError, match="one value per seed"):
        bootstrap_diff([1, 2, 3], [1, 2], np.random.default_rng(0), paired=True)


@pytest.mark.parametrize(("bad", "match"), [
    ([1.0], "at least 2 values"),
    ([1.0, float("nan")], "non-finite"),
    ([1.0, float("inf"), 2.0], "non-finite"),
    ([[1.0, 2.0]], "flat list"),
])
def test_bad_runs_are_refused_in_one_line(bad, match) -> None:
    with pytest.raises(ValueError, match=match):
        bootstrap_diff(bad, [1.0, 2.0], np.random.default_rng(0))
    with pytest.raises(ValueError, match=match):
        bootstrap_diff([1.0, 2.0], bad, np.random.default_rng(0))


def test_bad_levels_and_resample_counts_are_refused() -> None:
    with pytest.raises(ValueError, match="level"):
        bootstrap_diff([1, 2], [1, 2], np.random.default_rng(0), level=1.0)
    with pytest.raises(ValueError, match="n_boot"):
        bootstrap_diff([1, 2], [1, 2], np.random.default_rng(0), n_boot=10)


def test_seeds_needed_matches_the_textbook_normal_approximation() -> None:
    # n = 2 ((1.95996 + 0.84162) sd / delta)^2: 62.8 -> 63 for d = 0.5, 15.7 -> 16 for d = 1, 393 for d = 0.2
    assert seeds_needed(0.5, 1.0) == 63
    assert seeds_needed(1.0, 1.0) == 16
    assert seeds_needed(0.2, 1.0) == 393
    assert seeds_needed(-0.5, 1.0) == 63  # the sign of delta does not matter
    assert seeds_needed(1.0, 2.0) == seeds_needed(0.5, 1.0)  # only sd / delta matters
    # unequal spreads: (z_a + z_b)^2 (sd_a^2 + sd_b^2) / delta^2
    z = 1.959963984540054 + 0.8416212335729143
    assert seeds_needed(1.0, 1.0, 2.0) == math.ceil(z * z * 5.0)
    # alpha 0.01, power 0.9, d = 0.5: 2 (2.5758 + 1.2816)^2 / 0.25 = 119.0 -> 120
    assert seeds_needed(0.5, 1.0, alpha=0.01, power=0.9) == 120
    assert seeds_needed(5.0, 0.1) == 2  # never fewer than an interval needs
    assert normal_power(0.5, 1.0, 1.0, 63) == pytest.approx(0.80, abs=0.005)
    assert normal_power(0.0, 1.0, 1.0, 10) == pytest.approx(0.05, abs=1e-9)


@pytest.mark.parametrize(("args", "match"), [
    ((0.0, 1.0), "non-zero"), ((float("nan"), 1.0), "non-zero"), ((1.0, -1.0), "sd_a"),
    ((1.0, float("nan")), "sd_a"), ((1.0, 1.0, float("inf")), "sd_b"),
])
def test_seeds_needed_refuses_bad_input(args, match) -> None:
    with pytest.raises(ValueError, match=match):
        seeds_needed(*args)
    with pytest.raises(ValueError, match="alpha"):
        seeds_needed(1.0, 1.0, alpha=0.0)
    with pytest.raises(ValueError, match="power"):
        seeds_needed(1.0, 1.0, power=1.0)


def test_simulated_power_of_the_bootstrap_interval_agrees_with_the_formula() -> None:
    rng = np.random.default_rng(7)
    n = seeds_needed(1.0, 1.0)  # 16 per method for power 0.8
    sim = simulated_power(1.0, 1.0, 1.0, n, rng, n_sim=600, n_boot=1000)
    # the formula promises 0.80; the bootstrap interval is a little narrow (slightly more power);
    # 600 simulated experiments have a standard error of 0.016
    assert 0.74 <= sim <= 0.89
    # with no true difference the interval excludes 0 about alpha of the time (a little more at n = 16)
    null = simulated_power(0.0, 1.0, 1.0, n, rng, n_sim=600, n_boot=1000)
    assert null <= 0.10
    # half the seeds: clearly less power, as the formula says
    half = simulated_power(1.0, 1.0, 1.0, n // 2, rng, n_sim=600, n_boot=1000)
    assert half == pytest.approx(normal_power(1.0, 1.0, 1.0, n // 2), abs=0.08) and half < sim - 0.15


def test_pooled_seed_spread_recovers_a_known_within_body_sd() -> None:
    rng = np.random.default_rng(3)
    sigma = 0.8
    # 40 bodies with different true fitness, 2 to 5 seeds each
    bodies = [list(rng.normal(10.0 * rng.random(), sigma, int(rng.integers(2, 6)))) for _ in range(40)]
    s = seed_spread(bodies)
    assert s.n_bodies == 40 and s.df == sum(len(b) - 1 for b in bodies)
    assert s.n_evaluations == sum(len(b) for b in bodies)
    assert s.pooled_sd == pytest.approx(sigma, rel=0.15)
    assert s.body_sd[0] == pytest.approx(np.std(bodies[0], ddof=1))
    assert s.confirmed_sd(4) == pytest.approx(s.pooled_sd / 2.0)
    # the pooled variance is unbiased: its mean over many panels is sigma^2
    v = [seed_spread([list(rng.normal(0.0, sigma, 2)) for _ in range(5)]).pooled_sd ** 2 for _ in range(2000)]
    assert np.mean(v) == pytest.approx(sigma**2, rel=0.05)


def test_relative_range_is_the_panels_two_seed_difference() -> None:
    s = seed_spread([[10.0, 8.0], [1.0, -1.0], [4.0, 4.0], [0.0, 0.0]])
    # (10-8)/10 = 0.2, 2/1 = 2.0, 0.0; the all-zero body is left out: median 0.2
    assert s.relative_range == pytest.approx(0.2)
    assert s.pooled_sd == pytest.approx(math.sqrt((2.0 + 2.0 + 0.0 + 0.0) / 4))


@pytest.mark.parametrize(("bad", "match"), [
    ([], "no bodies"), ([[1.0, 2.0], [3.0]], "body 1 needs at least 2"), ([[1.0, float("nan")]], "non-finite"),
])
def test_seed_spread_refuses_bad_input(bad, match) -> None:
    with pytest.raises(ValueError, match=match):
        seed_spread(bad)
