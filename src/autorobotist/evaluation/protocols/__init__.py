"""Fitness protocols, listed by name in :data:`PROTOCOLS`: ``debug``, ``open-loop``, ``ppo-short``, ``paper``,
``paper-decay``.

The implementations import only the contract (:mod:`.base`); this module lists them.  ``ppo``
imports torch only when a PPO evaluation runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from autorobotist.evaluation.protocols.base import FitnessProtocol, Outcome
from autorobotist.evaluation.protocols.debug import DebugProtocol
from autorobotist.evaluation.protocols.open_loop import OpenLoopProtocol
from autorobotist.evaluation.protocols.ppo import PaperDecayPPOProtocol, PaperPPOProtocol, ShortPPOProtocol

_LISTED: tuple[type[FitnessProtocol], ...] = (
    DebugProtocol, OpenLoopProtocol, ShortPPOProtocol, PaperPPOProtocol, PaperDecayPPOProtocol,
)

PROTOCOLS: dict[str, Callable[[dict[str, Any] | None], FitnessProtocol]] = {p.name: p.from_params for p in _LISTED}
"""Protocol name -> ``from_params(params)``."""

MULTI_CORE: frozenset[str] = frozenset(p.name for p in _LISTED if p.multi_core)
"""Protocols whose evaluations use several cores when they may (:attr:`FitnessProtocol.multi_core`)."""


def make_protocol(name: str, params: dict[str, Any] | None = None) -> FitnessProtocol:
    """Build a listed protocol; unknown names raise a ValueError listing the known ones."""
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; known: {sorted(PROTOCOLS)}")
    return PROTOCOLS[name](params)


__all__ = ["MULTI_CORE", "PROTOCOLS", "FitnessProtocol", "Outcome", "make_protocol"]
