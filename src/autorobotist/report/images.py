"""The report's pictures, written under ``out_dir/img`` once each: body thumbnails and the plots.

Every function returns paths relative to ``out_dir`` (what an ``<img src>`` needs); the markup
around them lives in the templates (``report/templates``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from autorobotist.design.body import Body
from autorobotist.report.draw import body_image
from autorobotist.report.metrics import best_so_far

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from autorobotist.report.data import RunData
    from autorobotist.store.run import EvalRecord

__all__ = ["ReportImages", "Thumb"]


class Thumb(NamedTuple):
    """A written body thumbnail; ``src`` is relative to the report folder, sizes in pixels."""

    src: str
    width: int
    height: int


def _figure() -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(7.2, 3.6), dpi=110, layout="constrained")


class ReportImages:
    """Writes the report's images under ``out_dir/img``; counts them for the footer."""

    def __init__(self, out_dir: Path):
        self.out_dir = out_dir
        self.dir = out_dir / "img"
        self.dir.mkdir(parents=True, exist_ok=True)
        self._bodies: dict[tuple[str, int], Thumb] = {}
        self.count = 0

    def body(self, grid: Sequence[Sequence[int]], px: int = 64) -> Thumb:
        """A thumbnail of the body ``grid`` (rows × cols voxel types) about ``px`` pixels wide."""
        b = Body.from_list([list(r) for r in grid])
        rows, cols = b.shape
        cell = max(3, px // max(rows, cols))
        key = (b.hash, cell)
        thumb = self._bodies.get(key)
        if thumb is None:
            rel = f"img/body_{b.hash}_{cell}.png"
            body_image(b, cell).save(self.out_dir / rel)
            thumb = Thumb(rel, cols * cell + 1, rows * cell + 1)
            self._bodies[key] = thumb
            self.count += 1
        return thumb

    def path(self, name: str) -> tuple[Path, str]:
        """(file to write, its ``src``) for a new image ``img/<name>``."""
        self.count += 1
        return self.dir / name, f"img/{name}"

    def curves(self, runs: list[RunData], idx: list[int], baselines: set[int], key: int) -> str:
        """The best-fitness-so-far plot of ``runs[i]`` for ``i`` in ``idx`` (one task and size); each legend
        entry names the run, its method and, for an agent run, its LLM backend
        (:func:`autorobotist.report.plots.run_label`)."""
        from autorobotist.report.plots import plot_curves, run_label

        curves = {}
        for i in idx:
            r = runs[i]
            label = run_label(r.label, r.method, r.llm_setup, "baseline" if i in baselines else "")
            curves[label] = best_so_far(r.fitness)
        path, rel = self.path(f"curve_{key}.png")
        task, size = runs[idx[0]].task, runs[idx[0]].size
        protocols = ", ".join(sorted({runs[i].protocol for i in idx}))
        plot_curves(curves, path, title=f"{task} {size}×{size} ({protocols})", figsize=(7.2, 4.0), dpi=110)
        return rel

    def trace(self, r: RunData, steps: list[tuple[int, EvalRecord]], key: str) -> str:
        """Best fitness after each generation, with the numbered ``steps`` (generation, record) marked."""
        fig = _figure()
        ax = fig.subplots()
        gens = [g["generation"] for g in r.generations]
        best = [g.get("best_fitness") for g in r.generations]
        ax.plot(gens, [np.nan if b is None else b for b in best], drawstyle="steps-post", color="#2a6f97",
                label="best so far")
        for k, (g, rec) in enumerate(steps, 1):
            ax.plot([g], [rec.fitness], "o", color="#fd8e3e", markeredgecolor="#7a3b00")
            ax.annotate(str(k), (g, rec.fitness), textcoords="offset points", xytext=(4, 5), fontsize=8)
        ax.set_xlabel("generation (library update)")
        ax.set_ylabel("best fitness so far")
        ax.grid(True, alpha=0.3)
        path, rel = self.path(f"trace_{key}.png")
        fig.savefig(path)
        return rel

    def weights(self, r: RunData, key: str) -> str | None:
        """Each skill's sampling weight over the library snapshots, or None without snapshots."""
        series: dict[str, dict[int, float]] = {}
        for g, lib in sorted(r.snapshots.items()):
            skills = lib.retrieve(r.task)
            for s, w in zip(skills, lib.weights(skills), strict=True):
                series.setdefault(s.skill_id, {})[g] = float(w)
        if not series:
            return None
        fig = _figure()
        ax = fig.subplots()
        for sid, pts in sorted(series.items()):
            gs = sorted(pts)
            ax.plot(gs, [pts[g] for g in gs], marker="o", markersize=3, label=sid)
        ax.set_xlabel("generation")
        ax.set_ylabel("sampling weight (normalised eq. 1)")
        ax.set_ylim(0, 1.02)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", loc="upper right")
        path, rel = self.path(f"weights_{key}.png")
        fig.savefig(path)
        return rel
