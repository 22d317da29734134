"""Cross-scale transfer (paper §3.6) and the upsampling control of Table 2.

Transfer: a target run (``--method auto --import-library runs/SRC``) imports the source run's skill
library keeping L1 and L2 and dropping L3 (imported skills are marked ``imported``).  During the
first ``prior_only_generations`` (K = 5) generations retrieval returns imported skills only; Add
keeps running, so native skills form from target evidence and are retrieved from generation K on.
The static elite-inject pool holds the source run's 5 best bodies: with ``--reference`` they are
shown in every propose prompt (for a cross-grid transfer as examples of the patterns, not to copy);
for a same-grid transfer they are also injected into the target's first generation.

Upsampling control: :func:`upsample_run` evaluates the source elite tiled 2×2 (5×5 → 10×10) under
the source's protocol and seed, stored as a run of its own (method ``upsample``) so ``compare``,
``show`` and reports treat it like any other run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from autorobotist.design.body import Body
from autorobotist.design.ops import upsample
from autorobotist.design.validity import check
from autorobotist.search.base import Candidate, Evaluated, Searcher


class TransferError(ValueError):
    """The source run cannot be used for transfer (explained in the message)."""


def source_elites(src: str | Path, k: int = 5) -> list[dict[str, Any]]:
    """The ``k`` best successfully evaluated bodies of run ``src``: ``{"body", "fitness", "hash"}``."""
    from autorobotist.store.run import RunStore, ranked_records

    with RunStore.open(src, readonly=True) as s:
        recs = ranked_records(s.evaluations())
    seen: set[str] = set()
    out = []
    for r in recs:
        if r.body_hash in seen:
            continue
        seen.add(r.body_hash)
        out.append({"body": r.body, "fitness": r.fitness, "hash": r.body_hash})
        if len(out) == k:
            break
    return out


def load_source(src: str | Path, target_task: str, k: int = 5):
    """(imported library, Transfer context) for a target run importing from run ``src``."""
    from autorobotist.search.auto import Transfer, committed_library
    from autorobotist.skills.library import SkillLibrary
    from autorobotist.store.run import RunStore

    src = Path(src)
    with RunStore.open(src, readonly=True) as s:
        cfg = s.config
        committed = committed_library(s) if cfg.get("method") == "auto" else None
    lib_path = src / "library.json"
    if committed is not None:  # the library of the last committed generation (library.json may lag a crash)
        source_lib = committed[1]
    elif not lib_path.exists():
        raise TransferError(f"{src} has no skill library to import (run it with --method auto first)")
    else:
        source_lib = SkillLibrary.load(lib_path)
    lib = SkillLibrary(delta_max=source_lib.delta_max)
    add_tasks = [] if cfg.get("task") == target_task else [target_task]
    lib.import_library(source_lib, 0, source={"experiment": src.name, "path": str(src), "grid": cfg.get("size"),
                                              "task": cfg.get("task")}, add_tasks=add_tasks)
    transfer = Transfer(source_exp=src.name, source_grid=int(cfg.get("size", 5)), elites=source_elites(src, k))
    return lib, transfer


class UpsampleSearcher(Searcher):
    """Proposes the ``top`` best source bodies tiled to ``size`` once, then is done."""

    name = "upsample"

    def __init__(self, bodies: list[dict[str, Any]], size: int, budget: int):
        super().__init__(budget)
        self.bodies = bodies
        self.size = size
        self.results: list[dict[str, Any]] = []

    def ask(self) -> list[Candidate]:
        if self.done:
            return []
        out = []
        for b in self.bodies[: self.budget]:
            src = Body.from_list(b["body"])
            if self.size % src.size:
                raise TransferError(f"cannot tile a {src.size}x{src.size} body to {self.size}x{self.size}")
            child = upsample(src, self.size // src.size)
            problems = check(child, self.size)
            if problems:  # pragma: no cover - tiling preserves validity
                raise TransferError(f"upsampled body is invalid: {problems}")
            out.append(Candidate(child, None, "upsample",
                                 {"source_hash": b["hash"], "source_fitness": b["fitness"],
                                  "factor": self.size // src.size}))
        return out

    def tell(self, results: list[Evaluated]) -> None:
        self.results = [{"body": r.candidate.body.to_list(), "hash": r.candidate.body.hash, "fitness": r.fitness,
                         "eval_index": r.eval_index} for r in results]
        self.evaluations += len(results)
        self.generation += 1
        self.budget = self.evaluations  # one shot: done after the single batch

    def population(self) -> list[dict[str, Any]]:
        return list(self.results)

    def state_dict(self) -> dict[str, Any]:
        return {"name": self.name, "bodies": self.bodies, "size": self.size, "budget": self.budget,
                "evaluations": self.evaluations, "generation": self.generation, "results": self.results}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.bodies = state["bodies"]
        self.size = int(state["size"])
        self.budget = int(state["budget"])
        self.evaluations = int(state["evaluations"])
        self.generation = int(state["generation"])
        self.results = list(state["results"])


def _build_upsample(cfg: Any, rng: np.random.Generator, ctx: Any) -> Searcher:
    bodies = cfg.options.get("source_elites")
    if not bodies:
        raise TransferError("an upsample run needs options.source_elites (use autorobotist upsample)")
    return UpsampleSearcher(bodies, cfg.size, cfg.budget)


def upsample_run(src: str | Path, out: str | Path, *, size: int = 10, top: int = 1, executor=None,
                 cache=None, progress: bool = False, workers: int | None = None):
    """Evaluate the ``top`` best bodies of run ``src`` tiled to ``size`` as a new run in ``out``."""
    from autorobotist.search.runner import RunConfig, start_run
    from autorobotist.store.run import RunStore

    with RunStore.open(src, readonly=True) as s:
        cfg = s.config
    if not cfg:
        raise TransferError(f"{src} has no configuration")
    if int(cfg["size"]) >= size:
        raise TransferError(f"{src} is {cfg['size']}x{cfg['size']}: upsampling goes to a larger grid than {size}")
    elites = source_elites(src, top)
    if not elites:
        raise TransferError(f"{src} has no successfully evaluated body to upsample")
    rc = RunConfig(cfg["task"], size, "upsample", len(elites), cfg["protocol"], cfg["protocol_params"],
                   int(cfg.get("seed", 0)), pop_size=max(2, len(elites)),
                   options={"source": str(src), "source_method": cfg.get("method"), "source_elites": elites})
    return start_run(rc, out, executor=executor, cache=cache, progress=progress, workers=workers)


def _register() -> None:
    from autorobotist.search.runner import SEARCHERS

    SEARCHERS["upsample"] = _build_upsample


_register()
