"""The table of searchers a run can use: method name -> builder ``(cfg, rng, ctx) -> Searcher``.

Each entry lists the options its method knows (:data:`OPTIONS`); :func:`check_options` rejects any
other name with the known ones, so a typo is never silently dropped.  Building writes nothing (so a
configuration is checked before its run folder exists); :func:`attach_store` then hooks the searcher
to its run store (the agent's LLM recording and library snapshots).
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autorobotist.evaluation.protocols.base import type_problem
from autorobotist.run.config import RunConfig, RunContext
from autorobotist.run.observers import LibraryObserver, committed_library
from autorobotist.run.services import build_llm, llm_concurrency, record_llm
from autorobotist.run.transfer import load_source
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.search.base import Searcher, TransferError
from autorobotist.search.ga import GAConfig, GeneticAlgorithm
from autorobotist.search.profiles import (
    AUTO_PLUS,
    DEFAULT_PROFILE,
    PRIOR_ONLY_COUNTS,
    PROFILE_SWITCHES,
    PROFILES,
    apply_profile,
)
from autorobotist.search.upsample import UpsampleSearcher
from autorobotist.skills.library import SkillLibrary
from autorobotist.skills.prompts import PROMPT_SETS, TemplateSet, lost_context
from autorobotist.store.run import RunStore
from autorobotist.tasks import get_task

SearcherBuilder = Callable[[RunConfig, np.random.Generator, RunContext], Searcher]


class UnknownOptionError(ValueError):
    """A run configuration names an option its method does not know (the message lists the known ones), or
    gives one a value of the wrong type or out of its range."""


def _build_ga(cfg: RunConfig, rng: np.random.Generator, ctx: RunContext) -> Searcher:
    return GeneticAlgorithm(GAConfig(size=cfg.size, pop_size=cfg.pop_size, **cfg.options), cfg.budget, rng)


def _build_auto(cfg: RunConfig, rng: np.random.Generator, ctx: RunContext) -> Searcher:
    opts = apply_profile(cfg.options)  # the profile's switches where the options set none
    agent_opts = {k: v for k, v in opts.items() if k in AgentConfig.__dataclass_fields__}
    task = get_task(cfg.task)
    library = transfer = None
    if opts.get("import_library"):
        agent_opts.setdefault("reference", True)
    acfg = AgentConfig(size=cfg.size, pop_size=cfg.pop_size, **agent_opts)
    if opts.get("import_library"):
        library, transfer = load_source(opts["import_library"], task.name, acfg.elite_inject, acfg.rule_switches())
    if library is None:
        library = SkillLibrary(delta_max=acfg.delta_max)
    templates = TemplateSet.for_run(acfg.prompts, acfg.prompt_set)
    llm = ctx.llm if ctx.llm is not None else build_llm(opts["llm"], llm_options=opts.get("llm_options"))
    llm_concurrency(opts, llm)  # checked before the run folder exists
    agent = AutoRobotist(acfg, cfg.budget, rng, llm, task.name, task.description, library=library,
                         transfer=transfer)
    agent.templates = templates
    for msg in lost_context(templates, transfer is not None, acfg.reference, history=not acfg.no_l2l3,
                            cold_start_context=acfg.transfer_init_context):
        agent.warn(msg)
    return agent


def _build_upsample(cfg: RunConfig, rng: np.random.Generator, ctx: RunContext) -> Searcher:
    bodies = cfg.options.get("source_elites")
    if not bodies:
        raise TransferError("an upsample run needs options.source_elites (use autorobotist upsample)")
    return UpsampleSearcher(bodies, cfg.size, cfg.budget)


SEARCHERS: dict[str, SearcherBuilder] = {
    "ga": _build_ga,
    "auto": _build_auto,
    "upsample": _build_upsample,
}
"""Method name -> builder."""

OPTIONS: dict[str, frozenset[str]] = {
    "ga": frozenset(GAConfig.__dataclass_fields__) - {"size", "pop_size"},
    "auto": (frozenset(AgentConfig.__dataclass_fields__) - {"size", "pop_size"})
    | {"llm", "llm_options", "llm_concurrency", "llm_host", "import_library"},
    "upsample": frozenset({"source", "source_method", "source_elites"}),
}
"""Method name -> the option names its builder reads (``size`` and ``pop_size`` are run fields)."""


POP = "pop_size"
"""A bound that is the run's population size."""
CELLS = "cells"
"""A bound that is the number of voxels of the run's grid (size²)."""


