"""Test-wide settings: an isolated evaluation cache, so tests never touch the user's."""

import os

import pytest


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_CACHE", str(tmp_path_factory.mktemp("cache") / "evaluations.sqlite"))
    monkeypatch.setenv("PYTHONHASHSEED", os.environ.get("PYTHONHASHSEED", "0"))
    yield


class StopAfter:
    """A loop observer that raises KeyboardInterrupt after ``n`` results: a stop mid-generation."""

    def __init__(self, n: int):
        self.n = n

    def on_batch(self, *args): ...

    def on_generation(self, *args): ...

    def on_finish(self, *args): ...

    def on_result(self, *args):
        self.n -= 1
        if self.n == 0:
            raise KeyboardInterrupt


@pytest.fixture
def stop_after():
    """Factory of :class:`StopAfter` observers."""
    return StopAfter


def make_debug_jobs(n: int, seed: int = 0, **params):
    """``n`` distinct random 5×5 Walker jobs under the instant ``debug`` protocol (``params`` e.g. fail=...)."""
    import numpy as np

    from autorobotist.design import sample_body
    from autorobotist.evaluation import EvalJob
    from autorobotist.evaluation.protocols import make_protocol

    rng = np.random.default_rng(seed)
    proto = make_protocol("debug", params)
    bodies: list = []
    while len(bodies) < n:
        b = sample_body(5, rng)
        if b not in bodies:
            bodies.append(b)
    return [EvalJob(b, "Walker-v0", 5, "debug", proto.params(), seed=0) for b in bodies]


@pytest.fixture
def debug_jobs():
    """Factory of debug-protocol jobs: ``debug_jobs(n, seed=0, **protocol_params)``."""
    return make_debug_jobs
