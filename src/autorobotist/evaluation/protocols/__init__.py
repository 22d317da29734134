"""Fitness protocols, listed by name in :data:`PROTOCOLS`: ``debug``, ``open-loop``, ``ppo-short``, ``paper``.

The implementations import only the contract (:mod:`.base`); this module lists them.  ``ppo``
imports torch only when a PPO evaluation runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from autorobotist.evaluation.protocols.base import FitnessProtocol, Outcome
from autorobotist.evaluation.protocols.debug import DebugProtocol
from autorobotist.evaluation.protocols.open_loop import OpenLoopProtocol
from autorobotist.evaluation.protocols.ppo import PaperPPOProtocol, ShortPPOProtocol

PROTOCOLS: dict[str, Callable[[dict[str, Any] | None], FitnessProtocol]] = {
    p.name: p.from_params for p in (DebugProtocol, OpenLoopProtocol, ShortPPOProtocol, PaperPPOProtocol)
}
"""Protocol name -> ``from_params(params)``."""


def make_protocol(name: str, params: dict[str, Any] | None = None) -> FitnessProtocol:
    """Build a listed protocol; unknown names raise a ValueError listing the known ones."""
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; known: {sorted(PROTOCOLS)}")
    return PROTOCOLS[name](params)


__all__ = ["PROTOCOLS", "FitnessProtocol", "Outcome", "make_protocol"]
