"""One run's summary, computed once from its store: the facts ``show``, ``compare``, the experiment's
``runs.csv`` and tables and the HTML report print.

:class:`RunSummary` holds the run's configuration in brief, its status, evaluations (failed ones
counted), the best body and its fitness (the paper's maximal fitness f(E): the maximum of single
evaluations on the run's seed), for an agent run its GA-fallback share and failed library-upkeep
calls (:mod:`autorobotist.report.fallback`) and LLM token usage (:mod:`autorobotist.report.usage`),
and its confirmation (:class:`Confirmation`): the fitness of its best bodies on fresh seeds
(:mod:`autorobotist.run.confirm`), or None when the run was never confirmed.

:func:`read_summary` opens a run folder read-only; :func:`summarise_store` works on an open store
and takes records its caller has already read (the report reads them once for every section).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autorobotist.report.fallback import (
    FLAG_SHARE,
    MOSTLY_GA,
    FallbackShare,
    check_flag_share,
    fallback_share,
    library_audit,
)
from autorobotist.report.usage import TokenUsage, token_usage
from autorobotist.run.confirm import BodyConfirmation, by_body
from autorobotist.store.confirm import confirmations, settings
from autorobotist.store.run import EvalRecord, RunStore, best_record

AGENT_METHODS = frozenset({"auto"})
"""Methods whose runs ask an LLM backend: their summary carries the GA-fallback share and token usage."""
PPO_PROTOCOLS = frozenset({"paper", "paper-decay", "ppo-short"})
"""Protocols whose fitness is a PPO-trained controller's return (the confirmation's label says "PPO seeds")."""


@dataclass(frozen=True)
class Confirmation:
    """A run's best bodies re-evaluated on fresh seeds (those of its last ``confirm`` request)."""

    protocol: str
    top: int
    """Distinct bodies asked for."""
    seeds: tuple[int, ...]
    """The fresh seeds asked for, shape (S,)."""
    bodies: tuple[BodyConfirmation, ...]
    """Each confirmed body, rank order (rank 1 = the run's reported best)."""

    @property
    def best(self) -> BodyConfirmation | None:
        """The reported best body's confirmation (None when its confirm evaluations all failed or are missing)."""
        return next((b for b in self.bodies if b.rank == 1), None)

    @property
    def best_confirmed(self) -> BodyConfirmation | None:
        """The confirmed body with the highest mean over its fresh seeds (ties: the better stored rank)."""
        return max(self.bodies, key=lambda b: (b.mean, -b.rank)) if self.bodies else None

    @property
    def complete(self) -> bool:
        """Every asked body has every asked seed."""
        return len(self.bodies) >= 1 and all(len(b.fitness) == len(self.seeds) for b in self.bodies)

    def label(self) -> str:
        """e.g. ``confirmed, mean over 2 fresh PPO seeds``."""
        return confirm_label(self.protocol, len(self.seeds))

    def line(self) -> str:
        """The human-readable confirmation, e.g. ``confirmed fitness of the best body (mean over 2 fresh PPO
        seeds): 3.1 (range 2.9 .. 3.3); best confirmed body 1a2b… (rank 3 of top 5): 3.4 (range 3.3 .. 3.5)``."""
        what = self.label().removeprefix("confirmed, ")
        b = self.best
        head = (f"confirmed fitness of the best body ({what}): " +
                (f"{b.mean:.4f} (range {b.low:.4f} .. {b.high:.4f}, {len(b.fitness)} seeds)" if b is not None
                 else "not confirmed (its confirm evaluations failed or are missing)"))
        c = self.best_confirmed
        if c is not None:
            head += (f"; best confirmed body {c.body_hash} (rank {c.rank} of top {self.top} by stored fitness, "
                     f"stored {c.search_fitness:.4f}): {c.mean:.4f} (range {c.low:.4f} .. {c.high:.4f})")
        if not self.complete:
            head += " [incomplete: run `autorobotist confirm` again]"
        return head

    def to_dict(self) -> dict[str, Any]:
        b, c = self.best, self.best_confirmed
        return {"label": self.label(), "protocol": self.protocol, "top": self.top, "seeds": list(self.seeds),
                "complete": self.complete, "best": b.to_dict() if b else None,
                "best_confirmed": c.to_dict() if c else None, "bodies": [x.to_dict() for x in self.bodies]}


def confirmation_of(store: RunStore) -> Confirmation | None:
    """The run's :class:`Confirmation` (None when it was never confirmed)."""
    asked = settings(store)
    if asked is None:
        return None
    seeds = [int(s) for s in asked.get("seeds") or []]
    return Confirmation(str(store.config.get("protocol")), int(asked.get("top") or 0), tuple(seeds),
                        tuple(by_body(confirmations(store), seeds)))


NOT_CONFIRMED = "not confirmed"
"""What every output prints for a run without confirmations."""


def confirm_label(protocol: str, seeds: int) -> str:
    """``confirmed, mean over S fresh PPO seeds`` (no "PPO" for a protocol without PPO)."""
    return f"confirmed, mean over {seeds} fresh {'PPO ' if protocol in PPO_PROTOCOLS else ''}seeds"


