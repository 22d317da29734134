"""Static HTML reports of runs: ``write_report(runs, out_dir)`` → ``out_dir/index.html`` plus ``img/``.

The report is self-contained: inline CSS, one small inline script (a load checker, see below), local
images only; it opens from disk with no server and no network.  A Content-Security-Policy allows
nothing else (no remote loads; scripts only with the report's nonce).  The markup lives in Jinja2
templates (``report/templates``) rendered with autoescaping on, so every text that comes from a run
is escaped unless a template wrote it; LLM-written text (prompts, answers, skill conditions, rule
descriptions, reasoning) is untrusted by construction and only ever shown as text.

Sections (each only when it has content; :mod:`autorobotist.report.sections` computes what they show):

1. header: task / size / protocol / seeds of the runs, a runs table, and banners for offline-heuristic
   runs ("offline heuristic — no language model was used"), the ``debug`` pseudo-fitness and the
   ``open-loop`` protocol (not a PPO fitness);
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

import functools
import secrets
import shutil
import sys
import time
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
from markupsafe import Markup

from autorobotist.report import sections
from autorobotist.report.data import ReportError, expand_runs, find_runs, labels, load_run
from autorobotist.report.images import ReportImages
from autorobotist.report.sections import OFFLINE_BANNER
from autorobotist.sanitize import scrub_text

__all__ = ["LLM_INLINE_CHARS", "MARKER", "OFFLINE_BANNER", "ReportError", "render", "write_report"]

MARKER = ".autorobotist-report"
"""File marking a folder as written by :func:`write_report` (its ``img/`` is replaced on rewrite)."""
LLM_INLINE_CHARS = 4_000_000
"""Above this many characters of prompts and responses, a run's LLM requests get a page of their own."""
TEMPLATES = "autorobotist.report"
"""The package whose ``templates/`` folder holds the report's templates, stylesheet and load checker."""


@functools.cache
def _environment() -> jinja2.Environment:
    """The report's template engine: autoescaping on for every template, undefined names are errors."""
    env = jinja2.Environment(loader=jinja2.PackageLoader(TEMPLATES, "templates"), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True)
    files = resources.files(TEMPLATES) / "templates"
    # the stylesheet and the script are the report's own files: trusted as they are, never templated
    env.globals["css"] = Markup(files.joinpath("report.css").read_text(encoding="utf-8"))
    env.globals["check_js"] = Markup(files.joinpath("check.js").read_text(encoding="utf-8"))
    return env


def render(template: str, **context: Any) -> str:
    """Render ``template`` (a name under ``report/templates``) and scrub secrets from the page."""
    return scrub_text(_environment().get_template(template).render(**context))


SECTIONS = (
    ("curves", "Curves", "sections/curves.html.j2"),
    ("compare", "Compare", "sections/compare.html.j2"),
    ("generations", "Generations", "sections/generations.html.j2"),
    ("elites", "Elites", "sections/elites.html.j2"),
    ("trace", "Design trace", "sections/trace.html.j2"),
    ("library", "Skill library", "sections/library.html.j2"),
    ("llm", "LLM audit", "sections/llm.html.j2"),
    ("rollouts", "Rollouts", "sections/rollouts.html.j2"),
)
"""(id, nav title, template) of the sections after the runs table, in page order."""


def _prepare_out(out: Path) -> None:
    """Create ``out``, or clear the images and pages of a report written there before; never touch other files."""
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


def write_report(runs: Sequence[str | Path] | str | Path, out_dir: str | Path, baseline: str | Path | None = None,
                 rollouts: bool = False, *, rollout_steps: int | None = None, progress: bool = False,
                 title: str | None = None, fallback_flag: float | None = None) -> Path:
    """Write the static report of ``runs`` to ``out_dir/index.html`` (images in ``out_dir/img``); returns its path.

    ``runs``: run folders and/or folders of runs (see :func:`~autorobotist.report.data.find_runs`).
    ``baseline``: the run every other run is compared with (added to the runs if missing); default:
    every ``ga`` run is a baseline and each run is compared with the GA run of the same task, size,
    protocol and seed (or the nearest match).  ``rollouts``: also simulate each run's best body into a
    GIF (seconds per run); ``rollout_steps`` overrides its episode length.  A folder written before by
    this function is rewritten (its old images and LLM pages are removed); LLM requests of a run with
    very much text go to a page of their own (``llm_<k>.html``, see :data:`LLM_INLINE_CHARS`).
    ``fallback_flag``: the share above which an agent run's GA fallback or failed upkeep is flagged
    (default :data:`~autorobotist.report.fallback.FLAG_SHARE`).
    """
    started = time.time()
    paths = expand_runs(runs)
    base_path: Path | None = None
    if baseline is not None:
        found = find_runs(baseline)
        if len(found) != 1:
            raise ReportError(f"--baseline must be one run folder, {baseline} holds {len(found)} runs")
        base_path = found[0]
        if base_path.resolve() not in {p.resolve() for p in paths}:
            paths.append(base_path)
    data = [load_run(p, label) for p, label in zip(paths, labels(paths), strict=True)]
    if base_path is not None:
        baselines = {i for i, p in enumerate(paths) if p.resolve() == base_path.resolve()}
    else:
        baselines = {i for i, r in enumerate(data) if r.method == "ga"}

    out = Path(out_dir)
    _prepare_out(out)
    images = ReportImages(out)
    nonce = secrets.token_hex(12)

    content: dict[str, Any] = {
        "curves": sections.curves(data, baselines, images),
        "compare": sections.comparison(data, baselines),
        "generations": sections.generations(data),
        "elites": sections.elites(data, images),
        "trace": sections.trace(data, images),
        "library": sections.library(data, images),
        "llm": sections.llm(data),
        "rollouts": sections.rollouts(data, images, rollout_steps, progress) if rollouts else None,
    }
    for block in (content["llm"] or {"blocks": []})["blocks"]:
        block["page"] = None
        if block["chars"] > LLM_INLINE_CHARS:
            block["page"] = f"llm_{block['k']}.html"
            (out / block["page"]).write_text(render("llm_page.html.j2", title=f"LLM requests — {block['label']}",
                                                    block=block, nonce=nonce), encoding="utf-8")
    present = [(sid, name, template, content[sid]) for sid, name, template in SECTIONS if content[sid] is not None]
    header = sections.header(data, baselines, started, fallback_flag)
    elapsed = time.time() - started
    footer = (f"{len(data)} run(s), {sum(len(r.evals) for r in data)} evaluations, {images.count} images; "
              f"written in {elapsed:.1f} s. Runs: " + ", ".join(str(p) for p in paths))
    page_title = title or "Auto-Robotist report — " + ", ".join(sorted({r.task for r in data}))
    nav = [("runs", "Runs"), *[(sid, name) for sid, name, _, _ in present]]
    page = render("report.html.j2", title=page_title, nonce=nonce, header=header, nav=nav,
                  sections=present, footer=footer)
    index = out / "index.html"
    tmp = out / "index.html.tmp"
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(index)
    if progress:
        print(f"report: {len(data)} run(s), {images.count} images, {elapsed:.1f} s", file=sys.stderr)
    return index
