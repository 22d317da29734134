"""The paper's metrics (Section 4.1): best-fitness-so-far curves, f(B), S (eq. 3) and L (eq. 4).

Conventions (see ``docs/metrics.md``):

- A *fitness sequence* has shape ``(E,)``: one entry per morphology evaluation in evaluation order.
  ``None`` or NaN marks a failed evaluation; it uses up one unit of budget but cannot improve the best.
- A *curve* has shape ``(E,)``, float64: ``curve[e - 1] = f(e)``, the best fitness within the first
  ``e`` evaluations (``e = 1..E``).  It is non-decreasing and holds ``-inf`` before the first
  successful evaluation (plots leave those points out).
- Method A is the method under test (Auto-Robotist), G the GA baseline.  The budget ``B`` is a
  count of evaluations; curves longer than ``B`` are cut to their first ``B`` entries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np

__all__ = [
    "CONFIDENCE",
    "BudgetMismatchError",
    "Comparison",
    "CurveError",
    "Speedup",
    "Summary",
    "align",
    "best_so_far",
    "compare",
    "compare_curves",
    "compare_seeds",
    "first_reach",
    "lead_fraction",
    "max_fitness",
    "speedup",
    "speedup_result",
    "summarise",
    "t_critical",
]

AlignMode = Literal["refuse", "truncate"]
CONFIDENCE = 0.95
"""Two-sided confidence level of :func:`summarise`'s interval."""

METRIC_KEYS = ("max_fitness_a", "max_fitness_b", "delta", "S", "L")


class CurveError(ValueError):
    """A fitness sequence or curve is malformed (wrong shape, NaN in a curve, decreasing, empty)."""


class BudgetMismatchError(CurveError):
    """Two curves cover different numbers of evaluations, or a curve is shorter than the budget asked."""


# --------------------------------------------------------------------------- curves


def best_so_far(fitnesses: Sequence[float | None] | np.ndarray) -> np.ndarray:
    """Best-fitness-so-far curve of a run.

    ``fitnesses`` has shape ``(E,)`` in evaluation order; ``None``/NaN entries are failed evaluations.
    Returns a float64 array of shape ``(E,)`` with ``out[e - 1] = max`` of the successful fitnesses
    among the first ``e`` evaluations, and ``-inf`` while there has been no success yet.
    """
    if isinstance(fitnesses, np.ndarray) and fitnesses.dtype != object:
        if fitnesses.ndim != 1:
            raise CurveError(f"fitnesses must be 1-D (one value per evaluation), got shape {fitnesses.shape}")
        values = fitnesses.astype(np.float64, copy=True)
    else:
        values = np.empty(len(fitnesses), dtype=np.float64)
        for i, x in enumerate(fitnesses):
            if x is None:
                values[i] = np.nan
                continue
            try:
                values[i] = float(x)
            except (TypeError, ValueError) as exc:
                raise CurveError(f"fitness of evaluation {i + 1} is not a number or None: {x!r}") from exc
    values[np.isnan(values)] = -np.inf
    return np.maximum.accumulate(values) if values.size else values