@dataclass(frozen=True)
class RunSummary:
    """The facts of one run (see the module docstring)."""

    run: str
    status: str
    """Store status; a "running" run no process holds reads "interrupted"."""
    stop_reason: str | None
    task: str
    size: int
    method: str
    protocol: str
    protocol_params: Mapping[str, Any]
    seed: int
    options: Mapping[str, Any]
    llm_label: str | None
    """What answered the LLM calls, as the run recorded it (meta ``llm_label``)."""
    budget: int | None
    fitness: tuple[float | None, ...]
    """Per-evaluation fitness in evaluation order (None = failed), shape (E,)."""
    generations: int
    best: EvalRecord | None
    """The best successful evaluation (ties: the earliest): the paper's maximal fitness is its fitness."""
    wall_s: float
    """Summed wall seconds of the evaluations."""
    fallback: FallbackShare | None
    """GA-fallback share and upkeep failures (agent runs only)."""
    tokens: TokenUsage | None
    """LLM token usage (agent runs only)."""
    prompt_templates: dict[str, Any] | None
    prompts_shortened: dict[str, Any] | None
    confirmed: Confirmation | None
    """Fitness of the best bodies on fresh seeds (None: never confirmed)."""
    rung_screen: Mapping[str, int] | None = None
    """The run's rung screen ``{"steps": R, "keep": k}`` (None: not screened)."""
    rung_values: int = 0
    """How many of the run's fitness values are rung values (pruned bodies of a screened run)."""

    def rung_line(self) -> str | None:
        """``show``'s line about the rung screen (None: not screened)."""
        if self.rung_screen is None:
            return None
        from autorobotist.run.rung import screen_line

        return screen_line(self.rung_screen, self.rung_values, self.evaluations)

    @property
    def evaluations(self) -> int:
        return len(self.fitness)

    @property
    def failed(self) -> int:
        return sum(f is None for f in self.fitness)

    @property
    def best_fitness(self) -> float | None:
        return self.best.fitness if self.best is not None else None

    @property
    def profile(self) -> str | None:
        """The agent profile in words (agent runs only)."""
        if self.method not in AGENT_METHODS:
            return None
        from autorobotist.search.profiles import profile_text

        return profile_text(dict(self.options))

    def confirmed_line(self) -> str:
        """The confirmation in one line, or ``max fitness not confirmed (…)``."""
        if self.confirmed is None:
            return f"max fitness {NOT_CONFIRMED} (`autorobotist confirm {self.run}` re-evaluates its best bodies)"
        return self.confirmed.line()

    def with_flag(self, flag_share: float) -> RunSummary:
        """The same summary with the fallback flag threshold ``flag_share``."""
        if self.fallback is None:
            return self
        return dataclasses.replace(self, fallback=dataclasses.replace(self.fallback, flag_share=flag_share))

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``show --json``."""
        best = self.best
        return {
            "run": self.run, "status": self.status, "stop_reason": self.stop_reason,
            "task": self.task, "size": self.size, "method": self.method,
            "protocol": self.protocol, "seed": self.seed, "llm": self.options.get("llm"),
            "profile": self.profile,
            "evaluations": self.evaluations, "budget": self.budget, "failed": self.failed,
            "generations": self.generations,
            "best_fitness": best.fitness if best else None,
            "best_eval_index": best.eval_index if best else None,
            "best_body": best.body if best else None,
            "wall_s": self.wall_s,
            "ga_fallback": self.fallback.to_dict() if self.fallback is not None else None,
            "prompt_templates": self.prompt_templates,
            "llm_tokens": self.tokens.to_dict() if self.tokens is not None else None,
            "prompts_shortened": self.prompts_shortened or None,
            "confirmed": self.confirmed.to_dict() if self.confirmed is not None else None,
            "rung_screen": ({**self.rung_screen, "rung_values": self.rung_values}
                            if self.rung_screen is not None else None),
        }


def summarise_store(store: RunStore, flag_share: float | None = None, *, evals: Sequence[EvalRecord] | None = None,
                    llm_records: Sequence[Mapping[str, Any]] | None = None,
                    audit: Sequence[Mapping[str, Any]] | None = None) -> RunSummary:
    """The summary of the run in the open ``store``; ``evals`` / ``llm_records`` / ``audit`` (the library's)
    when the caller has read them already."""
    cfg = store.config
    recs = list(store.evaluations() if evals is None else evals)
    method = str(cfg.get("method"))
    agent = method in AGENT_METHODS
    llm = list(store.llm_records() if llm_records is None else llm_records) if agent else []
    fb = None
    if agent:
        fb = fallback_share(recs, llm, library_audit(store.path) if audit is None else audit,
                            FLAG_SHARE if flag_share is None else flag_share)
    prompts = store.meta("prompt_templates")
    last = store.last_generation()
    shortened = ((last or {}).get("searcher_state") or {}).get("prompts_shortened") if last else None
    return RunSummary(
        run=str(store.path), status=store.display_status, stop_reason=store.meta("stop_reason"),
        task=str(cfg.get("task")), size=int(cfg.get("size") or 0), method=method,
        protocol=str(cfg.get("protocol")), protocol_params=dict(cfg.get("protocol_params") or {}),
        seed=int(cfg.get("seed") or 0), options=dict(cfg.get("options") or {}), llm_label=store.meta("llm_label"),
        budget=cfg.get("budget"), fitness=tuple(r.fitness for r in recs), generations=store.n_generations(),
        best=best_record(recs), wall_s=sum(r.wall_s for r in recs), fallback=fb,
        tokens=token_usage(llm) if agent else None, prompt_templates=json.loads(prompts) if prompts else None,
        prompts_shortened=shortened or None, confirmed=confirmation_of(store),
        rung_screen=cfg.get("rung_screen"),
        rung_values=sum(r.details.get("rung") is True and r.fitness is not None for r in recs))


def read_summary(path: str | Path, flag_share: float | None = None) -> RunSummary:
    """:func:`summarise_store` of the run folder ``path`` (opened read-only)."""
    with RunStore.open(path, readonly=True) as store:
        summary = summarise_store(store, flag_share)
    return dataclasses.replace(summary, run=str(path))


__all__ = ["FLAG_SHARE", "MOSTLY_GA", "NOT_CONFIRMED", "Confirmation", "RunSummary", "check_flag_share",
           "confirm_label", "confirmation_of", "read_summary", "summarise_store"]
