"""Reading a source run for cross-scale transfer (paper §3.6).

Transfer: a target run (``--method auto --import-library runs/SRC``) imports the source run's skill
library keeping L1 and L2 and dropping L3 (imported skills are marked ``imported``).  During the
first ``prior_only_generations`` (K = 5) generations retrieval returns imported skills only; Add
keeps running, so native skills form from target evidence and are retrieved from generation K on.
The static elite-inject pool holds the source run's 5 best bodies: with ``--reference`` they are
shown in every propose prompt (for a cross-grid transfer as examples of the patterns, not to copy);
for a same-grid transfer they are also injected into the target's first generation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from autorobotist.run.observers import committed_library
from autorobotist.search.auto import Transfer
from autorobotist.search.base import TransferError
from autorobotist.skills.library import RuleSwitches, SkillLibrary
from autorobotist.store.run import RunStore, ranked_records

__all__ = ["TransferError", "load_source", "source_elites"]


def source_elites(src: str | Path, k: int = 5) -> list[dict[str, Any]]:
    """The ``k`` best successfully evaluated bodies of run ``src``: ``{"body", "fitness", "hash"}``."""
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


def load_source(src: str | Path, target_task: str, k: int = 5, switches: RuleSwitches | None = None):
    """(imported library, Transfer context) for a target run importing from run ``src``; ``switches``: the target
    agent's rule switches (default :class:`RuleSwitches`), already in force while the import is applied."""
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
    lib.switches = switches if switches is not None else RuleSwitches()
    add_tasks = [] if cfg.get("task") == target_task else [target_task]
    lib.import_library(source_lib, 0, source={"experiment": src.name, "path": str(src), "grid": cfg.get("size"),
                                              "task": cfg.get("task")}, add_tasks=add_tasks)
    transfer = Transfer(source_exp=src.name, source_grid=int(cfg.get("size", 5)), elites=source_elites(src, k))
    return lib, transfer
