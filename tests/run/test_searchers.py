"""The searcher table, option checking and the frozen run configuration."""

import dataclasses
import json

import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.config import RunConfig, RunContext
from autorobotist.run.runner import start_run
from autorobotist.run.searchers import OPTIONS, SEARCHERS, UnknownOptionError, build_searcher
from autorobotist.search.ga import GeneticAlgorithm


def cfg(method="ga", **options):
    return RunConfig("Walker-v0", 5, method, 20, "debug", make_protocol("debug").params(), 1, 10, options)


def test_every_searcher_lists_its_options():
    assert set(SEARCHERS) == set(OPTIONS) == {"ga", "auto", "upsample"}
    assert isinstance(build_searcher(cfg(mutation_rate=0.2), RunContext()), GeneticAlgorithm)


@pytest.mark.parametrize("method", ["ga", "auto"])
def test_an_unknown_option_is_an_error_naming_the_known_ones(tmp_path, method):
    with pytest.raises(UnknownOptionError, match=r"unknown .* option\(s\) \['mutaton_rate'\]; known: \[.*'"):
        start_run(cfg(method, mutaton_rate=0.2), tmp_path / "r", executor=InlineExecutor(), progress=False)
    assert not (tmp_path / "r").exists(), "nothing is written before the configuration is valid"


def test_the_config_is_frozen_and_start_run_stores_a_resolved_copy(tmp_path):
    c = RunConfig("walker-v0", 5, "auto", 30, "debug", make_protocol("debug").params(), 0, 25, {"llm": "offline"})
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.task = "Walker-v0"  # type: ignore[misc]
    out = start_run(c, tmp_path / "r", executor=InlineExecutor(), progress=False)
    assert out.reason == "finished"
    assert c.task == "walker-v0", "the caller's configuration is left as it was"
    stored = RunConfig.from_dict(json.loads((tmp_path / "r" / "config.json").read_text()))
    assert stored.task == "Walker-v0" and stored.options == {"llm": "offline"}
