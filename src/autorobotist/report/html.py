"""Static HTML reports of runs: ``write_report(runs, out_dir)`` → ``out_dir/index.html`` plus ``img/``.

The report is self-contained: inline CSS, one small inline script (a load checker, see below), local
images only; it opens from disk with no server and no network.  A Content-Security-Policy allows
nothing else (no remote loads; scripts only with the report's nonce).  Every text that comes from a
run is HTML-escaped, and LLM-written text (prompts, answers, skill conditions, rule descriptions,
reasoning) is untrusted by construction: it is only ever shown as text.

Sections (each only when it has content):

1. header: task / size / protocol / seeds of the runs, a runs table, and banners for offline-heuristic
   runs ("offline heuristic — no language model was used") and for the ``debug`` pseudo-fitness;
2. best-fitness-so-far curves (one plot per task and size) and the compare table (Maximal Fitness,
   Δ, S, L via :func:`autorobotist.report.metrics.compare`, mean and 95% CI over seeds when a method
   has several runs) against the GA baseline (by default every ``ga`` run is a baseline);
3. per-generation statistics (n, failed, max, mean, median, best so far, origins);
4. elite bodies as voxel pictures in EvoGym's colours;
5. design-evolution trace (Auto-Robotist runs): the best body after each generation's library update,
   annotated with the skill and rule (intended leaf and its claim) behind the edit;
6. the skill library: each skill's L1, imported mark, weight, L2 rules with ḡ and support and the L3
   observations behind each rule as thumbnails with gains; sampling weights over generations (from
   ``library/gen_NNNN.json``); the audit timeline (adds, merges, new rules, ...);
7. LLM audit: calls, tokens, latency and errors per operation, each request's prompt and response in
   a collapsible block;
8. rollouts (``rollouts=True``): a GIF of each run's best body (see :mod:`autorobotist.report.rollout`).

The inline script records, once the page has loaded, ``data-images-loaded`` ("true" when every
``<img>`` decoded with a non-zero width), ``data-images`` / ``data-images-broken`` counts and
``data-errors`` (script errors, failed loads and content-policy violations) on ``<body>``, so a
headless browser's DOM dump shows whether the page rendered cleanly.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import html
import json
import math
import os
import secrets
import shutil
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.llm.offline import OFFLINE_LABEL
from autorobotist.llm.sanitize import scrub_text
from autorobotist.report.draw import body_image
from autorobotist.report.fallback import fallback_share
from autorobotist.report.metrics import Comparison, best_so_far, compare, compare_seeds
from autorobotist.skills.library import Observation, Skill, SkillLibrary
from autorobotist.store.run import EvalRecord, RunStore, ranked_records

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["ReportError", "RunData", "find_runs", "load_run", "rollout_run", "write_report"]

MARKER = ".autorobotist-report"
"""File marking a folder as written by :func:`write_report` (its ``img/`` is replaced on rewrite)."""
OFFLINE_BANNER = f"{OFFLINE_LABEL} was used"
ELITES_SHOWN = 8
EVIDENCE_SHOWN = 12
"""Supporting observations drawn per rule (most recent first); the rest are counted."""
LLM_INLINE_CHARS = 4_000_000
"""Above this many characters of prompts and responses, a run's LLM requests get a page of their own."""


class ReportError(ValueError):
    """The report cannot be written as asked (no runs found, unreadable run, bad baseline)."""


# ---------------------------------------------------------------------------------------------
# Finding and loading runs
# ---------------------------------------------------------------------------------------------
def find_runs(path: str | Path) -> list[Path]:
    """Run folders at or under ``path``: ``[path]`` for a run folder, else every subfolder holding ``run.sqlite``.

    Sorted by path; raises :class:`ReportError` when there is none.
    """
    p = Path(path)
    if (p / "run.sqlite").is_file():
        return [p]
    if not p.is_dir():
        raise ReportError(f"{p} is neither a run folder nor a folder of runs")
    found = sorted({q.parent for q in p.rglob("run.sqlite") if q.is_file()})
    if not found:
        raise ReportError(f"no runs under {p}: no subfolder holds a run.sqlite")
    return found


@dataclass
class RunData:
    """Everything the report shows about one run, read once."""

    path: Path
    label: str
    config: dict[str, Any]
    status: str
    meta: dict[str, str | None]
    evals: list[EvalRecord]
    generations: list[dict[str, Any]]
    llm: list[dict[str, Any]]
    """LLM records, each with an added ``_generation`` (None when unknown)."""
    library: SkillLibrary | None = None
    snapshots: dict[int, SkillLibrary] = field(default_factory=dict)
    """Library after each generation (``library/gen_NNNN.json``), by generation."""
    library_error: str | None = None

    @property
    def method(self) -> str:
        return str(self.config.get("method", "?"))

    @property
    def task(self) -> str:
        return str(self.config.get("task", "?"))

    @property
    def size(self) -> int:
        return int(self.config.get("size", 0) or 0)

    @property
    def protocol(self) -> str:
        return str(self.config.get("protocol", "?"))

    @property
    def seed(self) -> int:
        return int(self.config.get("seed", 0) or 0)

    @property
    def fitness(self) -> list[float | None]:
        return [r.fitness for r in self.evals]

    @property
    def offline(self) -> bool:
        """True when the run's LLM backend was the offline heuristic (meta ``llm_is_language_model`` = "0")."""
        return self.meta.get("llm_is_language_model") == "0"

    def ranked(self) -> list[EvalRecord]:
        """Successful evaluations, best first (ties: earlier evaluation first)."""
        return ranked_records(self.evals)


def _load_library(path: Path) -> tuple[SkillLibrary | None, dict[int, SkillLibrary], str | None]:
    lib_file = path / "library.json"
    if not lib_file.is_file():
        return None, {}, None
    try:
        lib = SkillLibrary.load(lib_file)
    except ValueError as exc:
        return None, {}, str(exc)
    snaps: dict[int, SkillLibrary] = {}
    for f in sorted((path / "library").glob("gen_*.json")):
        try:
            snaps[int(f.stem.split("_", 1)[1])] = SkillLibrary.load(f)
        except (ValueError, IndexError):
            continue
    return lib, snaps, None


def load_run(path: str | Path, label: str | None = None) -> RunData:
    """Read one run folder (store, library and its snapshots)."""
    p = Path(path)
    try:
        store = RunStore.open(p, readonly=True)
    except ValueError as exc:
        raise ReportError(str(exc)) from exc
    with store:
        meta = {k: store.meta(k) for k in ("llm_label", "llm_is_language_model", "llm_backend", "stop_reason",
                                           "prompt_templates")}
        llm = store.llm_records(with_generation=True)
        data = RunData(p, label or p.name, store.config, store.status, meta, store.evaluations(),
                       store.generations(), llm)
    data.library, data.snapshots, data.library_error = _load_library(p)
    return data


