"""The searcher of the upsampling control (Table 2): source elites tiled to a larger grid, once.

:func:`autorobotist.run.upsample.upsample_run` reads the source run and starts a run with it.
"""

from __future__ import annotations

from typing import Any

from autorobotist.design.body import Body
from autorobotist.design.ops import upsample
from autorobotist.design.validity import check
from autorobotist.search.base import Candidate, Evaluated, Searcher, TransferError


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
