"""README and docs/experiments.md quote the dry-run's own numbers for the paper configs (the dry-run is
their one source): a recalibration of ``experiment/cost.py`` that leaves them stale fails here."""

from __future__ import annotations

from pathlib import Path

import pytest

from autorobotist.experiment import ExperimentSpec, find_config, plan_experiment
from autorobotist.experiment.cost import format_duration
from autorobotist.experiment.plan import estimate

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["paper-table1", "paper-table2"])
def test_readme_and_experiments_doc_quote_the_dry_runs_core_hours_and_critical_paths(name, tmp_path, monkeypatch):
    monkeypatch.setenv("AUTOROBOTIST_SIMULATOR", "patched")  # what the docs quote (the default build)
    quoted = {}
    for cores in (1, 2):
        spec = ExperimentSpec.load(find_config(name))
        spec.cores_per_eval = cores
        est = estimate(spec, plan_experiment(spec, tmp_path / f"{name}-{cores}"))  # LLM 30 s per call
        quoted[cores] = (f"{est.core_s / 3600:,.1f}", format_duration(est.critical_s), f"{est.held_s_todo / 3600:,.1f}")
    readme = " ".join((ROOT / "README.md").read_text().split())
    doc = " ".join((ROOT / "docs" / "experiments.md").read_text().split())
    core_h, path, _ = quoted[1]
    _, path2, held2 = quoted[2]
    for text, where in ((readme, "README.md"), (doc, "docs/experiments.md")):
        for number in (core_h, path, path2, held2):
            assert number in text, f"{where} does not quote {name}'s dry-run figure {number}"
