"""Fitness evaluation: jobs, protocols, executors and the on-disk cache.

The executors are listed in :data:`EXECUTORS` (this module, above their implementations:
``inline`` and ``pool`` in :mod:`.engine`, ``ray`` in :mod:`.ray_executor`, which imports Ray only
when one is constructed).
"""

from __future__ import annotations

from collections.abc import Callable

from autorobotist.evaluation.cache import EvalCache, default_cache_path
from autorobotist.evaluation.engine import (
    Executor,
    InlineExecutor,
    PoolExecutor,
    evaluate,
    evaluate_iter,
)
from autorobotist.evaluation.ray_executor import RayExecutor
from autorobotist.evaluation.types import EvalJob, EvalResult

EXECUTORS: dict[str, Callable[..., Executor]] = {
    "inline": lambda workers=None, timeout_s=None, cores_per_eval=1: InlineExecutor(cores_per_eval),
    "pool": PoolExecutor,
    "ray": RayExecutor,
}
"""Executor name -> constructor ``(workers=, timeout_s=, **options)``."""


def make_executor(name: str, workers: int | None = None, timeout_s: float | None = None,
                  **options: object) -> Executor:
    """Build an executor of :data:`EXECUTORS` by name (``inline``, ``pool``, ``ray``).

    ``ray`` needs the optional Ray dependency.  ``options`` go to executors that take more
    settings (every executor's ``cores_per_eval``; the ray executor's ``address``, ...).
    """
    if name not in EXECUTORS:
        raise ValueError(f"unknown executor {name!r}; known: {sorted(EXECUTORS)}")
    return EXECUTORS[name](workers=workers, timeout_s=timeout_s, **options)


__all__ = [
    "EXECUTORS",
    "EvalCache",
    "EvalJob",
    "EvalResult",
    "Executor",
    "InlineExecutor",
    "PoolExecutor",
    "default_cache_path",
    "evaluate",
    "evaluate_iter",
    "make_executor",
]