def _labels(paths: Sequence[Path]) -> list[str]:
    """Short unique labels: folder names, or paths relative to the common parent when names repeat."""
    names = [p.name or str(p) for p in paths]
    if len(set(names)) == len(names):
        return names
    resolved = [p.resolve() for p in paths]
    common = Path(os.path.commonpath([str(r) for r in resolved]))
    return [str(r.relative_to(common)) if r != common else r.name for r in resolved]


# ---------------------------------------------------------------------------------------------
# Tiny HTML builder: everything is escaped unless it is Markup
# ---------------------------------------------------------------------------------------------
class Markup(str):
    """Trusted HTML (built by this module); anything else is escaped when joined or added to it."""

    __slots__ = ()

    def __add__(self, other: object) -> Markup:
        return Markup(str.__add__(self, esc(other)))

    def __radd__(self, other: object) -> Markup:
        return Markup(str.__add__(esc(other), self))


def esc(x: Any) -> Markup:
    """``x`` as HTML: Markup passes through, everything else is escaped text."""
    if isinstance(x, Markup):
        return x
    return Markup(html.escape("" if x is None else str(x), quote=True))


def join(parts: Iterable[Any], sep: str = "") -> Markup:
    return Markup(sep.join(esc(p) for p in parts))


def h(tag: str, *children: Any, **attrs: Any) -> Markup:
    """An element; ``cls`` becomes ``class``, ``data_x`` becomes ``data-x``; None/False attributes are left out."""
    parts = [tag]
    for k, v in attrs.items():
        if v is None or v is False:
            continue
        name = "class" if k == "cls" else k.rstrip("_").replace("_", "-")
        parts.append(name if v is True else f'{name}="{esc(v)}"')
    opening = "<" + " ".join(parts) + ">"
    if tag in ("img", "br", "meta", "hr"):
        return Markup(opening)
    return Markup("".join((opening, join(children), f"</{tag}>")))


def _num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(f):
        return "n/a" if math.isnan(f) else ("−∞" if f < 0 else "∞")
    return f"{f:.{digits}f}"


def _signed(x: float | None, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:+.{digits}f}"


def _table(headers: Sequence[Any], rows: Iterable[Sequence[Any]], numeric: Sequence[int] = (),
           cls: str | None = None) -> Markup:
    num = set(numeric)
    head = h("thead", h("tr", *(h("th", c, cls="num" if i in num else None) for i, c in enumerate(headers))))
    body = h("tbody", *(h("tr", *(h("td", c, cls="num" if i in num else None) for i, c in enumerate(r)))
                        for r in rows))
    return h("div", h("table", head, body, cls=cls), cls="tw")


def _section(sid: str, title: str, *content: Any) -> Markup:
    return h("section", h("h2", title), *content, id=sid)


# ---------------------------------------------------------------------------------------------
# Images
# ---------------------------------------------------------------------------------------------
class _Images:
    """Writes the report's images under ``out_dir/img`` once each; returns paths relative to ``out_dir``."""

    def __init__(self, out_dir: Path):
        self.out_dir = out_dir
        self.dir = out_dir / "img"
        self.dir.mkdir(parents=True, exist_ok=True)
        self._bodies: dict[tuple[str, int], str] = {}
        self.count = 0

    def body(self, grid: Sequence[Sequence[int]], px: int = 64) -> tuple[str, int, int]:
        """A body thumbnail about ``px`` pixels wide: (relative path, width, height)."""
        b = Body.from_list([list(r) for r in grid])
        rows, cols = b.shape
        cell = max(3, px // max(rows, cols))
        key = (b.hash, cell)
        rel = self._bodies.get(key)
        if rel is None:
            rel = f"img/body_{b.hash}_{cell}.png"
            body_image(b, cell).save(self.out_dir / rel)
            self._bodies[key] = rel
            self.count += 1
        return rel, cols * cell + 1, rows * cell + 1

    def body_tag(self, grid: Sequence[Sequence[int]], px: int = 64, alt: str = "robot body") -> Markup:
        rel, w, hh = self.body(grid, px)
        return h("img", src=rel, width=w, height=hh, alt=alt, cls="body")

    def path(self, name: str) -> tuple[Path, str]:
        self.count += 1
        return self.dir / name, f"img/{name}"


def _figure() -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(7.2, 3.6), dpi=110, layout="constrained")


# ---------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------
def _header(runs: list[RunData], baselines: set[int], started: float) -> tuple[Markup, Markup]:
    """The page header, and the banners with the runs table that open the main column."""
    from autorobotist import __version__

    def uniq(values: Iterable[Any]) -> str:
        return ", ".join(str(v) for v in sorted(set(values), key=str))

    tasks = uniq(r.task for r in runs)
    sizes = uniq(f"{r.size}×{r.size}" for r in runs)
    protocols = uniq(r.protocol for r in runs)
    seeds = uniq(r.seed for r in runs)
    sub = f"{tasks} · {sizes} · protocol {protocols} · seeds {seeds}"
    stamp = _dt.datetime.fromtimestamp(started).strftime("%Y-%m-%d %H:%M")
    top = h("header", h("h1", "Auto-Robotist report"), h("p", sub, cls="sub"),
            h("p", f"{len(runs)} run(s) · written {stamp} by autorobotist {__version__}", cls="meta"))
    banners: list[Markup] = []
    offline = [r.label for r in runs if r.offline]
    if offline:
        banners.append(h("div", h("strong", OFFLINE_BANNER), f": run(s) {', '.join(offline)} used the offline "
                         "heuristic backend; their proposals and library decisions come from hand-written rules, "
                         "not a language model.", cls="banner offline", id="offline-banner"))
    if any(r.protocol == "debug" for r in runs):
        banners.append(h("div", h("strong", "debug protocol"), ": fitness is an instant pseudo-fitness from voxel "
                         "counts, not how well a robot performs.", cls="banner debug"))
    if any(r.protocol == "open-loop" for r in runs):
        banners.append(h("div", h("strong", "open-loop protocol"), ": fitness is the return of the best periodic "
                         "gait found without learning, not a PPO-trained controller's (the paper's `paper` "
                         "protocol); compare it only with other open-loop numbers.", cls="banner note"))
    unfinished = [f"{r.label} ({r.status})" for r in runs if r.status != "finished"]
    if unfinished:
        banners.append(h("div", "Not finished: " + ", ".join(unfinished), cls="banner note"))
    shares = {i: fallback_share(r.evals) for i, r in enumerate(runs) if r.method == "auto"}
    for i, fb in shares.items():
        if fb.fallback:
            per = ", ".join(f"g{g.generation} {g.fallback}/{g.path_a}" for g in fb.generations if g.fallback)
            banners.append(h("div", h("strong", "mostly GA" if fb.mostly_ga else "GA fallback"),
                             f": {runs[i].label}: {fb.line()}. Per generation (fell back / Path A slots): {per}.",
                             cls="banner offline" if fb.mostly_ga else "banner note", data_fallback=runs[i].label))
    sets = []
    for r in runs:
        raw = r.meta.get("prompt_templates")
        if raw:
            pt = json.loads(raw)
            digest = hashlib.sha256(json.dumps(pt.get("sha256", {}), sort_keys=True).encode()).hexdigest()[:12]
            own = f" (own: {', '.join(pt.get('overridden') or [])})" if pt.get("overridden") else ""
            sets.append(f"{r.label}: {pt.get('source')}{own}, set sha256 {digest}")
    if sets:
        banners.append(h("div", h("strong", "prompt templates"), ": " + "; ".join(sets), cls="banner note",
                         id="prompt-templates"))
    rows = []
    for i, r in enumerate(runs):
        best = r.ranked()[0] if r.ranked() else None
        failed = sum(1 for e in r.evals if e.fitness is None)
        llm = r.meta.get("llm_label") or ("—" if r.method != "auto" else "?")
        role = h("span", "baseline", cls="badge base") if i in baselines else ""
        fb = shares.get(i)
        ga = "—" if fb is None or fb.share is None else (
            f"{100 * fb.share:.0f}% ({fb.fallback}/{fb.path_a})" + (" ⚠ mostly GA" if fb.mostly_ga else ""))
        rows.append([h("span", r.label, cls="run"), role, r.method, r.task, f"{r.size}×{r.size}", r.protocol, r.seed,
                     r.config.get("budget", "?"), f"{len(r.evals)}" + (f" ({failed} failed)" if failed else ""),
                     len(r.generations), r.status, llm, ga, _num(best.fitness if best else None)])
    table = _table(["run", "", "method", "task", "size", "protocol", "seed", "budget", "evaluations",
                    "generations", "status", "LLM backend", "Path A → GA", "best fitness"], rows,
                   numeric=(6, 7, 9, 13), cls="runs")
    return top, join([*banners, _section("runs", "Runs", table)])


