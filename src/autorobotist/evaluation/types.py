"""Value objects passed between the search loop and the evaluation engine."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from autorobotist.design.body import Body


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace) used for cache keys and records."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


class InfrastructureError(RuntimeError):
    """The evaluation's own machinery failed, not the body: an env helper process died, hung past its
    deadline or sent a frame out of step.  :func:`~autorobotist.evaluation.worker.run_job` marks its result
    :attr:`EvalResult.infrastructure`; executors run such a job again and never hand the failure out as the
    body's result while attempts are left."""


@dataclass(frozen=True)
class EvalJob:
    """One fitness query: train/optimise a controller for ``body`` on ``task`` at ``size``.

    ``protocol_params`` are the protocol's full parameters (defaults filled in), so that the job
    alone says how the fitness was computed.  ``tag`` is caller bookkeeping (e.g. slot index) and
    is not part of the cache key.
    """

    body: Body
    task: str
    size: int
    protocol: str
    protocol_params: dict[str, Any]
    seed: int = 0
    tag: str = ""
    cores: int = 1
    """Cores the evaluation may use (``cores per evaluation``: PPO steps its training envs on them);
    an execution setting like ``tag``: not part of the cache key, and the fitness does not depend on it."""

    @property
    def key(self) -> str:
        """Content address: sha256 of (body hash, task, size, protocol, params, seed)."""
        payload = canonical_json(
            [self.body.hash, self.task, self.size, self.protocol, self.protocol_params, self.seed]
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:32]


@dataclass
class EvalResult:
    """Outcome of an :class:`EvalJob`.

    Exactly one of ``fitness`` and ``error`` is set.  A failed evaluation never becomes fitness
    0.0: ``fitness`` is None and ``error`` says what happened (exception text, signal, timeout).
    """

    job: EvalJob
    fitness: float | None
    error: str | None = None
    wall_s: float = 0.0
    cached: bool = False
    details: dict[str, Any] = field(default_factory=dict)
    artifacts: dict[str, bytes] = field(default_factory=dict)
    """Binary by-products of the protocol (``"policy"`` for PPO); kept by runs that ask for them."""
    infrastructure: bool = False
    """The failure was the machinery's (:class:`InfrastructureError`), not the body's: the executor runs the
    job again (the pool under its crash policy, Ray as an infrastructure failure)."""

    @property
    def ok(self) -> bool:
        return self.error is None and self.fitness is not None
