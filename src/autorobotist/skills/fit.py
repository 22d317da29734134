"""Fit a prompt into a model's context: shorten its context in a fixed order, never cut its text.

A local model server has a context of a few thousand tokens (8,192 is common); a long run's Attribute
or Diagnose prompt can exceed what such a context leaves for the answer.  :func:`fit_context` takes an
operation's context and its renderer and, while the rendered prompt's estimated tokens
(:func:`autorobotist.llm.base.estimate_tokens`) exceed ``budget``, removes one item at a time, in this
order (the same for every run, so a replay renders the same prompt):

1. **history, oldest first** — the exact-parent history of a Propose prompt;
2. **evidence beyond the top-K** — the last-listed (weakest) items of each evidence list: Add's
   ``high`` and ``low`` observations (down to :data:`KEEP_EVIDENCE` each), Diagnose's ``context_obs``
   (down to :data:`KEEP_EVIDENCE`), the L2 leaves of each Propose slot and the top leaves of each
   Attribute skill (down to one each; the last-listed leaf of the slot or skill that has the most).

What cannot go (the parent body, the designs to attribute, the leaves to diagnose) stays: a prompt that
still does not fit is sent as it is, and the backend refuses it as too long (``prompt_too_long``)
instead of letting a server cut it silently.  :class:`Fit` says what was removed, and the agent counts
it per operation in its state.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from autorobotist.llm.base import estimate_tokens

KEEP_EVIDENCE = 3
"""Evidence items kept in each list (Add's high / low, Diagnose's context observations)."""

#: Per operation: the steps of the shortening order as (what, list key, nested key or None, items kept).
#: A nested key shortens that list inside every item of the outer list.
STEPS: dict[str, tuple[tuple[str, str, str | None, int], ...]] = {
    "propose": (("history", "history", None, 0), ("evidence", "slots", "leaves", 1)),
    "attribute": (("evidence", "skills", "top_positive_leaves", 1),),
    "add": (("evidence", "high", None, KEEP_EVIDENCE), ("evidence", "low", None, KEEP_EVIDENCE)),
    "diagnose": (("evidence", "context_obs", None, KEEP_EVIDENCE),),
}


@dataclass(frozen=True)
class Fit:
    """The outcome of :func:`fit_context`."""

    context: dict[str, Any]
    """The (possibly shortened) context the prompt was rendered from."""
    prompt: str
    prompt_tokens: int
    """Estimated tokens of ``prompt``."""
    removed: dict[str, int]
    """Items removed per step (``history``, ``evidence``); empty when the prompt fitted whole."""
    fits: bool
    """Whether ``prompt_tokens`` is within the budget."""


def answer_reserve(context_tokens: int) -> int:
    """Tokens kept free for the answer in a context of ``context_tokens``: a quarter, at most 4,096."""
    return min(4096, context_tokens // 4)


def prompt_budget(context_tokens: int) -> int:
    """The estimated prompt tokens a context of ``context_tokens`` takes (what the answer leaves)."""
    return context_tokens - answer_reserve(context_tokens)


def _shorten_once(ctx: dict[str, Any], key: str, nested: str | None, keep: int) -> bool:
    """Remove one item (the last of the longest list) for this step; False when nothing is left to remove."""
    items = ctx.get(key)
    if not isinstance(items, list):
        return False
    if nested is None:
        if len(items) <= keep:
            return False
        ctx[key] = items[:-1]
        return True
    best, size = -1, keep
    for i, item in enumerate(items):
        inner = item.get(nested) if isinstance(item, Mapping) else None
        if isinstance(inner, list) and len(inner) > size:
            best, size = i, len(inner)
    if best < 0:
        return False
    items = list(items)
    items[best] = {**items[best], nested: list(items[best][nested])[:-1]}
    ctx[key] = items
    return True


def fit_context(operation: str, context: Mapping[str, Any], render: Callable[[Mapping[str, Any]], str],
                budget: int | None) -> Fit:
    """Render ``context`` with ``render``; while the prompt's estimate exceeds ``budget`` (None: no limit),
    shorten the context by the module's order and render again."""
    ctx = dict(context)
    prompt = render(ctx)
    tokens = estimate_tokens(prompt)
    removed: dict[str, int] = {}
    if budget is None or tokens <= budget:
        return Fit(ctx, prompt, tokens, removed, True)
    for what, key, nested, keep in STEPS.get(operation, ()):
        while tokens > budget and _shorten_once(ctx, key, nested, keep):
            removed[what] = removed.get(what, 0) + 1
            prompt = render(ctx)
            tokens = estimate_tokens(prompt)
        if tokens <= budget:
            break
    return Fit(ctx, prompt, tokens, removed, tokens <= budget)


__all__ = ["KEEP_EVIDENCE", "STEPS", "Fit", "answer_reserve", "fit_context", "prompt_budget"]
