"""Best-fitness-so-far curve plots (matplotlib, rendered off-screen; nothing is displayed).

The x axis is cumulative morphology evaluations e = 1..E, the y axis f(e).  Curves are drawn as
steps (f changes only at an evaluation).  ``-inf`` points (no successful evaluation yet) are left out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from autorobotist.report.metrics import BudgetMismatchError, CurveError, _as_curve, t_critical

__all__ = ["plot_curve_bands", "plot_curves", "run_label"]

CurveGroup = np.ndarray | Sequence[np.ndarray] | Sequence[Sequence[float]]


def _seed_stack(label: str, value: CurveGroup, budget: int | None) -> np.ndarray:
    """Curves of one label as shape ``(n_seeds, E)``; a 1-D curve becomes one seed."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        rows = [value]
    elif isinstance(value, np.ndarray) and value.ndim == 2:
        rows = list(value)
    elif len(value) > 0 and all(np.ndim(v) == 1 for v in value):
        rows = [np.asarray(v) for v in value]
    else:
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim != 1:
            raise CurveError(f"{label!r}: expected a curve of shape (E,) or curves of shape (n_seeds, E)")
        rows = [arr]
    curves = [_as_curve(r, f"{label!r}[{i}]") for i, r in enumerate(rows)]
    if budget is not None:
        short = [i for i, c in enumerate(curves) if c.size < budget]
        if short:
            raise BudgetMismatchError(
                f"{label!r}: seeds {short} cover fewer than the budget B={budget} evaluations "
                f"(lengths {[curves[i].size for i in short]})"
            )
        curves = [c[:budget] for c in curves]
    lengths = sorted({c.size for c in curves})
    if len(lengths) > 1:
        raise BudgetMismatchError(
            f"{label!r}: seed curves have different lengths {lengths}; pass budget=B to cut them"
        )
    return np.stack(curves)


def run_label(name: str, method: str, llm: str = "", note: str = "") -> str:
    """A run's legend entry: ``NAME (METHOD)``, ``NAME (METHOD, NOTE)``; an agent run adds what answered
    its LLM calls, ``NAME (auto: offline heuristic — no language model)``
    (:func:`autorobotist.llm.describe.agent_setup`), so that no agent curve leaves its backend unsaid."""
    head = ", ".join(x for x in (method, note) if x)
    return f"{name} ({head}: {llm})" if llm else f"{name} ({head})"


def _finite_or_nan(y: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(y), y, np.nan)


def _draw(
    groups: Mapping[str, np.ndarray],
    path: str | Path,
    title: str | None,
    budget: int | None,
    figsize: tuple[float, float],
    dpi: int,
    bands: bool,
) -> Path:
    if not groups:
        raise ValueError("nothing to plot: the curves mapping is empty")
    # A bare Figure (no pyplot): rendered by the Agg/vector backend for the file type, never displayed,
    # and it leaves pyplot's global backend and figure list alone.
    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    ax = fig.subplots()
    for label, stack in groups.items():
        n, e_max = stack.shape
        x = np.arange(1, e_max + 1)
        if bands and n > 1:
            with np.errstate(invalid="ignore"):  # -inf (no success yet) -> mean -inf, std NaN
                mean = stack.mean(axis=0)
                half = t_critical(n - 1) * stack.std(axis=0, ddof=1) / math.sqrt(n)
            (line,) = ax.plot(
                x, _finite_or_nan(mean), drawstyle="steps-post", label=f"{label} (mean ± 95% CI, n={n})"
            )
            ax.fill_between(
                x,
                _finite_or_nan(mean - half),
                _finite_or_nan(mean + half),
                step="post",
                alpha=0.2,
                color=line.get_color(),
                linewidth=0,
            )
        else:
            for i, row in enumerate(stack):
                ax.plot(
                    x,
                    _finite_or_nan(row),
                    drawstyle="steps-post",
                    label=label if n == 1 else f"{label} [seed {i}]",
                )
    if budget is not None:
        ax.axvline(budget, color="0.4", linestyle=":", linewidth=1.0, label=f"budget B={budget}")
    ax.set_xlabel("cumulative morphology evaluations")
    ax.set_ylabel("best fitness so far")
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    path = Path(path)
    if not path.suffix:  # matplotlib would write PATH.png: name the file it writes
        path = path.with_suffix(".png")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def plot_curves(
    curves: Mapping[str, CurveGroup],
    path: str | Path,
    title: str | None = None,
    budget: int | None = None,
    *,
    figsize: tuple[float, float] = (6.4, 4.0),
    dpi: int = 150,
) -> Path:
    """One labelled step line per run: best fitness so far vs cumulative evaluations.

    ``curves`` maps a legend label to a curve of shape ``(E,)`` (from ``best_so_far``); a label may
    also map to several seeds' curves ``(n_seeds, E)``, drawn as one line each.  ``budget`` cuts the
    curves to their first B evaluations (each must cover it) and marks B with a dotted line.
    Writes the figure to ``path`` (format from the extension, e.g. ``.png``, ``.pdf``, ``.svg``);
    the image is ``figsize * dpi`` pixels.  Returns the path.
    """
    groups = {label: _seed_stack(label, v, budget) for label, v in curves.items()}
    return _draw(groups, path, title, budget, figsize, dpi, bands=False)


def plot_curve_bands(
    curves: Mapping[str, CurveGroup],
    path: str | Path,
    title: str | None = None,
    budget: int | None = None,
    *,
    figsize: tuple[float, float] = (6.4, 4.0),
    dpi: int = 150,
) -> Path:
    """Per label, the mean curve over seeds with a shaded 95% Student-t confidence band.

    ``curves`` maps a label to seed curves of shape ``(n_seeds, E)`` (a list of equal-length
    best-so-far curves; ``budget`` cuts longer ones).  A label with a single curve is drawn as a
    plain line.  Points where some seed has no success yet (-inf) are left out.  Otherwise as
    :func:`plot_curves`.
    """
    groups = {label: _seed_stack(label, v, budget) for label, v in curves.items()}
    return _draw(groups, path, title, budget, figsize, dpi, bands=True)
