"""The runs a report shows, read once: finding run folders, loading each into a :class:`RunData`.

``find_runs`` accepts a run folder or a folder of runs (every subfolder holding ``run.sqlite``,
however deep); ``load_run`` reads one run's store, its library and the library's per-generation
snapshots.  Nothing here writes or draws.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autorobotist.run.summary import RunSummary, summarise_store
from autorobotist.skills.library import SkillLibrary
from autorobotist.store.run import EvalRecord, RunStore, ranked_records

__all__ = ["ReportError", "RunData", "expand_runs", "find_runs", "labels", "load_run"]


class ReportError(ValueError):
    """The report cannot be written as asked (no runs found, unreadable run, bad baseline)."""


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
    summary: RunSummary | None = None
    """The run's summary (:mod:`autorobotist.run.summary`): best fitness, GA-fallback share, token usage and
    confirmation, from the records above (set by :func:`load_run`)."""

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
    def llm_setup(self) -> str:
        """What answered an agent run's LLM calls, in words (:func:`autorobotist.llm.describe.agent_setup`;
        "" for a run of a method without an LLM backend)."""
        if self.method != "auto":
            return ""
        from autorobotist.llm.describe import agent_setup

        return agent_setup(self.config.get("options") or {}, self.meta.get("llm_label")).text()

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
    library, snapshots, library_error = _load_library(p)
    with store:
        meta = {k: store.meta(k) for k in ("llm_label", "llm_is_language_model", "llm_backend", "stop_reason",
                                           "prompt_templates")}
        llm = store.llm_records(with_generation=True)
        evals = store.evaluations()
        summary = summarise_store(store, evals=evals, llm_records=llm,
                                  audit=library.audit if library is not None else ())
        data = RunData(p, label or p.name, store.config, store.status, meta, evals, store.generations(), llm,
                       library, snapshots, library_error, summary)
    return data



def labels(paths: Sequence[Path]) -> list[str]:
    """Short unique labels: folder names, or paths relative to the common parent when names repeat."""
    names = [p.name or str(p) for p in paths]
    if len(set(names)) == len(names):
        return names
    resolved = [p.resolve() for p in paths]
    common = Path(os.path.commonpath([str(r) for r in resolved]))
    return [str(r.relative_to(common)) if r != common else r.name for r in resolved]




def expand_runs(runs: Sequence[str | Path] | str | Path) -> list[Path]:
    """Run folders of ``runs`` (folders and/or folders of runs), each once, in the order given."""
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

