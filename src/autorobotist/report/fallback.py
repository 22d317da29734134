"""How much of an agent run was really the GA: the share of Path A slots that fell back to GA mutation.

A Path A slot (skill-conditioned LLM mutation) becomes a GA mutation when the answer is unusable
for that slot (``meta.fallback`` holds the reason) or when the backend has become unavailable
(circuit open, auth error, endpoint down: ``meta.fallback == "LLM backend unavailable"``).  A run
whose Path A slots mostly fell back measures the GA, not the agent: ``show``, ``compare``, the
experiment tables and the HTML report mark it (:data:`MOSTLY_GA`).

Library upkeep fails silently otherwise: :func:`upkeep_failures` counts, per operation (attribute —
re-attribution included —, add, diagnose, merge), the calls made and those that gave nothing usable
(an LLM error, a refusal of an open circuit, an answer unusable as a whole, or an Add answer that asked
to add a skill and had every part of it refused).  A run is *flagged* when its Path A fallback share or
its failed share of upkeep calls is above a threshold the user sets (:data:`FLAG_SHARE`, 10 % by
default; ``--fallback-flag`` of ``show`` / ``compare`` / ``report``, the experiment key
``fallback_flag``), and when its library never formed: Add was asked and not one skill was ever added
(:attr:`FallbackShare.library_never_formed`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from autorobotist.search.auto import SKIPPED_CALL
from autorobotist.search.auto import UNAVAILABLE_FALLBACK as UNAVAILABLE

MOSTLY_GA = 0.5
"""A run whose Path A fallback share is above this is flagged "mostly GA"."""
FLAG_SHARE = 0.10
"""Default threshold: a run whose Path A fallback share or failed upkeep share is above it is flagged."""
UPKEEP_OPS = ("attribute", "add", "diagnose", "merge")
"""The library-upkeep operations whose failed calls are counted."""
_AUDIT_OP = {"attribute": "attribute", "reattribute": "attribute", "add": "add", "diagnose": "diagnose",
             "merge": "merge"}


def check_flag_share(value: float, where: str = "--fallback-flag") -> float:
    """``value`` as a share in [0, 1]; a one-line ValueError naming ``where`` otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a share between 0 and 1 (e.g. 0.1), got {value!r}") from None
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{where} must be a share between 0 and 1 (e.g. 0.1), got {value!r}")
    return v


@dataclass
class OpFailures:
    """Calls of one LLM operation and how many of them gave nothing usable."""

    calls: int = 0
    failed: int = 0

    @property
    def share(self) -> float | None:
        return self.failed / self.calls if self.calls else None


def upkeep_failures(llm_records: Iterable[Mapping[str, Any]], audit: Iterable[Mapping[str, Any]] = ()
                    ) -> dict[str, OpFailures]:
    """Per upkeep operation: calls (LLM records) and failed ones (records with an error, plus answers the
    library audit records as unusable as a whole); a call the agent skipped because the backend was
    unavailable (audit reason :data:`~autorobotist.search.auto.SKIPPED_CALL`) counts as made and failed, and
    an Add answer that asked to add a skill but was refused (audit ``no_add`` with ``requested_action``
    ``add``: e.g. every ``inspired_obs_ids`` invalid) counts as failed."""
    out = {op: OpFailures() for op in UPKEEP_OPS}
    for r in llm_records:
        op = out.get(str(r.get("operation")))
        if op is not None:
            op.calls += 1
            op.failed += int(r.get("error") is not None)
    for e in audit:
        name = _AUDIT_OP.get(str(e.get("op")))
        reason = str(e.get("reason", ""))
        if e.get("event") == "rejected" and name and "answer unusable" in reason:
            out[name].failed += 1
        elif e.get("event") == "rejected" and name and reason == SKIPPED_CALL:
            out[name].calls += 1
            out[name].failed += 1
        elif e.get("event") == "no_add" and e.get("requested_action") == "add":
            out["add"].failed += 1
    return out


