"""The table of searchers a run can use: method name -> builder ``(cfg, rng, ctx) -> Searcher``.

Each entry lists the options its method knows (:data:`OPTIONS`); :func:`check_options` rejects any
other name with the known ones, so a typo is never silently dropped.  A builder with ``ctx.store``
None only validates (no file is written); with a store it also hooks the searcher to it (the
agent's LLM recording and library snapshots).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autorobotist.run.config import RunConfig, RunContext
from autorobotist.run.observers import LibraryObserver
from autorobotist.run.services import build_llm, record_llm
from autorobotist.run.transfer import load_source
from autorobotist.search.auto import AgentConfig, AutoRobotist
from autorobotist.search.base import Searcher, TransferError
from autorobotist.search.ga import GAConfig, GeneticAlgorithm
from autorobotist.search.upsample import UpsampleSearcher
from autorobotist.skills.library import SkillLibrary
from autorobotist.skills.prompts import TemplateSet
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
    llm = ctx.llm if ctx.llm is not None else build_llm(opts["llm"])
    store = ctx.store
    holder: dict[str, AutoRobotist] = {}
    if store is not None:
        def generation() -> int | None:
            return holder["s"].generation if "s" in holder else None

        llm = record_llm(llm, store, opts.get("llm", ""), templates, generation)
    agent = AutoRobotist(acfg, cfg.budget, rng, llm, task.name, task.description, library=library,
                         transfer=transfer)
    agent.templates = templates
    if store is not None:
        holder["s"] = agent
        agent.observers.append(LibraryObserver(store.path))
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
    "auto": (frozenset(AgentConfig.__dataclass_fields__) - {"size", "pop_size"}) | {"llm", "import_library"},
    "upsample": frozenset({"source", "source_method", "source_elites"}),
}
"""Method name -> the option names its builder reads (``size`` and ``pop_size`` are run fields)."""


def check_options(method: str, options: dict[str, object]) -> None:
    """Raise :class:`UnknownOptionError` for an option ``method`` does not know, naming the known ones."""
    unknown = sorted(set(options) - OPTIONS[method])
    if unknown:
        raise UnknownOptionError(f"unknown {method} option(s) {unknown}; known: {sorted(OPTIONS[method])}")


def build_searcher(cfg: RunConfig, ctx: RunContext) -> Searcher:
    """The searcher of ``cfg`` (seeded with ``cfg.seed``), its options checked first."""
    if cfg.method not in SEARCHERS:
        raise ValueError(f"unknown method {cfg.method!r}; known: {sorted(SEARCHERS)}")
    check_options(cfg.method, cfg.options)
    return SEARCHERS[cfg.method](cfg, np.random.default_rng(cfg.seed), ctx)
