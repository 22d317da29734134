"""Experiment grids and agent options are bounded and checked before planning (issue 21, Mediums 4 and 5)."""

from __future__ import annotations

import resource
import time

import pytest

from autorobotist.cli.main import main
from autorobotist.experiment import ExperimentError, ExperimentSpec
from autorobotist.run.searchers import OPTION_BOUNDS, check_options

BASE = {"name": "x", "protocol": "debug", "seeds": 1, "budgets": 10, "tasks": ["Walker-v0"], "sizes": [5]}


def _spec(variant: dict, **top) -> ExperimentSpec:
    return ExperimentSpec.from_dict({**BASE, **top, "variants": [variant]})


@pytest.mark.parametrize("seeds, why", [
    (100_000_000, "more runs than an experiment may plan"),
    (10**30, "more runs than an experiment may plan"),
    (list(range(20_000)), "more runs than an experiment may plan"),
    ([99999999999999999999999], r"0\.\.2\^63-1"),
    ([1, 10**5000], r"0\.\.2\^63-1"),
    ([1, "a", 10**5000], "list of non-negative integers"),
])
def test_seed_counts_and_values_are_bounded(seeds, why) -> None:
    with pytest.raises(ExperimentError, match=why) as info:
        _spec({"name": "ga", "method": "ga"}, seeds=seeds)
    assert len(str(info.value)) < 400


def test_the_whole_grid_is_bounded() -> None:
    variants = [{"name": f"v{i}", "method": "ga"} for i in range(10)]
    with pytest.raises(ExperimentError, match="the grid has 140,000 runs"):
        ExperimentSpec.from_dict({**BASE, "seeds": 1000, "tasks": "all", "sizes": [5, 10], "variants": variants})


def test_a_huge_seed_count_is_refused_at_once_by_the_dry_run(tmp_path, capsys) -> None:
    cfg = tmp_path / "seeds.yaml"
    cfg.write_text("name: s\nprotocol: debug\nseeds: 100000000\nbudgets: 10\ntasks: [Walker]\n"
                   "variants: [{name: ga, method: ga}]\n")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.monotonic()
    code = main(["experiment", str(cfg), "--out", str(tmp_path / "e"), "--dry-run"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "at most 10,000 runs" in err
    assert time.monotonic() - start < 5 and resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss < 200_000


@pytest.mark.parametrize("method, key, value", [
    ("auto", "temperature", "hot"), ("auto", "temperature", float("nan")), ("auto", "temperature", 5.0),
    ("auto", "mutation_rate", -1), ("auto", "mutation_rate", 5.0), ("auto", "mutation_rate", 0),
    ("auto", "mutation_range", [10, 1]), ("auto", "mutation_range", [1, 1000]), ("auto", "mutation_range", "wide"),
    ("auto", "delta_max", float("nan")), ("auto", "delta_max", 0), ("auto", "history_limit", -5),
    ("auto", "elite_k", 1000), ("auto", "add_contrast", -1), ("auto", "diagnose_limit", 0),
    ("auto", "no_merge", "yes"), ("auto", "path_a", 26), ("auto", "reattribution_threshold", 2.5),
    ("auto", "elite_inject", 10**30), ("auto", "model", 5),
    ("ga", "mutation_rate", 1.5), ("ga", "max_survival", -0.1), ("ga", "max_attempts", 0), ("ga", "stall_limit", True),
])
def test_bad_agent_and_ga_options_are_refused_naming_the_option(method, key, value) -> None:
    llm = {"llm": "offline"} if method == "auto" else {}
    variant = {"name": "v", "method": method, "options": {key: value, **llm}}
    with pytest.raises(ExperimentError, match=rf"variant 'v': {method} option {key} ") as info:
        _spec(variant)
    assert len(str(info.value)) < 300


def test_good_options_pass_and_every_bound_names_a_real_option() -> None:
    spec = _spec({"name": "v", "method": "auto", "options": {
        "llm": "offline", "temperature": 0.7, "mutation_rate": 0.2, "mutation_range": [1, 4], "delta_max": 1.5,
        "history_limit": 0, "elite_k": 5, "add_contrast": 6, "diagnose_limit": 3, "no_merge": True, "model": None}})
    assert spec.variant("v").options["temperature"] == 0.7
    from autorobotist.search.auto import AgentConfig
    from autorobotist.search.ga import GAConfig

    fields = {"ga": GAConfig.__dataclass_fields__, "auto": AgentConfig.__dataclass_fields__}
    for method, bounds in OPTION_BOUNDS.items():
        assert set(bounds) <= set(fields[method]), method
        defaults = {k: f.default for k, f in fields[method].items() if k in bounds and f.default is not None}
        check_options(method, defaults)  # the defaults are inside their own ranges


def test_run_refuses_the_same_options(tmp_path, capsys) -> None:
    """`run` goes through the same declaration (a bad option exits 2 before the run folder exists)."""
    from autorobotist.run.config import RunConfig, RunContext
    from autorobotist.run.searchers import UnknownOptionError, build_searcher

    cfg = RunConfig("Walker-v0", 5, "auto", 50, "debug", {}, 0, options={"llm": "offline", "temperature": "hot"})
    with pytest.raises(UnknownOptionError, match="temperature must be a finite number"):
        build_searcher(cfg, RunContext())