@dataclass(frozen=True)
class Bound:
    """The range of a numeric option: ``lo <= value <= hi`` (``lo_open``: ``lo < value``); a bound may be
    :data:`POP` or :data:`CELLS`, resolved against the run."""

    lo: float | str | None = None
    hi: float | str | None = None
    lo_open: bool = False

    def text(self) -> str:
        lo = "" if self.lo is None else f"{self.lo} {'<' if self.lo_open else '<='} "
        hi = "" if self.hi is None else f" <= {self.hi}"
        return f"{lo}value{hi}"


#: The one declaration of every searcher option's range; its type is the config field's annotation
#: (:data:`OPTION_TYPES`), checked like protocol parameters (finite numbers, ``bool`` no number).
OPTION_BOUNDS: dict[str, dict[str, Bound]] = {
    "ga": {
        "mutation_rate": Bound(0.0, 1.0, lo_open=True), "max_attempts": Bound(1, 100_000),
        "max_survival": Bound(0.0, 1.0), "stall_limit": Bound(1, 10_000_000),
    },
    "auto": {
        "path_a": Bound(0, POP), "elite_k": Bound(1, POP), "mutation_range": Bound(1, CELLS),
        "temperature": Bound(0.0, 2.0), "delta_max": Bound(0.0, None, lo_open=True),
        "reattribution_threshold": Bound(1, 100_000), "add_contrast": Bound(1, POP),
        "history_limit": Bound(0, 1000), "diagnose_limit": Bound(1, 1000), "prior_only_generations": Bound(0, 100_000),
        "elite_inject": Bound(0, 1000), "mutation_rate": Bound(0.0, 1.0, lo_open=True),
        "llm_context": Bound(256, 10**8),
    },
}
#: Options whose value is one of a few names (checked with the types and bounds, before any run folder exists).
OPTION_CHOICES: dict[str, dict[str, tuple[Any, ...]]] = {
    "auto": {"profile": PROFILES, "prompt_set": PROMPT_SETS, "prior_only_counts": PRIOR_ONLY_COUNTS},
}
OPTION_TYPES: dict[str, dict[str, Any]] = {
    "ga": typing.get_type_hints(GAConfig),
    "auto": {**typing.get_type_hints(AgentConfig), "llm": str, "llm_host": str, "import_library": str},
    "upsample": {},
}
"""Method name -> option name -> the type its value must have (from the config dataclasses)."""


def _value_problem(method: str, key: str, value: Any, size: int, pop_size: int) -> str | None:
    """Why ``value`` cannot be option ``key`` of ``method`` (type, then range), or None."""
    problem = type_problem(value, OPTION_TYPES[method].get(key, Any))
    if problem:
        return f"must be {problem}"
    choices = OPTION_CHOICES.get(method, {}).get(key)
    if choices is not None and value is not None and value not in choices:
        return f"must be one of {list(choices)}"
    bound = OPTION_BOUNDS.get(method, {}).get(key)
    if bound is None or value is None:
        return None
    limits = {POP: pop_size, CELLS: size * size}
    lo = limits.get(bound.lo, bound.lo) if isinstance(bound.lo, str) else bound.lo
    hi = limits.get(bound.hi, bound.hi) if isinstance(bound.hi, str) else bound.hi
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    if key == "mutation_range" and (len(values) != 2 or values[0] > values[1]):
        return "a pair [low, high] with low <= high"
    for v in values:
        if (lo is not None and (v < lo or (bound.lo_open and v <= lo))) or (hi is not None and v > hi):
            shown = bound.text().replace(POP, f"pop_size ({pop_size})").replace(CELLS, f"size² ({size * size})")
            return f"satisfy {shown}"
    return None


