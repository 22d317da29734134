"""Test-wide settings: an isolated evaluation cache, so tests never touch the user's."""

import os

import pytest


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_CACHE", str(tmp_path_factory.mktemp("cache") / "evaluations.sqlite"))
    monkeypatch.setenv("PYTHONHASHSEED", os.environ.get("PYTHONHASHSEED", "0"))
    yield
