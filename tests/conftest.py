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
