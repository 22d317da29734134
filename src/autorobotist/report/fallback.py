"""How much of an agent run was really the GA: the share of Path A slots that fell back to GA mutation.

A Path A slot (skill-conditioned LLM mutation) becomes a GA mutation when the answer is unusable
for that slot (``meta.fallback`` holds the reason) or when the backend has become unavailable
(circuit open, auth error, endpoint down: ``meta.fallback == "LLM backend unavailable"``).  A run
whose Path A slots mostly fell back measures the GA, not the agent: ``show``, ``compare``, the
experiment tables and the HTML report mark it (:data:`MOSTLY_GA`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from autorobotist.search.auto import UNAVAILABLE_FALLBACK as UNAVAILABLE

MOSTLY_GA = 0.5
"""A run whose Path A fallback share is above this is flagged "mostly GA"."""


@dataclass
class GenerationShare:
    generation: int
    path_a: int
    """Path A slots of the generation."""
    fallback: int
    """Of those, filled by GA mutation."""
    unavailable: int
    """Of those, because the backend was unavailable."""

    @property
    def share(self) -> float | None:
        return self.fallback / self.path_a if self.path_a else None


@dataclass
class FallbackShare:
    """Path A slots and their GA fallbacks, per generation and in total."""

    generations: list[GenerationShare] = field(default_factory=list)

    @property
    def path_a(self) -> int:
        return sum(g.path_a for g in self.generations)

    @property
    def fallback(self) -> int:
        return sum(g.fallback for g in self.generations)

    @property
    def unavailable(self) -> int:
        return sum(g.unavailable for g in self.generations)

    @property
    def share(self) -> float | None:
        """Fallback share over all Path A slots (None without Path A slots, e.g. a GA run)."""
        return self.fallback / self.path_a if self.path_a else None

    @property
    def mostly_ga(self) -> bool:
        return self.share is not None and self.share > MOSTLY_GA

    @property
    def unavailable_from(self) -> int | None:
        """First generation with a slot lost to an unavailable backend."""
        return next((g.generation for g in self.generations if g.unavailable), None)

    def line(self) -> str:
        """One human-readable line, e.g. ``Path A: 12/150 slots fell back to GA (8.0%)``."""
        if self.share is None:
            return "Path A: no skill-conditioned slots"
        text = f"Path A: {self.fallback}/{self.path_a} slots fell back to GA ({100 * self.share:.1f}%)"
        if self.unavailable:
            text += (f", {self.unavailable} because the backend was unavailable "
                     f"(from generation {self.unavailable_from})")
        if self.mostly_ga:
            text += " - MOSTLY GA: this run measures the GA, not the agent"
        return text

    def to_dict(self) -> dict[str, Any]:
        return {
            "path_a": self.path_a, "fallback": self.fallback, "unavailable": self.unavailable, "share": self.share,
            "mostly_ga": self.mostly_ga, "unavailable_from": self.unavailable_from,
            "per_generation": [{"generation": g.generation, "path_a": g.path_a, "fallback": g.fallback,
                                "unavailable": g.unavailable, "share": g.share} for g in self.generations],
        }


def fallback_share(records: Iterable[Any]) -> FallbackShare:
    """The Path A fallback share of a run's evaluation records (objects with generation, origin, meta)."""
    per: dict[int, GenerationShare] = {}
    for r in records:
        meta = r.meta or {}
        if meta.get("path") != "A":
            continue
        g = per.setdefault(int(r.generation), GenerationShare(int(r.generation), 0, 0, 0))
        g.path_a += 1
        if r.origin == "fallback":
            g.fallback += 1
            g.unavailable += int(meta.get("fallback") == UNAVAILABLE)
    return FallbackShare([per[k] for k in sorted(per)])


def run_fallback_share(path: Any) -> FallbackShare:
    """:func:`fallback_share` of the run stored in ``path``."""
    from autorobotist.store import RunStore

    with RunStore.open(path, readonly=True) as store:
        return fallback_share(store.evaluations())