def library_state(audit: Iterable[Mapping[str, Any]]) -> tuple[int, int]:
    """``(Add decisions, skills added)`` of a library audit."""
    decisions = added = 0
    for e in audit:
        if e.get("event") in ("add", "no_add"):
            decisions += 1
            added += int(e.get("event") == "add")
    return decisions, added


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
    upkeep: dict[str, OpFailures] = field(default_factory=dict)
    """Library-upkeep calls and failures per operation (:func:`upkeep_failures`)."""
    flag_share: float = FLAG_SHARE
    """The threshold :attr:`flagged` uses."""
    add_decisions: int = 0
    """Add decisions in the library audit (``add`` and ``no_add`` events)."""
    skills_added: int = 0
    """Skills the library ever added."""

    @property
    def library_never_formed(self) -> bool:
        """Add was asked for and no skill was ever added: the run had no library to condition on."""
        return self.add_decisions > 0 and self.skills_added == 0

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
    def upkeep_calls(self) -> int:
        return sum(o.calls for o in self.upkeep.values())

    @property
    def upkeep_failed(self) -> int:
        return sum(o.failed for o in self.upkeep.values())

    @property
    def upkeep_share(self) -> float | None:
        """Failed share of the library-upkeep calls (None without upkeep calls)."""
        return self.upkeep_failed / self.upkeep_calls if self.upkeep_calls else None

    @property
    def flagged(self) -> bool:
        """The Path A fallback share or the failed upkeep share is above :attr:`flag_share`."""
        return self.library_never_formed or any(
            x is not None and x > self.flag_share for x in (self.share, self.upkeep_share))

    def upkeep_line(self) -> str:
        """e.g. ``upkeep calls failed: attribute 3/9, diagnose 4/12 (7/30, 23.3%)``."""
        if not self.upkeep_calls:
            return "upkeep calls: none"
        hit = [f"{op} {o.failed}/{o.calls}" for op, o in self.upkeep.items() if o.failed]
        if not hit:
            return f"upkeep calls failed: none of {self.upkeep_calls}"
        assert self.upkeep_share is not None
        return (f"upkeep calls failed: {', '.join(hit)} ({self.upkeep_failed}/{self.upkeep_calls}, "
                f"{100 * self.upkeep_share:.1f}%)")

    @property
    def unavailable_from(self) -> int | None:
        """First generation with a slot lost to an unavailable backend."""
        return next((g.generation for g in self.generations if g.unavailable), None)

    def line(self) -> str:
        """One human-readable line, e.g. ``Path A: 12/150 slots fell back to GA (8.0%)``."""
        if self.share is None:
            text = "Path A: no skill-conditioned slots"
            if self.library_never_formed:
                text += f"; LIBRARY NEVER FORMED: 0 skills from {self.add_decisions} Add decisions"
            return text
        text = f"Path A: {self.fallback}/{self.path_a} slots fell back to GA ({100 * self.share:.1f}%)"
        if self.unavailable:
            text += (f", {self.unavailable} because the backend was unavailable "
                     f"(from generation {self.unavailable_from})")
        if self.upkeep:
            text += f"; {self.upkeep_line()}"
        if self.library_never_formed:
            text += f"; LIBRARY NEVER FORMED: 0 skills from {self.add_decisions} Add decisions"
        if self.mostly_ga:
            text += " - MOSTLY GA: this run measures the GA, not the agent"
        elif self.flagged:
            text += f" - FLAGGED: above the {100 * self.flag_share:.0f}% fallback threshold"
        return text

    def to_dict(self) -> dict[str, Any]:
        return {
            "path_a": self.path_a, "fallback": self.fallback, "unavailable": self.unavailable, "share": self.share,
            "mostly_ga": self.mostly_ga, "unavailable_from": self.unavailable_from,
            "flag_share": self.flag_share, "flagged": self.flagged, "upkeep_share": self.upkeep_share,
            "upkeep": {op: {"calls": o.calls, "failed": o.failed} for op, o in self.upkeep.items()},
            "add_decisions": self.add_decisions, "skills_added": self.skills_added,
            "library_never_formed": self.library_never_formed,
            "per_generation": [{"generation": g.generation, "path_a": g.path_a, "fallback": g.fallback,
                                "unavailable": g.unavailable, "share": g.share} for g in self.generations],
        }


def fallback_share(records: Iterable[Any], llm_records: Iterable[Mapping[str, Any]] | None = None,
                   audit: Iterable[Mapping[str, Any]] = (), flag_share: float = FLAG_SHARE) -> FallbackShare:
    """The Path A fallback share of a run's evaluation records (objects with generation, origin, meta);
    with ``llm_records`` (and the library ``audit``) also its failed upkeep calls per operation."""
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
    audit = list(audit)
    upkeep = upkeep_failures(llm_records, audit) if llm_records is not None else {}
    decisions, added = library_state(audit)
    return FallbackShare([per[k] for k in sorted(per)], upkeep, flag_share, decisions, added)


def library_audit(path: Any) -> list[dict[str, Any]]:
    """The audit of the run's ``library.json`` ([] when it has none or it cannot be read)."""
    import json
    from pathlib import Path

    f = Path(path) / "library.json"
    try:
        audit = json.loads(f.read_text()).get("audit", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [e for e in audit if isinstance(e, dict)] if isinstance(audit, list) else []


def run_fallback_share(path: Any, flag_share: float = FLAG_SHARE) -> FallbackShare:
    """:func:`fallback_share` of the run stored in ``path``, upkeep failures included."""
    from autorobotist.store import RunStore

    with RunStore.open(path, readonly=True) as store:
        return fallback_share(store.evaluations(), store.llm_records(), library_audit(path), flag_share)
