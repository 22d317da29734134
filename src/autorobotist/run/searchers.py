"""The table of searchers a run can use: method name -> builder ``(cfg, rng, ctx) -> Searcher``.

Each entry lists the options its method knows (:data:`OPTIONS`); :func:`check_options` rejects any
other name with the known ones, so a typo is never silently dropped.  Building writes nothing (so a
configuration is checked before its run folder exists); :func:`attach_store` then hooks the searcher
to its run store (the agent's LLM recording and library snapshots).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autorobotist.run.config import RunConfig, RunContext
from autorobotist.run.observers import LibraryObserver, committed_library
from autorobotist.run.services import build_llm, llm_concurrency, record_llm
from autorobotist.run.transfer import load_source
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.search.base import Searcher, TransferError
from autorobotist.search.ga import GAConfig, GeneticAlgorithm
from autorobotist.search.upsample import UpsampleSearcher
from autorobotist.skills.library import SkillLibrary
from autorobotist.skills.prompts import TemplateSet
from autorobotist.store.run import RunStore
from autorobotist.tasks import get_task

SearcherBuilder = Callable[[RunConfig, np.random.Generator, RunContext], Searcher]


class UnknownOptionError(ValueError):
    """A run configuration names an option its method does not know (the message lists the known ones)."""


def _build_ga(cfg: RunConfig, rng: np.random.Generator, ctx: RunContext) -> Searcher:
    return GeneticAlgorithm(GAConfig(size=cfg.size, pop_size=cfg.pop_size, **cfg.options), cfg.budget, rng)


def _build_auto(cfg: RunConfig, rng: np.random.Generator, ctx: RunContext) -> Searcher:
    opts = dict(cfg.options)
    agent_opts = {k: v for k, v in opts.items() if k in AgentConfig.__dataclass_fields__}
    task = get_task(cfg.task)
    library = transfer = None
    if opts.get("import_library"):
        agent_opts.setdefault("reference", True)
        library, transfer = load_source(opts["import_library"], task.name, int(agent_opts.get("elite_inject", 5)))
    acfg = AgentConfig(size=cfg.size, pop_size=cfg.pop_size, **agent_opts)
    if library is None:
        library = SkillLibrary(delta_max=acfg.delta_max)
    templates = TemplateSet.from_dir(acfg.prompts) if acfg.prompts else TemplateSet.package()
    llm = ctx.llm if ctx.llm is not None else build_llm(opts["llm"], llm_options=opts.get("llm_options"))
    llm_concurrency(opts, llm)  # checked before the run folder exists
    agent = AutoRobotist(acfg, cfg.budget, rng, llm, task.name, task.description, library=library,
                         transfer=transfer)
    agent.templates = templates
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
    | {"llm", "llm_options", "llm_concurrency", "import_library"},
    "upsample": frozenset({"source", "source_method", "source_elites"}),
}
"""Method name -> the option names its builder reads (``size`` and ``pop_size`` are run fields)."""


def check_options(method: str, options: dict[str, object]) -> None:
    """Raise :class:`UnknownOptionError` for an option ``method`` does not know, naming the known ones."""
    unknown = sorted(set(options) - OPTIONS[method])
    if unknown:
        raise UnknownOptionError(f"unknown {method} option(s) {unknown}; known: {sorted(OPTIONS[method])}")


def build_searcher(cfg: RunConfig, ctx: RunContext) -> Searcher:
    """The searcher of ``cfg`` (seeded with ``cfg.seed``), its options checked first; writes nothing."""
    if cfg.method not in SEARCHERS:
        raise ValueError(f"unknown method {cfg.method!r}; known: {sorted(SEARCHERS)}")
    check_options(cfg.method, cfg.options)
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
