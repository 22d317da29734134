"""The ask/tell search interface and the value objects exchanged with the loop.

A searcher proposes a batch (``ask``), the loop evaluates it, the searcher learns (``tell``).
Searchers never import EvoGym or an LLM client; they see bodies and fitness values only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from autorobotist.design.body import Body


@dataclass(frozen=True)
class Candidate:
    """A proposed body. ``parent`` is the parent's body hash (None for initial samples); ``origin``
    names the operator (``init``, ``mutation``, ``llm``, ``llm_init``, ``fallback``, ...); ``meta`` holds
    JSON-able provenance (slot, skill, intended leaf, path, fallback reason, repair actions)."""

    body: Body
    parent: str | None = None
    origin: str = "init"
    meta: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"body": self.body.to_list(), "parent": self.parent, "origin": self.origin, "meta": self.meta}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Candidate:
        return cls(Body.from_list(d["body"]), d.get("parent"), d.get("origin", "init"), dict(d.get("meta") or {}))


@dataclass(frozen=True)
class Evaluated:
    """A candidate with its outcome. ``fitness`` is None when the evaluation failed (``error`` set)."""

    candidate: Candidate
    fitness: float | None
    error: str | None
    eval_index: int

    @property
    def ok(self) -> bool:
        return self.fitness is not None and self.error is None


class SearchExhausted(RuntimeError):
    """The searcher cannot propose any new body (explained in the message)."""


class SearchHalted(RuntimeError):
    """The searcher asks the loop to stop before the next generation (the run stays resumable)."""


class TransferError(ValueError):
    """A source run cannot be used for transfer or upsampling (explained in the message)."""


class Searcher:
    """Base class for ask/tell searchers with a fixed evaluation budget."""

    name = "searcher"

    def __init__(self, budget: int):
        if budget < 1:
            raise ValueError(f"budget must be a positive number of evaluations, got {budget}")
        self.budget = budget
        self.evaluations = 0  # bodies told so far (successful or failed: both cost an evaluation)
        self.generation = 0

    @property
    def done(self) -> bool:
        return self.evaluations >= self.budget

    def ask(self) -> list[Candidate]:
        raise NotImplementedError

    def tell(self, results: list[Evaluated]) -> None:
        raise NotImplementedError

    def population(self) -> list[dict[str, Any]]:
        """The current population as JSON-able rows (for per-generation snapshots)."""
        return []

    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_state_dict(self, state: dict[str, Any]) -> None:
        raise NotImplementedError


def rng_state(rng) -> dict[str, Any]:
    """JSON-able state of a ``numpy.random.Generator``."""
    return rng.bit_generator.state


def restore_rng(state: dict[str, Any]):
    import numpy as np

    name = state["bit_generator"]
    bg = getattr(np.random, name)()
    bg.state = state
    return np.random.Generator(bg)