def _as_curve(curve: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    """Validate a best-so-far curve: shape ``(E,)``, E ≥ 1, no NaN, non-decreasing."""
    arr = np.asarray(curve, dtype=np.float64)
    if arr.ndim != 1:
        raise CurveError(f"curve {name} must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise CurveError(f"curve {name} is empty; it needs at least one evaluation")
    if np.isnan(arr).any():
        raise CurveError(f"curve {name} holds NaN; build curves with best_so_far() (failures become -inf)")
    drops = np.flatnonzero(arr[1:] < arr[:-1])
    if drops.size:
        e = int(drops[0]) + 2
        raise CurveError(
            f"curve {name} decreases at evaluation {e} ({arr[e - 2]} -> {arr[e - 1]}); "
            "expected a best-fitness-so-far curve (pass raw fitnesses through best_so_far())"
        )
    return arr


def _check_budget(budget: int, length: int, name: str) -> int:
    if isinstance(budget, bool) or int(budget) != budget:
        raise BudgetMismatchError(f"budget must be a whole number of evaluations, got {budget!r}")
    budget = int(budget)
    if budget < 1:
        raise BudgetMismatchError(f"budget must be at least 1 evaluation, got {budget}")
    if budget > length:
        raise BudgetMismatchError(
            f"curve {name} covers {length} evaluations, shorter than the budget asked (B={budget})"
        )
    return budget


class Aligned(NamedTuple):
    """Two curves cut to a common budget: ``curve_a`` and ``curve_g`` both have shape ``(budget,)``."""

    curve_a: np.ndarray
    curve_g: np.ndarray
    budget: int
    notes: tuple[str, ...]


def align(
    curve_a: Sequence[float] | np.ndarray,
    curve_g: Sequence[float] | np.ndarray,
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> Aligned:
    """Cut curves A and G (shapes ``(E_a,)``, ``(E_g,)``) to a common budget B.

    ``budget=None``: ``mode="refuse"`` raises :class:`BudgetMismatchError` when ``E_a != E_g``;
    ``mode="truncate"`` uses ``B = min(E_a, E_g)`` and says so in ``notes``.
    An explicit ``budget`` is honoured in either mode; both curves must cover it, else
    :class:`BudgetMismatchError`.  Longer curves are cut to their first ``B`` entries (the
    best-so-far curve of the run's first ``B`` evaluations).
    """
    if mode not in ("refuse", "truncate"):
        raise ValueError(f"mode must be 'refuse' or 'truncate', got {mode!r}")
    a = _as_curve(curve_a, "A")
    g = _as_curve(curve_g, "G")
    notes: list[str] = []
    if budget is None:
        if a.size != g.size:
            if mode == "refuse":
                raise BudgetMismatchError(
                    f"curves cover different budgets (A: {a.size}, G: {g.size} evaluations); "
                    "pass budget=B or mode='truncate' to compare on a common prefix"
                )
            notes.append(
                f"budgets differ (A: {a.size}, G: {g.size} evaluations); "
                f"compared on the common prefix B={min(a.size, g.size)}"
            )
        b = min(a.size, g.size)
    else:
        b = _check_budget(budget, a.size, "A")
        _check_budget(b, g.size, "G")
        for name, arr in (("A", a), ("G", g)):
            if arr.size > b:
                notes.append(f"curve {name} cut from {arr.size} to the budget B={b} evaluations")
    return Aligned(a[:b], g[:b], b, tuple(notes))


# --------------------------------------------------------------------------- scalar metrics


def max_fitness(curve: Sequence[float] | np.ndarray, budget: int | None = None) -> float:
    """Maximal Fitness f(B) of a curve of shape ``(E,)``: ``curve[B - 1]``; ``budget=None`` means B = E.

    ``-inf`` when the first B evaluations all failed.
    """
    c = _as_curve(curve, "curve")
    b = c.size if budget is None else _check_budget(budget, c.size, "curve")
    return float(c[b - 1])


def first_reach(curve: Sequence[float] | np.ndarray, target: float) -> int | None:
    """Smallest e (1-based) with ``f(e) >= target`` for a curve of shape ``(E,)``, or None if never."""
    c = _as_curve(curve, "curve")
    hits = np.flatnonzero(c >= target)
    return int(hits[0]) + 1 if hits.size else None


@dataclass(frozen=True)
class Speedup:
    """Convergence speedup S (eq. 3) with the quantities behind it.

    ``target`` is f_G(B); ``e_g`` / ``e_a`` are the first evaluations at which G / A reach it
    (``e_a`` None when A never does).  ``reached`` is None when S is undefined (G never succeeded).
    """

    S: float
    reached: bool | None
    e_a: int | None
    e_g: int | None
    target: float
    budget: int
    note: str | None = None


def speedup_result(
    curve_a: Sequence[float] | np.ndarray,
    curve_g: Sequence[float] | np.ndarray,
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> Speedup:
    """S = min{e: f_G(e) ≥ f_G(B)} / min{e: f_A(e) ≥ f_G(B)} for curves of shape ``(E,)``.

    A never reaching f_G(B) within B gives ``S = 0.0, reached=False``.  If G has no successful
    evaluation (f_G(B) = -inf) S is undefined: ``S = nan, reached=None``.
    """
    a, g, b, _ = align(curve_a, curve_g, budget, mode)
    target = float(g[b - 1])
    if target == -np.inf:
        return Speedup(
            math.nan,
            None,
            None,
            None,
            target,
            b,
            f"S undefined: G has no successful evaluation in the first B={b} evaluations",
        )
    e_g = first_reach(g, target)
    e_a = first_reach(a, target)
    assert e_g is not None  # g[b - 1] == target
    if e_a is None:
        return Speedup(
            0.0,
            False,
            None,
            e_g,
            target,
            b,
            f"A never reached G's endpoint f_G(B)={target:g} within B={b} evaluations; S=0",
        )
    return Speedup(e_g / e_a, True, e_a, e_g, target, b)


def speedup(
    curve_a: Sequence[float] | np.ndarray,
    curve_g: Sequence[float] | np.ndarray,
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> float:
    """Convergence speedup S (eq. 3); see :func:`speedup_result` for the edge cases and details."""
    return speedup_result(curve_a, curve_g, budget, mode).S


def lead_fraction(
    curve_a: Sequence[float] | np.ndarray,
    curve_g: Sequence[float] | np.ndarray,
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> float:
    """Lead fraction L = |{e ≤ B: f_A(e) > f_G(e)}| / B (eq. 4) for curves of shape ``(E,)``.

    Strictly ahead only: ties do not count; a success of A while G has none yet (-inf) counts.
    """
    a, g, b, _ = align(curve_a, curve_g, budget, mode)
    return float(np.count_nonzero(a > g)) / b


# --------------------------------------------------------------------------- comparison


def _json_float(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class Comparison:
    """A-vs-G metrics at budget B.

    ``max_fitness_a`` = f_A(B), ``max_fitness_b`` = f_G(B) (the baseline), ``delta`` = their
    difference, ``S`` (eq. 3), ``L`` (eq. 4), ``reached`` whether A reached f_G(B) (None: S
    undefined), ``notes`` human-readable remarks on edge cases (truncation, S=0, no successes).
    """

    max_fitness_a: float
    max_fitness_b: float
    delta: float
    S: float
    L: float
    budget: int
    reached: bool | None
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict with keys ``max_fitness_a, max_fitness_b, delta, S, L, budget, reached, notes``.

        Non-finite floats (-inf fitness of a run without successes, undefined S or delta) become None.
        """
        return {
            "max_fitness_a": _json_float(self.max_fitness_a),
            "max_fitness_b": _json_float(self.max_fitness_b),
            "delta": _json_float(self.delta),
            "S": _json_float(self.S),
            "L": float(self.L),
            "budget": int(self.budget),
            "reached": self.reached,
            "notes": list(self.notes),
        }


def compare_curves(
    curve_a: Sequence[float] | np.ndarray,
    curve_g: Sequence[float] | np.ndarray,
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> Comparison:
    """:class:`Comparison` of two best-so-far curves (shapes ``(E_a,)``, ``(E_g,)``); see :func:`align`."""
    a, g, b, align_notes = align(curve_a, curve_g, budget, mode)
    notes = list(align_notes)
    fa, fg = float(a[-1]), float(g[-1])
    for name, f in (("A", fa), ("G", fg)):
        if f == -np.inf:
            notes.append(f"{name} has no successful evaluation in the first B={b} evaluations")
    sp = speedup_result(a, g)
    if sp.note:
        notes.append(sp.note)
    delta = fa - fg if math.isfinite(fa) and math.isfinite(fg) else math.nan
    return Comparison(fa, fg, delta, sp.S, lead_fraction(a, g), b, sp.reached, tuple(notes))


def compare(
    fitness_a: Sequence[float | None] | np.ndarray,
    fitness_g: Sequence[float | None] | np.ndarray,
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> Comparison:
    """Compare two runs from their per-evaluation fitnesses (shapes ``(E_a,)``, ``(E_g,)``, None = failed)."""
    return compare_curves(best_so_far(fitness_a), best_so_far(fitness_g), budget, mode)


# --------------------------------------------------------------------------- multi-seed

# Two-sided 95% Student-t critical values t_{0.975, df}, df = 1..30 (from scipy.stats.t.ppf).
_T975 = (
    12.706204736,
    4.302652730,
    3.182446305,
    2.776445105,
    2.570581836,
    2.446911851,
    2.364624252,
    2.306004135,
    2.262157163,
    2.228138852,
    2.200985160,
    2.178812830,
    2.160368656,
    2.144786688,
    2.131449546,
    2.119905299,
    2.109815578,
    2.100922040,
    2.093024054,
    2.085963447,
    2.079613845,
    2.073873068,
    2.068657610,
    2.063898562,
    2.059538553,
    2.055529439,
    2.051830516,
    2.048407142,
    2.045229642,
    2.042272456,
)
_Z975 = 1.959963984540054


def _t975_builtin(df: int) -> float:
    """Table for df ≤ 30; beyond, the Cornish-Fisher expansion of t about the normal (error < 1e-7)."""
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    g1 = (z**3 + z) / 4
    g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384
    g4 = (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160
    return z + g1 / df + g2 / df**2 + g3 / df**3 + g4 / df**4


def t_critical(df: int, *, use_scipy: bool | None = None) -> float:
    """Two-sided 95% Student-t critical value ``t_{0.975, df}`` (df ≥ 1).

    ``use_scipy=None`` uses ``scipy.stats.t`` when importable, else the built-in table.
    """
    if df < 1:
        raise ValueError(f"degrees of freedom must be at least 1, got {df}")
    if use_scipy is not False:
        try:
            from scipy.stats import t as student_t
        except ImportError:
            if use_scipy:
                raise
        else:
            return float(student_t.ppf(0.5 + CONFIDENCE / 2, df))
    return _t975_builtin(int(df))


@dataclass(frozen=True)
class Summary:
    """Mean, sample std (ddof=1) and 95% Student-t confidence interval of ``n`` finite values."""

    mean: float
    ci_low: float
    ci_high: float
    n: int
    std: float
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (non-finite floats become None)."""
        d = asdict(self)
        for k in ("mean", "ci_low", "ci_high", "std"):
            d[k] = _json_float(d[k])
        d["notes"] = list(self.notes)
        return d


def summarise(values: Sequence[float] | np.ndarray) -> Summary:
    """Summarise per-seed values (shape ``(n,)``): mean ± t_{0.975, n-1}·std/√n.

    Non-finite values (undefined S, -inf fitness of a run without successes) are dropped with a
    note.  One value: std 0 and CI ``(mean, mean)`` with the note "single seed".  None left: NaNs.
    """
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    notes: list[str] = []
    finite = arr[np.isfinite(arr)]
    if finite.size < arr.size:
        notes.append(f"dropped {arr.size - finite.size} of {arr.size} non-finite values")
    n = int(finite.size)
    if n == 0:
        notes.append("no finite values")
        return Summary(math.nan, math.nan, math.nan, 0, math.nan, tuple(notes))
    mean = float(finite.mean())
    if n == 1:
        notes.append("single seed")
        return Summary(mean, mean, mean, 1, 0.0, tuple(notes))
    std = float(finite.std(ddof=1))
    half = t_critical(n - 1) * std / math.sqrt(n)
    return Summary(mean, mean - half, mean + half, n, std, tuple(notes))


def compare_seeds(
    pairs: Sequence[tuple[Sequence[float | None] | np.ndarray, Sequence[float | None] | np.ndarray]],
    budget: int | None = None,
    mode: AlignMode = "refuse",
) -> dict[str, Summary]:
    """Per-seed :func:`compare` of ``(fitness_a, fitness_g)`` pairs, summarised per metric.

    Returns ``{"max_fitness_a", "max_fitness_b", "delta", "S", "L"} -> Summary``.  Seeds where A never
    reached G's endpoint enter S as 0 (noted); seeds where S is undefined are dropped from S (noted).
    """
    if not pairs:
        raise ValueError("compare_seeds needs at least one (fitness_a, fitness_g) pair")
    comps = [compare(fa, fg, budget, mode) for fa, fg in pairs]
    out: dict[str, Summary] = {}
    for key in METRIC_KEYS:
        s = summarise([getattr(c, key) for c in comps])
        if key == "S":
            extra = []
            missed = [i for i, c in enumerate(comps) if c.reached is False]
            undefined = [i for i, c in enumerate(comps) if c.reached is None]
            if missed:
                extra.append(f"A never reached G's endpoint in seeds {missed} (S=0 included)")
            if undefined:
                extra.append(f"S undefined (G never succeeded) in seeds {undefined}")
            s = Summary(s.mean, s.ci_low, s.ci_high, s.n, s.std, s.notes + tuple(extra))
        out[key] = s
    return out