def _nav(items: list[tuple[str, str]]) -> Markup:
    return h("nav", *(h("a", title, href=f"#{sid}") for sid, title in items))


def _curves(runs: list[RunData], baselines: set[int], images: _Images) -> Markup:
    from autorobotist.report.plots import plot_curves

    groups: dict[tuple[str, int], list[int]] = {}
    for i, r in enumerate(runs):
        if r.evals:
            groups.setdefault((r.task, r.size), []).append(i)
    if not groups:
        return _section("curves", "Best fitness so far", h("p", "No run has evaluations yet.", cls="muted"))
    figs = []
    for k, ((task, size), idx) in enumerate(sorted(groups.items())):
        curves = {}
        for i in idx:
            r = runs[i]
            tag = f"{r.method}, baseline" if i in baselines else r.method
            curves[f"{r.label} ({tag})"] = best_so_far(r.fitness)
        path, rel = images.path(f"curve_{k}.png")
        protocols = ", ".join(sorted({runs[i].protocol for i in idx}))
        plot_curves(curves, path, title=f"{task} {size}×{size} ({protocols})", figsize=(7.2, 4.0), dpi=110)
        figs.append(h("figure", h("img", src=rel, alt=f"best fitness so far, {task} {size}x{size}", cls="plot"),
                      h("figcaption", "Best fitness so far against cumulative morphology evaluations.")))
    return _section("curves", "Best fitness so far", *figs)


def _pick_baseline(r: RunData, runs: list[RunData], baselines: set[int]) -> int | None:
    cands = [j for j in baselines if runs[j] is not r and runs[j].evals]
    same = [j for j in cands if (runs[j].task, runs[j].size) == (r.task, r.size)]
    for key in (lambda j: (runs[j].protocol, runs[j].seed) == (r.protocol, r.seed),
                lambda j: runs[j].protocol == r.protocol, lambda j: True):
        hit = [j for j in same if key(j)]
        if hit:
            return hit[0]
    return None


def _comparison_rows(runs: list[RunData], baselines: set[int]) -> tuple[list[list[Any]], list[Markup]]:
    rows: list[list[Any]] = []
    groups: dict[tuple[str, str, int, str, str], list[tuple[list[float | None], list[float | None]]]] = {}
    notes: list[Markup] = []
    for i, r in enumerate(runs):
        if i in baselines or not r.evals:
            continue
        j = _pick_baseline(r, runs, baselines)
        if j is None:
            notes.append(h("p", f"{r.label}: no baseline run with the same task and size.", cls="muted"))
            continue
        g = runs[j]
        c: Comparison = compare(r.fitness, g.fitness, mode="truncate")
        rows.append([r.label, g.label, c.budget, _num(c.max_fitness_a), _num(c.max_fitness_b), _signed(c.delta),
                     _num(c.S, 2), _num(c.L, 2), "; ".join(c.notes)])
        groups.setdefault((r.method, g.method, r.size, r.task, r.protocol), []).append((r.fitness, g.fitness))
    for (ma, mg, size, task, _proto), pairs in sorted(groups.items()):
        if len(pairs) < 2:
            continue
        s = compare_seeds(pairs, mode="truncate")

        def ci(key: str, digits: int = 3, s: dict = s) -> str:
            m = s[key]
            return f"{_num(m.mean, digits)} [{_num(m.ci_low, digits)}, {_num(m.ci_high, digits)}]"

        rows.append([h("strong", f"{ma}: mean [95% CI] over {len(pairs)} seeds"), mg, f"{task} {size}×{size}",
                     ci("max_fitness_a"), ci("max_fitness_b"), ci("delta"), ci("S", 2), ci("L", 2),
                     "; ".join(n for k in ("S", "delta") for n in s[k].notes)])
    return rows, notes


def _compare(runs: list[RunData], baselines: set[int]) -> Markup:
    if not baselines:
        return _section("compare", "Compare with the baseline",
                        h("p", "No GA baseline among these runs: pass --baseline runs/GA (or include a ga run).",
                          cls="muted"))
    rows, notes = _comparison_rows(runs, baselines)
    explain = h("p", "f(B): best fitness within the first B evaluations; Δ = f_A(B) − f_G(B); S: convergence "
                "speedup (eq. 3: evaluations G needs to reach its endpoint over those A needs; 0 if A never "
                "does); L: fraction of the budget where A is strictly ahead (eq. 4).", cls="muted")
    if not rows:
        return _section("compare", "Compare with the baseline", explain, *notes)
    table = _table(["run A", "baseline G", "B", "f_A(B)", "f_G(B)", "Δ", "S", "L", "notes"], rows,
                   numeric=(2, 3, 4, 5, 6, 7), cls="compare")
    return _section("compare", "Compare with the baseline", explain, table, *notes)


