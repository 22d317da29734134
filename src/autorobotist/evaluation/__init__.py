"""Fitness evaluation: jobs, protocols, executors and the on-disk cache."""

from autorobotist.evaluation.cache import EvalCache, default_cache_path
from autorobotist.evaluation.engine import (
    EXECUTORS,
    Executor,
    InlineExecutor,
    PoolExecutor,
    evaluate,
    evaluate_iter,
    make_executor,
)
from autorobotist.evaluation.types import EvalJob, EvalResult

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
