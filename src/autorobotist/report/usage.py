"""What a run's language-model calls cost in tokens, per operation (from the run store's LLM records).

Each record holds the tokens the server reported for its call (or the backend's estimate where the
server reported none); :func:`token_usage` adds them up per operation of ``docs/llm-operations.md``
and in total, for ``show``, ``compare``, the report and the dry-run's per-run estimate.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass
class OpTokens:
    """Calls of one operation and their tokens (prompt, answer)."""

    calls: int = 0
    tokens_in: int = 0
    tokens_out: int = 0

    @property
    def total(self) -> int:
        return self.tokens_in + self.tokens_out


@dataclass
class TokenUsage:
    """Tokens per operation and in total."""

    per_op: dict[str, OpTokens] = field(default_factory=dict)

    @property
    def calls(self) -> int:
        return sum(o.calls for o in self.per_op.values())

    @property
    def tokens_in(self) -> int:
        return sum(o.tokens_in for o in self.per_op.values())

    @property
    def tokens_out(self) -> int:
        return sum(o.tokens_out for o in self.per_op.values())

    def line(self) -> str:
        """e.g. ``LLM tokens: 41,230 in + 9,812 out over 57 calls (propose 30: 20,114 + 6,020; …)``."""
        if not self.calls:
            return "LLM tokens: no calls"
        ops = "; ".join(f"{op} {o.calls}: {o.tokens_in:,} + {o.tokens_out:,}" for op, o in self.per_op.items())
        return (f"LLM tokens: {self.tokens_in:,} in + {self.tokens_out:,} out over {self.calls} calls "
                f"({ops})")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TokenUsage:
        """The usage :meth:`to_dict` wrote (``show --json`` and the run summary carry it)."""
        return cls({op: OpTokens(int(o["calls"]), int(o["tokens_in"]), int(o["tokens_out"]))
                    for op, o in (d.get("per_operation") or {}).items()})

    def to_dict(self) -> dict[str, Any]:
        return {"calls": self.calls, "tokens_in": self.tokens_in, "tokens_out": self.tokens_out,
                "per_operation": {op: {"calls": o.calls, "tokens_in": o.tokens_in, "tokens_out": o.tokens_out}
                                  for op, o in self.per_op.items()}}


def _int(value: Any) -> int:
    return int(value) if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else 0


def token_usage(llm_records: Iterable[Mapping[str, Any]]) -> TokenUsage:
    """Tokens per operation of a run's LLM records (operations in the order they first appear)."""
    out = TokenUsage()
    for r in llm_records:
        op = out.per_op.setdefault(str(r.get("operation")), OpTokens())
        op.calls += 1
        op.tokens_in += _int(r.get("tokens_in"))
        op.tokens_out += _int(r.get("tokens_out"))
    return out


__all__ = ["OpTokens", "TokenUsage", "token_usage"]