def _origins(o: dict[str, Any]) -> str:
    return " · ".join(f"{k} {v}" for k, v in sorted(o.items())) if o else ""


def _generations(runs: list[RunData]) -> Markup:
    blocks = []
    for i, r in enumerate(runs):
        if not r.generations:
            continue
        rows = []
        for g in r.generations:
            s = g.get("stats", {})
            rows.append([g["generation"], s.get("n", ""), s.get("failed", ""), _num(s.get("max")), _num(s.get("mean")),
                         _num(s.get("median")), _num(g.get("best_fitness")), _origins(s.get("origins", {}))])
        table = _table(["gen", "n", "failed", "max", "mean", "median", "best so far", "origins"], rows,
                       numeric=(0, 1, 2, 3, 4, 5, 6))
        blocks.append(h("details", h("summary", f"{r.label} — {len(r.generations)} generations"), table,
                        open=i == 0))
    if not blocks:
        return Markup("")
    return _section("generations", "Per-generation statistics", *blocks)


def _origin_text(rec: EvalRecord) -> str:
    m = rec.meta
    if rec.origin == "llm":
        skill = m.get("skill") or "no skill"
        leaf = f" / {m['intended_leaf']}" if m.get("intended_leaf") else ""
        return f"LLM edit ({skill}{leaf})"
    return {"mutation": "GA mutation", "fallback": "GA mutation (LLM slot fallback)", "llm_init": "LLM cold start",
            "init": "random initial body"}.get(rec.origin, rec.origin)


def _elites(runs: list[RunData], images: _Images) -> Markup:
    blocks = []
    for r in runs:
        ranked = r.ranked()[:ELITES_SHOWN]
        if not ranked:
            continue
        cards = []
        for k, rec in enumerate(ranked, 1):
            cards.append(h("div", images.body_tag(rec.body, 84, alt=f"elite {k} of {r.label}"),
                           h("div", h("strong", f"#{k} "), _num(rec.fitness), cls="fit"),
                           h("div", f"eval {rec.eval_index} · gen {rec.generation}", cls="muted small"),
                           h("div", _origin_text(rec), cls="small"), cls="card"))
        blocks.append(h("h3", r.label) + h("div", *cards, cls="cards"))
    if not blocks:
        return Markup("")
    legend = h("p", h("span", "", cls="sw rigid"), " rigid ", h("span", "", cls="sw soft"), " soft ",
               h("span", "", cls="sw hact"), " horizontal actuator ", h("span", "", cls="sw vact"),
               " vertical actuator (EvoGym's colours)", cls="legend")
    return _section("elites", "Elite bodies", legend, *blocks)


# ----- design trace ---------------------------------------------------------------------------
def _leaf_claim(r: RunData, gen: int, skill_id: str | None, leaf_id: str | None) -> tuple[str | None, str | None]:
    """(claim, description) of ``leaf_id`` in the library as it was when generation ``gen`` was proposed."""
    if not skill_id or not leaf_id:
        return None, None
    for lib in (r.snapshots.get(gen - 1), r.library):
        if lib is None or skill_id not in lib.skills:
            continue
        leaf = lib.skills[skill_id].leaf(leaf_id)
        if leaf is not None:
            return leaf.claim, leaf.description
    return None, None


def _trace_steps(r: RunData) -> list[tuple[int, EvalRecord]]:
    """(generation, best-so-far record after it) at every generation where the best changed."""
    by_gen: dict[int, list[EvalRecord]] = {}
    for e in r.evals:
        by_gen.setdefault(e.generation, []).append(e)
    out: list[tuple[int, EvalRecord]] = []
    best: EvalRecord | None = None
    for g in sorted(by_gen):
        for e in by_gen[g]:
            if e.fitness is not None and (best is None or e.fitness > (best.fitness or -math.inf)):
                best = e
        if best is not None and (not out or out[-1][1] is not best):
            out.append((g, best))
    return out


def _trace_plot(r: RunData, steps: list[tuple[int, EvalRecord]], images: _Images, key: str) -> Markup:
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
    path, rel = images.path(f"trace_{key}.png")
    fig.savefig(path)
    return h("img", src=rel, alt=f"design trace of {r.label}", cls="plot")


def _trace(runs: list[RunData], images: _Images) -> Markup:
    blocks = []
    for i, r in enumerate(runs):
        if r.method != "auto" or not r.evals:
            continue
        steps = _trace_steps(r)
        hashes = {e.body_hash: e for e in r.evals}
        cards = []
        for k, (g, rec) in enumerate(steps, 1):
            m = rec.meta
            lines: list[Markup] = [h("div", h("strong", f"{k}. gen {g}"), " · ", _num(rec.fitness), cls="fit")]
            lines.append(h("div", _origin_text(rec), cls="small"))
            if rec.origin == "llm":
                claim, desc = _leaf_claim(r, rec.generation, m.get("skill"), m.get("intended_leaf"))
                if claim:
                    lines.append(h("div", "rule ", h("code", m.get("intended_leaf")), " ", h("em", claim),
                                   cls="small rule", title=desc or ""))
                if m.get("reasoning"):
                    text = str(m["reasoning"])
                    lines.append(h("div", text[:240] + ("…" if len(text) > 240 else ""), cls="small muted why"))
            elif rec.origin == "fallback" and m.get("fallback"):
                lines.append(h("div", f"fallback: {m['fallback']}"[:200], cls="small muted why"))
            parent = hashes.get(rec.parent or "")
            if parent is not None and parent.fitness is not None and rec.fitness is not None:
                lines.append(h("div", "from ", images.body_tag(parent.body, 30, alt="parent"),
                               f" gain {_signed(rec.fitness - parent.fitness)}", cls="small parent"))
            cards.append(h("div", images.body_tag(rec.body, 84, alt=f"best body after generation {g}"), *lines,
                           cls="card trace-card"))
            if k < len(steps):
                cards.append(h("div", "→", cls="arrow"))
        plot = _trace_plot(r, steps, images, str(i))
        blocks.append(h("h3", r.label) + h("figure", plot, h("figcaption", "Best fitness after each generation; "
                                                                "numbered points are the bodies below."))
                      + h("div", *cards, cls="trace"))
    if not blocks:
        return Markup("")
    intro = h("p", "The best body after each library update where it changed, with the skill and rule (intended "
              "leaf and its claim, as the library held it when the edit was proposed) behind the edit.",
              cls="muted")
    return _section("trace", "Design-evolution trace", intro, *blocks)


# ----- skill library --------------------------------------------------------------------------
def _obs_index(lib: SkillLibrary) -> dict[int, Observation]:
    return {o.obs_id: o for _, o in lib.observations()}