def _shown(value: object) -> str:
    """``value`` for an error line: short, and never a 4,300-digit number (str() of one raises)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of {value.bit_length()} bits"
    try:
        text = repr(value)
    except ValueError:
        text = f"a {type(value).__name__}"
    return text if len(text) <= 80 else text[:79] + "…"


def check_options(method: str, options: Mapping[str, object], size: int = 5, pop_size: int = 25) -> None:
    """Raise :class:`UnknownOptionError` for an option ``method`` does not know (naming the known ones), or
    whose value has the wrong type or is out of its declared range (:data:`OPTION_BOUNDS`)."""
    unknown = sorted(set(options) - OPTIONS[method])
    if unknown:
        raise UnknownOptionError(f"unknown {method} option(s) {unknown}; known: {sorted(OPTIONS[method])}")
    for key, value in options.items():
        problem = _value_problem(method, key, value, size, pop_size)
        if problem:
            raise UnknownOptionError(f"{method} option {key} {problem}, got {_shown(value)}")


def profile_options(profile: str | None, llm: str | None = None) -> dict[str, Any]:
    """The ``profile`` option a new agent run records (``autorobotist run --profile``).

    ``profile`` None: the profile and switches of the run a ``replay:runs/NAME`` backend replays (so its
    prompts are the recorded ones), else :data:`~autorobotist.search.profiles.DEFAULT_PROFILE`.  The profile
    is always recorded by name: a configuration without one runs with the agent's defaults
    (:data:`~autorobotist.search.profiles.UNNAMED`), which are not ``auto+``'s."""
    if profile is None:
        source = Path(llm.partition(":")[2]) if llm and llm.startswith("replay:") else None
        if source is not None and (source / "run.sqlite").exists():
            try:
                with RunStore.open(source, readonly=True) as store:
                    options = store.config.get("options") or {}
            except Exception:  # the replay backend reports an unreadable source itself
                options = None
            if options is not None:
                keys = {"profile", *PROFILE_SWITCHES[AUTO_PLUS]}
                return {k: v for k, v in options.items() if k in keys}
        profile = DEFAULT_PROFILE
    if profile not in PROFILES:
        raise UnknownOptionError(f"profile must be one of {list(PROFILES)}, got {profile!r}")
    return {"profile": profile}


def build_searcher(cfg: RunConfig, ctx: RunContext) -> Searcher:
    """The searcher of ``cfg`` (seeded with ``cfg.seed``), its options checked first; writes nothing."""
    if cfg.method not in SEARCHERS:
        raise ValueError(f"unknown method {cfg.method!r}; known: {sorted(SEARCHERS)}")
    check_options(cfg.method, cfg.options, cfg.size, cfg.pop_size)
    return SEARCHERS[cfg.method](cfg, np.random.default_rng(cfg.seed), ctx)


def attach_store(searcher: Searcher, cfg: RunConfig, store: RunStore) -> None:
    """Hook ``searcher`` to its run store: the agent's LLM calls are recorded there and its library
    is written after every generation (other searchers need nothing)."""
    if isinstance(searcher, AutoRobotist):
        searcher.llm = record_llm(searcher.llm, store, cfg.options.get("llm", ""), searcher.templates,
                                  lambda: searcher.generation, llm_concurrency(cfg.options, searcher.llm))
        observer = LibraryObserver(store.path)
        searcher.observers.append(observer)
        committed = committed_library(store)
        if committed is not None:  # a resume: library.json may be older than the last commit
            observer.write(*committed)
