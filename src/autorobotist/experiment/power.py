"""How sure a difference between two methods is, and how many run seeds a difference needs.

Pure numpy (no evaluation, store or search imports).  Three pieces:

- :func:`bootstrap_diff`: a percentile-bootstrap confidence interval for the difference of the mean
  of a per-run statistic (e.g. each run's maximal fitness f(B), or its confirmed fitness) between two
  methods over run seeds.  The two methods' runs are resampled independently (two-sample bootstrap):
  runs of two methods that share a seed number are different searches, not measurements of one unit;
  ``paired=True`` resamples seed indices jointly for the case where they are.
- :func:`seeds_needed` / :func:`normal_power`: the two-sample normal approximation of the run seeds
  per method needed to detect a difference ``delta`` with a two-sided level ``alpha`` test at power
  ``power``: ``n = (z_{1-alpha/2} + z_{power})^2 (sd_a^2 + sd_b^2) / delta^2`` (with equal spreads
  ``2 ((z_{1-alpha/2} + z_{power}) sd / delta)^2``).  A closed form is used rather than a simulation
  because the inputs (spreads measured from a handful of seeds) are far less certain than the
  approximation; :func:`simulated_power` checks by simulation that at this ``n`` the interval of
  :func:`bootstrap_diff` excludes 0 about ``power`` of the time for normal per-run values.
- :func:`seed_spread`: the seed-to-seed spread of fitness within one body (one task cell), from
  repeated evaluations of each body under several PPO seeds (e.g. confirm evaluations): the pooled
  within-body standard deviation and the median relative range.  Where only that spread is known,
  ``seeds_needed(delta, spread.confirmed_sd(S))`` is a floor on the run seeds a difference of
  confirmed fitness (S fresh seeds) needs: the run-to-run spread also holds which body each run found.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

N_BOOT = 10_000
"""Default bootstrap resamples: the Monte Carlo error of a 95% percentile end is then about 0.2% of
the interval's width (quantiles of 10,000 draws), far below the sampling error of a few run seeds."""
ALPHA = 0.05
POWER = 0.8


# ---------------------------------------------------------------------------------------------
# Normal distribution (no scipy)
# ---------------------------------------------------------------------------------------------
def normal_cdf(x: float) -> float:
    """Standard normal distribution function Φ(x)."""
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02, 1.383577518672690e02,
      -3.066479806614716e01, 2.506628277459239e00)
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02, 6.680131188771972e01,
      -1.328068155288572e01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00, -2.549732539343734e00,
      4.374664141464968e00, 2.938163982698783e00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)


def normal_ppf(p: float) -> float:
    """Standard normal quantile Φ⁻¹(p) for 0 < p < 1: Acklam's rational approximation refined by one
    Halley step on :func:`normal_cdf` (error below 1e-12)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"a normal quantile needs 0 < p < 1, got {p}")
    lo = 0.02425
    if p < lo:
        q = math.sqrt(-2.0 * math.log(p))
        x = ((((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5])
             / ((((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0))
    elif p <= 1.0 - lo:
        q = p - 0.5
        r = q * q
        x = ((((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q
             / (((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0))
    else:
        q = math.sqrt(-2.0 * math.log(1.0 - p))
        x = -((((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5])
              / ((((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0))
    e = normal_cdf(x) - p
    u = e * math.sqrt(2.0 * math.pi) * math.exp(x * x / 2.0)
    return x - u / (1.0 + x * u / 2.0)


# ---------------------------------------------------------------------------------------------
# Input checks
# ---------------------------------------------------------------------------------------------
def _values(x: Sequence[float] | np.ndarray, what: str, at_least: int = 2) -> np.ndarray:
    """``x`` as a finite float64 vector of at least ``at_least`` values, or a one-line ValueError."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{what} must be a flat list of per-run values, got shape {arr.shape}")
    if arr.size < at_least:
        raise ValueError(f"{what} needs at least {at_least} values (run seeds), got {arr.size}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} holds {int((~np.isfinite(arr)).sum())} non-finite value(s) (NaN or inf)")
    return arr


def _level(level: float) -> float:
    if not 0.0 < level < 1.0:
        raise ValueError(f"the interval level must be in (0, 1), got {level}")
    return level


def _spread(sd: float, what: str) -> float:
    if not (math.isfinite(sd) and sd >= 0.0):
        raise ValueError(f"{what} must be a finite standard deviation >= 0, got {sd}")
    return float(sd)