def _weights_plot(r: RunData, images: _Images, key: str) -> Markup | None:
    if not r.snapshots:
        return None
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
    path, rel = images.path(f"weights_{key}.png")
    fig.savefig(path)
    return h("figure", h("img", src=rel, alt=f"skill sampling weights of {r.label}", cls="plot"),
             h("figcaption", "Each skill's probability of being sampled for a Path-A slot after each generation."))


def _skill_card(r: RunData, s: Skill, share: float | None, obs: dict[int, Observation], images: _Images,
                run_key: str) -> Markup:
    badges = [h("code", s.skill_id, cls="sid")]
    if s.imported:
        badges.append(h("span", "imported", cls="badge imp", title=json.dumps(s.source or {}, sort_keys=True)))
    weight = f"weight {s.weight(r.library.delta_max if r.library else 2.0):.3f}"
    if share is not None:
        weight += f" · sampling share {share:.0%}"
    head = h("div", *badges, h("span", weight, cls="w"), cls="skill-head")
    facts = [f"structure: {s.l1.structure}", f"tasks: {', '.join(s.task_family)}", f"created gen {s.created_gen}",
             f"{len(s.observations)} L3 observations"]
    if s.merged_from:
        facts.append(f"merged from {', '.join(s.merged_from)}")
    l1 = h("p", h("span", "L1 ", cls="lvl"), h("strong", s.l1.structure), " — ", s.l1.condition, cls="l1")
    rows = []
    clash = {lf.leaf_id: [o.leaf_id for o in g if o is not lf] for g in s.contradictions() for lf in g}
    for leaf in s.leaves:
        shown = list(reversed(leaf.obs_ids))[:EVIDENCE_SHOWN]
        thumbs = []
        for oid in shown:
            o = obs.get(oid)
            if o is None:
                continue
            gain = o.gain
            gcls = "gain pos" if gain is not None and gain > 0 else ("gain neg" if gain is not None and gain < 0
                                                                     else "gain")
            thumbs.append(h("div", images.body_tag(o.child_body, 40, alt=f"observation {oid}"),
                            h("span", _signed(gain, 2), cls=gcls), cls="ev", title=f"observation {oid}, fitness "
                            f"{_num(o.fitness)}, generation {o.generation}"))
        more = len(leaf.obs_ids) - len(shown)
        if more > 0:
            thumbs.append(h("div", f"+{more} more", cls="ev muted"))
        pol = h("span", "+" if leaf.polarity == "positive" else "−",
                cls="badge pos" if leaf.polarity == "positive" else "badge neg", title=leaf.polarity)
        desc: Any = leaf.description
        if leaf.leaf_id in clash:
            desc = join([leaf.description, h("div", f"contradiction: {', '.join(clash[leaf.leaf_id])} states the same "
                                                    "claim with the opposite polarity; neither rule is established",
                                             cls="small warn")])
        rows.append([pol, h("code", leaf.leaf_id), h("strong", leaf.claim), desc, _signed(leaf.avg_gain),
                     leaf.support, h("div", *thumbs, cls="evidence") if thumbs else h("span", "—", cls="muted")])
    rules = (_table(["", "leaf", "claim", "description", "ḡ", "support", "L3 evidence (gain)"], rows,
                    numeric=(4, 5), cls="rules") if rows else h("p", "No L2 rules yet.", cls="muted"))
    free = [o for o in s.observations if o.leaf_id is None]
    extra = h("p", f"{len(free)} rule-free observation(s) ({sum(1 for o in free if o.exhausted)} exhausted).",
              cls="muted small") if free else Markup("")
    return h("div", head, h("p", " · ".join(facts), cls="muted small"), l1, rules, extra, cls="skill",
             id=f"skill-{run_key}-{s.skill_id}", data_skill=s.skill_id)


_TIMELINE_EVENTS = ("add", "merge", "import", "new_leaf", "leaf_description_update", "reattribution",
                    "contradiction_resolved")


def _audit_row(ev: dict[str, Any]) -> list[Any] | None:
    kind = ev.get("event")
    if kind == "add":
        l1 = ev.get("l1", {})
        return [ev.get("gen"), h("span", "add", cls="badge add"),
                join([h("code", ev.get("skill_id")), f" ({l1.get('structure', '')}): {l1.get('condition', '')}"])]
    if kind == "merge":
        absorbed = ", ".join(ev.get("absorbed", []))
        return [ev.get("gen"), h("span", "merge", cls="badge merge"),
                join([f"{absorbed} → ", h("code", ev.get("survivor")),
                      f" — {ev.get('group_label', '')}: {ev.get('reason', '')}"])]
    if kind == "import":
        return [ev.get("gen"), h("span", "import", cls="badge imp"), ", ".join(ev.get("skill_ids", [])) or "none"]
    if kind == "new_leaf":
        leaf = ev.get("leaf", {})
        return [ev.get("gen"), h("span", "new rule", cls="badge rule"),
                join([h("code", ev.get("skill_id")), " / ", h("code", leaf.get("leaf_id")),
                      f" {leaf.get('polarity', '')} ", h("strong", leaf.get("claim", "")),
                      f": {leaf.get('description', '')}"])]
    if kind == "leaf_description_update":
        return [ev.get("gen"), h("span", "rule text", cls="badge rule"),
                join([h("code", ev.get("skill_id")), " / ", h("code", ev.get("leaf_id")),
                      f" ({ev.get('mode', '')}): {ev.get('new', '')}"])]
    if kind == "contradiction_resolved":
        return [ev.get("gen"), h("span", "contradiction", cls="badge rule"),
                join([h("code", ev.get("skill_id")), f" {ev.get('claim', '')}: ",
                      ", ".join(sorted(ev.get("leaf_id_map", {}))), " folded into ", h("code", ev.get("survivor")),
                      f" ({ev.get('polarity', '')}, ḡ {_signed(ev.get('avg_gain'))}, support {ev.get('support')})"])]
    if kind == "reattribution":
        moved = ev.get("moved", {})
        return [ev.get("gen"), h("span", "re-attribution", cls="badge"),
                f"{len(moved)} pool observation(s) moved; {ev.get('left_in_pool', '?')} left in the pool"]
    return None


