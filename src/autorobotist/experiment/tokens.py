"""The dry-run's estimate of the language-model tokens an experiment's agent runs will send and receive.

Per agent run still to do: its generations to go (evaluations / pop_size) × Σ over operations of calls
per generation × (mean prompt + mean answer tokens), from the measured table ``llm_tokens.json`` next
to this module (written by ``bench/bench_llm_tokens.py``: an offline agent run per grid size, tokens
estimated as characters / 3; the offline heuristic's answers are shorter than a model's, so the answer
part is a floor).  A size the table lacks takes the nearest measured one.  Runs whose backend is no
language model (offline, a replay) send nothing and are left out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TABLE = Path(__file__).with_name("llm_tokens.json")


@dataclass(frozen=True)
class TokenEstimate:
    """Tokens to expect over the agent runs still to do."""

    runs: int
    """Agent runs with a language-model backend still to do."""
    calls: float
    prompt_tokens: float
    answer_tokens: float
    """A floor (see the module docstring)."""
    source: str
    """What the per-operation sizes were measured on (commit, task)."""

    def line(self) -> str:
        return (f"LLM tokens to expect: ≈{self.prompt_tokens / 1e6:,.2f} M prompt + ≥{self.answer_tokens / 1e6:,.2f} M "
                f"answer over ≈{self.calls:,.0f} calls of {self.runs} agent run(s) with a language model "
                f"(measured per operation, {self.source}; answers a floor)")


def load_table(path: Path = TABLE) -> dict[str, Any] | None:
    """The measured table, or None when it is missing or unreadable."""
    try:
        table = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return table if isinstance(table, dict) and isinstance(table.get("sizes"), dict) else None


def per_generation(table: dict[str, Any], size: int) -> tuple[float, float, float]:
    """``(calls, prompt tokens, answer tokens)`` of one generation at grid ``size`` (nearest measured size)."""
    sizes = {int(k): v for k, v in table["sizes"].items()}
    near = min(sizes, key=lambda s: (abs(s - size), s))
    ops = sizes[near].get("operations") or {}
    calls = sum(float(o["calls_per_generation"]) for o in ops.values())
    prompt = sum(float(o["calls_per_generation"]) * float(o["prompt_tokens_mean"]) for o in ops.values())
    answer = sum(float(o["calls_per_generation"]) * float(o["answer_tokens_mean"]) for o in ops.values())
    return calls, prompt, answer


def estimate_tokens_todo(runs: list[tuple[int, int, int]], table: dict[str, Any] | None = None
                         ) -> TokenEstimate | None:
    """The estimate for ``runs`` = [(grid size, evaluations to do, pop_size)]; None without a table."""
    table = table if table is not None else load_table()
    if table is None:
        return None
    calls = prompt = answer = 0.0
    for size, todo, pop in runs:
        gens = todo / max(1, pop)
        c, p, a = per_generation(table, size)
        calls, prompt, answer = calls + gens * c, prompt + gens * p, answer + gens * a
    source = f"{table.get('task', '?')}, profile {table.get('profile', 'auto+')}, at {table.get('commit', '?')}"
    return TokenEstimate(len(runs), calls, prompt, answer, source)


__all__ = ["TABLE", "TokenEstimate", "estimate_tokens_todo", "load_table", "per_generation"]
