"""Curve plots: files are written, non-empty, with the requested pixel size."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from autorobotist.report.metrics import BudgetMismatchError, best_so_far
from autorobotist.report.plots import plot_curve_bands, plot_curves


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def _runs(seed: int, n: int = 40) -> np.ndarray:
    rng = np.random.default_rng(seed)
    fit: list[float | None] = list(rng.normal(size=n).cumsum() * 0.1 + rng.normal(size=n))
    fit[0] = fit[1] = None  # failures: -inf at the start, skipped in the plot
    return best_so_far(fit)


def test_plot_curves_png(tmp_path: Path) -> None:
    out = plot_curves(
        {"Auto-Robotist": _runs(0), "GA": _runs(1)},
        tmp_path / "sub" / "curves.png",
        title="Walker 5x5",
        budget=40,
        figsize=(4.0, 3.0),
        dpi=50,
    )
    assert out == tmp_path / "sub" / "curves.png"
    assert out.stat().st_size > 1000
    assert _png_size(out) == (200, 150)


def test_plot_curves_default_size_and_other_formats(tmp_path: Path) -> None:
    png = plot_curves({"A": _runs(0)}, tmp_path / "a.png")
    assert _png_size(png) == (960, 600)
    svg = plot_curves({"A": _runs(0)}, tmp_path / "a.svg")
    assert b"<svg" in svg.read_bytes()[:2000]


def test_plot_curve_bands(tmp_path: Path) -> None:
    curves = {
        "Auto-Robotist": [_runs(s) for s in range(5)],
        "GA": np.stack([_runs(s + 10) for s in range(5)]),
        "single": _runs(99),
    }
    out = plot_curve_bands(curves, tmp_path / "bands.png", title="bands", figsize=(5.0, 3.0), dpi=60)
    assert out.stat().st_size > 1000
    assert _png_size(out) == (300, 180)


def test_plot_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="empty"):
        plot_curves({}, tmp_path / "x.png")
    with pytest.raises(BudgetMismatchError, match="different lengths"):
        plot_curve_bands({"A": [_runs(0, 40), _runs(1, 30)]}, tmp_path / "x.png")
    with pytest.raises(BudgetMismatchError, match="fewer than the budget"):
        plot_curves({"A": _runs(0, 30)}, tmp_path / "x.png", budget=40)
    # a budget cuts longer seeds to a common length
    plot_curve_bands({"A": [_runs(0, 40), _runs(1, 30)]}, tmp_path / "ok.png", budget=30)
    assert not (tmp_path / "x.png").exists()