def _audit(lib: SkillLibrary) -> Markup:
    rows = [row for ev in lib.audit if ev.get("event") in _TIMELINE_EVENTS and (row := _audit_row(ev))]
    table = _table(["gen", "event", "what"], rows, numeric=(0,), cls="timeline") if rows else h(
        "p", "No library changes recorded.", cls="muted")
    counts: dict[str, int] = {}
    for ev in lib.audit:
        counts[ev.get("event", "?")] = counts.get(ev.get("event", "?"), 0) + 1
    rejected = [ev for ev in lib.audit if ev.get("event") == "rejected"]
    summary = h("p", "Audit events: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())), cls="muted small")
    rej = Markup("")
    if rejected:
        rej_rows = [[ev.get("gen"), ev.get("op", ""), ev.get("reason", "")] for ev in rejected]
        rej = h("details", h("summary", f"{len(rejected)} rejected item(s) (answers or decisions that did not fit)"),
                _table(["gen", "operation", "reason"], rej_rows, numeric=(0,)))
    return h("h4", "Audit timeline") + summary + table + rej


def _library(runs: list[RunData], images: _Images) -> Markup:
    blocks = []
    for i, r in enumerate(runs):
        if r.library_error:
            blocks.append(h("h3", r.label) + h("p", f"library unreadable: {r.library_error}", cls="banner note"))
            continue
        lib = r.library
        if lib is None:
            continue
        skills = lib.retrieve(r.task)
        shares = dict(zip([s.skill_id for s in skills], lib.weights(skills), strict=True))
        n_pos = sum(len(s.positive) for s in lib.skills.values())
        n_neg = sum(len(s.negative) for s in lib.skills.values())
        n_obs = sum(len(s.observations) for s in lib.skills.values())
        facts = h("p", f"{len(lib.skills)} skill(s) · {n_pos} positive and {n_neg} negative L2 rule(s) · {n_obs} L3 "
                  f"observation(s) in skills · {len(lib.unassigned)} in the unassigned pool · "
                  f"{sum(1 for s in lib.skills.values() if s.imported)} imported", cls="facts")
        obs = _obs_index(lib)
        key = str(i)
        cards = [_skill_card(r, s, shares.get(s.skill_id), obs, images, key) for s in
                 sorted(lib.skills.values(), key=lambda s: (-shares.get(s.skill_id, 0.0), s.skill_id))]
        wplot = _weights_plot(r, images, key)
        parts: list[Markup] = [h("h3", r.label), facts]
        if wplot is not None:
            parts.append(wplot)
        parts += cards or [h("p", "The library holds no skill yet.", cls="muted")]
        parts.append(_audit(lib))
        blocks.append(h("div", *parts, cls="library", data_run=r.label))
    if not blocks:
        return Markup("")
    intro = h("p", "L1: archetype (structure word and applicability condition); L2: positive / negative rules with "
              "their running-mean gain ḡ and support m; L3: the evaluated bodies behind each rule, with their gain "
              "over the parent.  Rule and skill texts are written by the LLM backend and shown as text.", cls="muted")
    return _section("library", "Skill library", intro, *blocks)


# ----- LLM audit ------------------------------------------------------------------------------
def _llm(runs: list[RunData], out: Path, nonce: str) -> Markup:
    """The LLM audit section; a run whose requests hold more than :data:`LLM_INLINE_CHARS` characters of text
    gets them on a page of its own (``llm_<k>.html``), linked from here."""
    blocks = []
    for k, r in enumerate(runs):
        if not r.llm:
            continue
        ops: dict[str, dict[str, float]] = {}
        for rec in r.llm:
            o = ops.setdefault(str(rec.get("operation", "?")), {"n": 0, "err": 0, "tin": 0, "tout": 0, "lat": 0.0,
                                                                 "cost": 0.0})
            o["n"] += 1
            o["err"] += 1 if rec.get("error") else 0
            o["tin"] += int(rec.get("tokens_in") or 0)
            o["tout"] += int(rec.get("tokens_out") or 0)
            o["lat"] += float(rec.get("latency_s") or 0.0)
            o["cost"] += float(rec.get("cost_usd") or 0.0)
        total = {key: sum(o[key] for o in ops.values()) for key in ("n", "err", "tin", "tout", "lat", "cost")}
        rows = [[op, int(o["n"]), int(o["err"]), int(o["tin"]), int(o["tout"]), _num(o["lat"] / max(o["n"], 1), 2),
                 _num(o["lat"], 1), _num(o["cost"], 4)] for op, o in sorted(ops.items())]
        rows.append([h("strong", "total"), int(total["n"]), int(total["err"]), int(total["tin"]), int(total["tout"]),
                     _num(total["lat"] / max(total["n"], 1), 2), _num(total["lat"], 1), _num(total["cost"], 4)])
        table = _table(["operation", "calls", "errors", "tokens in", "tokens out", "mean latency s", "total latency s",
                        "cost USD"], rows, numeric=(1, 2, 3, 4, 5, 6, 7))
        backend = r.meta.get("llm_label") or r.llm[0].get("backend", "")
        items = []
        chars = 0
        for rec in r.llm:
            err = rec.get("error")
            summary = (f"#{rec.get('seq', '?')} · gen {rec.get('_generation', '?')} · {rec.get('operation', '?')} · "
                       f"{rec.get('model', '')} · {rec.get('tokens_in', 0)}→{rec.get('tokens_out', 0)} tokens · "
                       f"{_num(rec.get('latency_s'), 2)} s")
            prompt, text = str(rec.get("prompt") or ""), rec.get("text")
            chars += len(prompt) + len(str(text or ""))
            body = [h("h5", "prompt"), h("pre", prompt), h("h5", "response"),
                    h("pre", text if text is not None else "(no text)")]
            if err:
                body += [h("h5", "error"), h("pre", f"{rec.get('error_kind') or ''} {err}".strip())]
            items.append(h("details", h("summary", summary, h("span", " error", cls="badge neg") if err else ""),
                           *body, cls="llm"))
        what = f"all {len(r.llm)} requests with prompts and responses"
        if chars > LLM_INLINE_CHARS:
            name = f"llm_{k}.html"
            page = h("main", h("p", h("a", "← back to the report", href="index.html")),
                     h("h1", f"LLM requests of {r.label}"), h("p", f"backend: {backend}", cls="muted"),
                     h("p", "Everything an LLM backend wrote is untrusted text and shown escaped.", cls="muted"),
                     *items)
            (out / name).write_text(_page(f"LLM requests — {r.label}", page, nonce), encoding="utf-8")
            requests = h("p", h("a", what, href=name), f" (on a page of its own: {chars:,} characters)")
        else:
            requests = h("details", h("summary", what), *items, cls="llm-all")
        blocks.append(h("h3", r.label) + h("p", f"backend: {backend}", cls="muted") + table + requests)
    if not blocks:
        return Markup("")
    intro = h("p", "Everything an LLM backend wrote is untrusted text and shown escaped.", cls="muted")
    return _section("llm", "LLM audit", intro, *blocks)


# ----- rollouts -------------------------------------------------------------------------------
def rollout_run(run: str | Path | RunData, rank: int = 1, out: str | Path = "rollout.gif", *, steps: int | None = None,
                fps: float = 25.0, progress: bool = True) -> tuple[Any, EvalRecord]:
    """Render the ``rank``-th best body of a run moving (:func:`autorobotist.report.rollout.rollout_gif`).

    Returns the :class:`~autorobotist.report.rollout.RolloutResult` and the evaluation record.
    """
    from autorobotist.report.rollout import rollout_gif

    data = run if isinstance(run, RunData) else load_run(run)
    ranked = data.ranked()
    if rank < 1 or rank > len(ranked):
        raise ReportError(f"{data.path} has {len(ranked)} successful evaluation(s); --rank must be in 1..{len(ranked)}"
                          if ranked else f"{data.path} has no successful evaluation to roll out")
    rec = ranked[rank - 1]
    kept = Path(data.path) / "policies" / f"{rec.body_hash}.npz"
    policy = kept.read_bytes() if kept.is_file() else None
    res = rollout_gif(Body.from_list(rec.body), data.task, data.size, out, protocol=rec.protocol, params=rec.params,
                      seed=rec.seed, details=rec.details, steps=steps, fps=fps, progress=progress, policy=policy)
    return res, rec


def _rollouts(runs: list[RunData], images: _Images, steps: int | None, progress: bool) -> Markup:
    cards = []
    for i, r in enumerate(runs):
        if not r.ranked():
            continue
        path, rel = images.path(f"rollout_{i}.gif")
        try:
            res, rec = rollout_run(r, 1, path, steps=steps, progress=progress)
        except Exception as exc:  # a broken simulation must not cost the whole report
            cards.append(h("div", h("h3", r.label), h("p", f"rollout failed: {type(exc).__name__}: {exc}",
                                                      cls="banner note"), cls="rollout"))
            continue
        ctrl = res.controller
        honesty = ("the controller that produced the fitness" if ctrl.exact else
                   "NOT the controller behind the run's fitness (that one is not stored)")
        lines = [h("p", h("strong", ctrl.label)), h("p", honesty, cls="small" if ctrl.exact else "small warn"),
                 h("p", f"best body (fitness {_num(rec.fitness)}, eval {rec.eval_index}); episode return "
                   f"{_num(res.episode_return)} over {res.steps} steps", cls="small")]
        lines += [h("p", n, cls="small muted") for n in res.notes]
        cards.append(h("div", h("h3", r.label), h("img", src=rel, alt=f"rollout of the best body of {r.label}",
                                                  cls="gif"), *lines, cls="rollout"))
    if not cards:
        return Markup("")
    intro = h("p", "Simulated in EvoGym and drawn from the simulator's voxel positions (no display needed).",
              cls="muted")
    return _section("rollouts", "Rollouts", intro, h("div", *cards, cls="rollouts"))


# ---------------------------------------------------------------------------------------------
# The page
# ---------------------------------------------------------------------------------------------
_CSS = """
:root{--fg:#1d2433;--muted:#5b6475;--line:#e3e6ec;--panel:#f7f8fa}
*{box-sizing:border-box}
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;color:var(--fg);
margin:0;background:#fff}
header{background:#1d2433;color:#fff;padding:18px 32px 12px}
header h1{margin:0 0 4px;font-size:24px}header p{margin:2px 0}header .sub{font-size:16px}
header .meta{color:#b7c0d3;font-size:12px}
nav{position:sticky;top:0;z-index:5;background:#fff;border-bottom:1px solid var(--line);padding:8px 32px}
nav a{margin-right:16px;color:#2a6f97;text-decoration:none;font-weight:600}nav a:hover{text-decoration:underline}
main{max-width:1240px;margin:0 auto;padding:4px 32px 48px}
section{margin-top:30px}
h2{border-bottom:2px solid var(--line);padding-bottom:4px;margin-bottom:10px}
h3{margin:18px 0 8px}h4{margin:14px 0 6px}h5{margin:10px 0 4px;color:var(--muted)}
table{border-collapse:collapse;margin:8px 0;font-variant-numeric:tabular-nums}
th,td{padding:4px 10px;border-bottom:1px solid var(--line);text-align:left;vertical-align:top}
th{background:var(--panel);font-weight:600;white-space:nowrap}
table.runs td{white-space:nowrap}table.runs td:nth-child(12){white-space:normal;min-width:140px}
.tw{overflow-x:auto;max-width:100%}.num{text-align:right}
tbody tr:nth-child(even){background:#fbfbfd}
.banner{padding:10px 14px;border-radius:6px;margin:12px 0}
.banner.offline{background:#fff4e5;border:1px solid #f0a94f;color:#6b3a00;font-size:15px}
.banner.debug{background:#eef5ff;border:1px solid #9cc3f5;color:#123e73}
.banner.note{background:#f4f4f5;border:1px solid #d4d4d8}
.muted{color:var(--muted)}.small{font-size:12px}.warn{color:#9b1c1c;font-weight:600}
.cards{display:flex;flex-wrap:wrap;gap:10px}
.card{border:1px solid var(--line);border-radius:6px;padding:8px;background:#fff;min-width:104px;max-width:200px}
.card .fit{margin-top:6px}
img.body{image-rendering:pixelated;display:block}
img.plot{max-width:100%;height:auto;border:1px solid var(--line);border-radius:4px}
figure{margin:8px 0}figcaption{color:var(--muted);font-size:12px}
.legend .sw{display:inline-block;width:12px;height:12px;vertical-align:-1px;border:1px solid #ccc;margin-left:8px}
.sw.rigid{background:#262626}.sw.soft{background:#bfbfbf}.sw.hact{background:#fd8e3e}.sw.vact{background:#6dafd6}
.trace{display:flex;flex-wrap:wrap;align-items:stretch;gap:6px}
.trace-card{max-width:210px}.trace-card .why{margin-top:4px}
.parent img.body{display:inline-block;vertical-align:middle;margin:0 2px}
.arrow{align-self:center;color:var(--muted);font-size:22px}
.library{margin-bottom:24px}
.skill{border:1px solid var(--line);border-radius:8px;padding:10px 16px;margin:12px 0;background:var(--panel)}
.skill-head{display:flex;gap:10px;align-items:center}.skill-head .w{margin-left:auto;color:var(--muted)}
code.sid{font-size:15px;font-weight:700;background:#fff;padding:1px 6px;border-radius:4px;border:1px solid var(--line)}
.l1{margin:6px 0}.lvl{font-weight:700;color:var(--muted);font-size:11px}
table.rules td{background:#fff}
.badge{white-space:nowrap;display:inline-block;padding:0 7px;border-radius:10px;font-size:12px;font-weight:600;
background:#e5e7eb}
.badge.pos{background:#e3f4e8;color:#1e6b34}.badge.neg{background:#fde8e8;color:#9b1c1c}
.badge.imp{background:#ede9fe;color:#5b21b6}.badge.add{background:#e0f2fe;color:#075985}
.badge.merge{background:#fef3c7;color:#92400e}.badge.rule{background:#f1f5f9;color:#334155}
.badge.base{background:#e0e7ff;color:#3730a3}
.evidence{display:flex;flex-wrap:wrap;gap:6px}
.ev{display:flex;flex-direction:column;align-items:center;font-size:11px}
.gain.pos{color:#1e6b34}.gain.neg{color:#9b1c1c}
pre{white-space:pre-wrap;word-break:break-word;background:#f6f8fa;border:1px solid var(--line);padding:8px;
max-height:420px;overflow:auto;font-size:12px;margin:0}
details{margin:6px 0}summary{cursor:pointer}details.llm{border-bottom:1px solid var(--line);padding:3px 0}
.rollouts{display:flex;flex-wrap:wrap;gap:16px}.rollout{max-width:500px}.rollout img.gif{border:1px solid var(--line)}
footer{color:var(--muted);font-size:12px;margin-top:40px;border-top:1px solid var(--line);padding-top:8px}
"""

_CHECK_JS = """
(function(){
  var errors = [];
  window.addEventListener('error', function(e){
    var t = e.target;
    errors.push(t && t !== window && t.src ? 'failed to load ' + t.src : String(e.message || e.type));
  }, true);
  document.addEventListener('securitypolicyviolation', function(e){
    errors.push('blocked by the page policy: ' + e.violatedDirective + ' ' + (e.blockedURI || ''));
  });
  window.addEventListener('load', function(){
    var imgs = Array.prototype.slice.call(document.images);
    var broken = imgs.filter(function(i){ return !(i.complete && i.naturalWidth > 0); });
    var d = document.body.dataset;
    d.images = String(imgs.length);
    d.imagesBroken = String(broken.length);
    d.imagesLoaded = broken.length === 0 ? 'true' : 'false';
    d.errors = String(errors.length);
    if (errors.length) { d.errorList = errors.slice(0, 5).join(' | '); }
  });
})();
"""


def _page(title: str, body: Markup, nonce: str) -> str:
    return scrub_text(_page_text(title, body, nonce))


def _page_text(title: str, body: Markup, nonce: str) -> str:
    csp = (f"default-src 'none'; img-src 'self' file: data:; style-src 'unsafe-inline'; "
           f"script-src 'nonce-{nonce}'; base-uri 'none'; form-action 'none'")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta http-equiv=\"Content-Security-Policy\" content=\"{esc(csp)}\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            "<meta name=\"generator\" content=\"autorobotist report\">"
            f"<title>{esc(title)}</title><style>{_CSS}</style>"
            f"<script nonce=\"{nonce}\">{_CHECK_JS}</script></head>\n"
            f"<body>{body}</body></html>\n")