def _alpha_power(alpha: float, power: float) -> None:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if not 0.0 < power < 1.0:
        raise ValueError(f"power must be in (0, 1), got {power}")


# ---------------------------------------------------------------------------------------------
# (a) bootstrap interval of a difference
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Interval:
    """A difference of means ``mean(a) − mean(b)`` with its percentile-bootstrap interval."""

    estimate: float
    """The observed difference of the means."""
    low: float
    high: float
    level: float
    """Nominal coverage, e.g. 0.95."""
    n_boot: int
    """Bootstrap resamples drawn."""
    n_a: int
    n_b: int
    sd_a: float
    """Between-run-seed standard deviation of ``a`` (ddof 1)."""
    sd_b: float
    paired: bool = False

    @property
    def excludes_zero(self) -> bool:
        """The interval lies wholly on one side of 0."""
        return self.low > 0.0 or self.high < 0.0


def bootstrap_diff(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    rng: np.random.Generator,
    *,
    n_boot: int = N_BOOT,
    level: float = 0.95,
    paired: bool = False,
) -> Interval:
    """Percentile-bootstrap interval for ``mean(a) − mean(b)``.

    ``a``: shape ``(n_a,)``, one value per run seed of method A (e.g. each run's maximal fitness);
    ``b``: shape ``(n_b,)`` likewise for method B; at least 2 finite values each.  Each of the
    ``n_boot`` resamples draws ``n_a`` of A's runs and ``n_b`` of B's with replacement, independently
    (``paired=True``: ``a`` and ``b`` must have one value per shared seed, and one set of seed indices
    is drawn for both); the interval is the ``(1 − level) / 2`` and ``(1 + level) / 2`` quantiles of
    the resampled differences.  Deterministic given the state of ``rng``.

    The percentile interval is a little narrow with few seeds (its spread is the plug-in one,
    ``sqrt((n − 1) / n)`` of the usual standard error): at 2–3 seeds per method read it as a rough
    range, not as a 95% guarantee.
    """
    xa, xb = _values(a, "method A"), _values(b, "method B")
    _level(level)
    if n_boot < 100:
        raise ValueError(f"n_boot must be >= 100, got {n_boot}")
    if paired and xa.size != xb.size:
        raise ValueError(f"a paired bootstrap needs one value per seed on both sides, got {xa.size} and {xb.size}")
    if paired:
        idx = rng.integers(0, xa.size, (n_boot, xa.size))
        diffs = xa[idx].mean(axis=1) - xb[idx].mean(axis=1)
    else:
        diffs = (xa[rng.integers(0, xa.size, (n_boot, xa.size))].mean(axis=1)
                 - xb[rng.integers(0, xb.size, (n_boot, xb.size))].mean(axis=1))
    lo, hi = np.quantile(diffs, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return Interval(float(xa.mean() - xb.mean()), float(lo), float(hi), level, n_boot, int(xa.size), int(xb.size),
                    float(xa.std(ddof=1)), float(xb.std(ddof=1)), paired)


# ---------------------------------------------------------------------------------------------
# (b) power and seeds needed
# ---------------------------------------------------------------------------------------------
def seeds_needed(delta: float, sd_a: float, sd_b: float | None = None, *, alpha: float = ALPHA,
                 power: float = POWER) -> int:
    """Run seeds per method to detect a true difference ``delta`` of the means (two-sample normal
    approximation, two-sided level ``alpha``, power ``power``).

    ``sd_a`` / ``sd_b``: between-run-seed standard deviations of each method's per-run statistic
    (``sd_b`` defaults to ``sd_a``).  Returns ``ceil((z_{1-alpha/2} + z_{power})^2 (sd_a^2 + sd_b^2)
    / delta^2)``, at least 2 (an interval needs two seeds per method).  E.g. sd 1, delta 0.5,
    alpha 0.05, power 0.8: 63 per method.
    """
    _alpha_power(alpha, power)
    if not (math.isfinite(delta) and delta != 0.0):
        raise ValueError(f"delta must be a finite non-zero difference, got {delta}")
    va = _spread(sd_a, "sd_a") ** 2
    vb = va if sd_b is None else _spread(sd_b, "sd_b") ** 2
    z = normal_ppf(1.0 - alpha / 2.0) + normal_ppf(power)
    n = z * z * (va + vb) / (delta * delta)
    return max(2, math.ceil(n - 1e-9))


def normal_power(delta: float, sd_a: float, sd_b: float | None, n: int, *, alpha: float = ALPHA) -> float:
    """Power of the two-sided level-``alpha`` two-sample normal test with ``n`` run seeds per method
    when the true difference is ``delta``: ``Φ(|delta| / se − z) + Φ(−|delta| / se − z)``, ``se =
    sqrt((sd_a^2 + sd_b^2) / n)``, ``z = z_{1-alpha/2}``."""
    _alpha_power(alpha, 0.5)
    if n < 1:
        raise ValueError(f"n must be >= 1 run seed per method, got {n}")
    va = _spread(sd_a, "sd_a") ** 2
    vb = va if sd_b is None else _spread(sd_b, "sd_b") ** 2
    z = normal_ppf(1.0 - alpha / 2.0)
    se = math.sqrt((va + vb) / n)
    if se == 0.0:
        return 1.0 if delta != 0.0 else alpha
    d = abs(delta) / se
    return normal_cdf(d - z) + normal_cdf(-d - z)


def simulated_power(delta: float, sd_a: float, sd_b: float | None, n: int, rng: np.random.Generator, *,
                    n_sim: int = 1000, n_boot: int = 1000, alpha: float = ALPHA) -> float:
    """Share of ``n_sim`` simulated experiments (``n`` normal per-run values per method, means 0 and
    ``delta``, spreads ``sd_a`` / ``sd_b``) whose :func:`bootstrap_diff` interval at level
    ``1 − alpha`` (``n_boot`` resamples) excludes 0: the power of the decision the ``--power`` report
    reads, by simulation."""
    if n < 2:
        raise ValueError(f"n must be >= 2 run seeds per method, got {n}")
    if n_sim < 1:
        raise ValueError(f"n_sim must be >= 1, got {n_sim}")
    sa = _spread(sd_a, "sd_a")
    sb = sa if sd_b is None else _spread(sd_b, "sd_b")
    hits = 0
    for _ in range(n_sim):
        a = delta + sa * rng.standard_normal(n)
        b = sb * rng.standard_normal(n)
        hits += bootstrap_diff(a, b, rng, n_boot=n_boot, level=1.0 - alpha).excludes_zero
    return hits / n_sim


# ---------------------------------------------------------------------------------------------
# (c) seed-to-seed spread within bodies
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SeedSpread:
    """Seed-to-seed spread of fitness within bodies of one cell (task, size, protocol)."""

    pooled_sd: float
    """``sqrt(Σ (n_i − 1) s_i² / Σ (n_i − 1))``: the within-body standard deviation pooled over bodies
    (its square is unbiased for a common within-body variance)."""
    df: int
    """Degrees of freedom of :attr:`pooled_sd`: ``Σ (n_i − 1)``."""
    n_bodies: int
    n_evaluations: int
    body_sd: tuple[float, ...]
    """Per body, the standard deviation over its seeds (ddof 1), shape ``(n_bodies,)``."""
    relative_range: float
    """Median over bodies of ``(max − min) / max |f|`` of the body's fitnesses (bodies with all values
    0 left out; NaN if none is left): with two seeds, the panel's ``|f0 − f1| / max(|f0|, |f1|)``."""

    def confirmed_sd(self, seeds: int) -> float:
        """Seed noise left in the mean of ``seeds`` evaluations of one body: ``pooled_sd / sqrt(seeds)``."""
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        return self.pooled_sd / math.sqrt(seeds)


def seed_spread(per_body: Sequence[Sequence[float]]) -> SeedSpread:
    """:class:`SeedSpread` of ``per_body``: a list of bodies, each a list of its fitnesses over PPO
    seeds (body i has shape ``(n_i,)``, ``n_i ≥ 2``, finite values)."""
    if len(per_body) == 0:
        raise ValueError("seed spread needs at least one body with 2 or more seeds, got no bodies")
    bodies = [_values(list(v), f"body {i}") for i, v in enumerate(per_body)]
    ss = sum(float(((v - v.mean()) ** 2).sum()) for v in bodies)
    df = sum(v.size - 1 for v in bodies)
    rel = [float((v.max() - v.min()) / np.abs(v).max()) for v in bodies if np.abs(v).max() > 0]
    return SeedSpread(math.sqrt(ss / df), df, len(bodies), sum(v.size for v in bodies),
                      tuple(float(v.std(ddof=1)) for v in bodies),
                      float(np.median(rel)) if rel else math.nan)