def _expand(runs: Sequence[str | Path] | str | Path) -> list[Path]:
    items = [runs] if isinstance(runs, (str, Path)) else list(runs)
    out: list[Path] = []
    seen: set[Path] = set()
    for item in items:
        for p in find_runs(item):
            key = p.resolve()
            if key not in seen:
                seen.add(key)
                out.append(p)
    if not out:
        raise ReportError("no runs given")
    return out


def write_report(runs: Sequence[str | Path] | str | Path, out_dir: str | Path, baseline: str | Path | None = None,
                 rollouts: bool = False, *, rollout_steps: int | None = None, progress: bool = False,
                 title: str | None = None) -> Path:
    """Write the static report of ``runs`` to ``out_dir/index.html`` (images in ``out_dir/img``); returns its path.

    ``runs``: run folders and/or folders of runs (see :func:`find_runs`).  ``baseline``: the run every
    other run is compared with (added to the runs if missing); default: every ``ga`` run is a baseline
    and each run is compared with the GA run of the same task, size, protocol and seed (or the
    nearest match).  ``rollouts``: also simulate each run's best body into a GIF (seconds per run);
    ``rollout_steps`` overrides its episode length.  A folder written before by this function is
    rewritten (its old images and LLM pages are removed); LLM requests of a run with very much text go
    to a page of their own (``llm_<k>.html``, see :data:`LLM_INLINE_CHARS`).
    """
    started = time.time()
    paths = _expand(runs)
    base_path: Path | None = None
    if baseline is not None:
        found = find_runs(baseline)
        if len(found) != 1:
            raise ReportError(f"--baseline must be one run folder, {baseline} holds {len(found)} runs")
        base_path = found[0]
        if base_path.resolve() not in {p.resolve() for p in paths}:
            paths.append(base_path)
    data = [load_run(p, label) for p, label in zip(paths, _labels(paths), strict=True)]
    if base_path is not None:
        baselines = {i for i, p in enumerate(paths) if p.resolve() == base_path.resolve()}
    else:
        baselines = {i for i, r in enumerate(data) if r.method == "ga"}

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ReportError(f"{out} exists and is not a folder: choose another -o")
    if out.is_dir() and not (out / MARKER).exists() and any(out.iterdir()):
        names = sorted(p.name for p in out.iterdir())
        raise ReportError(f"{out} holds files no report wrote ({', '.join(names[:5])}"
                          f"{', ...' if len(names) > 5 else ''}): choose another -o (a report never overwrites them)")
    if (out / MARKER).exists():  # a report written before: drop its images and pages
        if (out / "img").is_dir():
            shutil.rmtree(out / "img")
        for old in out.glob("llm_*.html"):
            old.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by autorobotist.report.html.write_report\n")
    images = _Images(out)
    nonce = secrets.token_hex(12)

    sections: list[tuple[str, str, Markup]] = [
        ("curves", "Curves", _curves(data, baselines, images)),
        ("compare", "Compare", _compare(data, baselines)),
        ("generations", "Generations", _generations(data)),
        ("elites", "Elites", _elites(data, images)),
        ("trace", "Design trace", _trace(data, images)),
        ("library", "Skill library", _library(data, images)),
        ("llm", "LLM audit", _llm(data, out, nonce)),
    ]
    if rollouts:
        sections.append(("rollouts", "Rollouts", _rollouts(data, images, rollout_steps, progress)))
    present = [(sid, name, html_) for sid, name, html_ in sections if html_]
    nav = _nav([("runs", "Runs"), *[(sid, name) for sid, name, _ in present]])
    header, intro = _header(data, baselines, started)
    elapsed = time.time() - started
    footer = h("footer", f"{len(data)} run(s), {sum(len(r.evals) for r in data)} evaluations, {images.count} images; "
               f"written in {elapsed:.1f} s. Runs: ", join((str(p) for p in paths), ", "))
    body = header + nav + h("main", intro, join(s for _, _, s in present), footer)
    page_title = title or "Auto-Robotist report — " + ", ".join(sorted({r.task for r in data}))
    index = out / "index.html"
    tmp = out / "index.html.tmp"
    tmp.write_text(_page(page_title, body, nonce), encoding="utf-8")
    tmp.replace(index)
    if progress:
        print(f"report: {len(data)} run(s), {images.count} images, {elapsed:.1f} s", file=sys.stderr)
    return index
