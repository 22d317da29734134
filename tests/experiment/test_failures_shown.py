"""Failed evaluations are visible in an experiment's runs.csv and table notes."""

import csv

from autorobotist.experiment import ExperimentSpec, run_experiment


def test_runs_csv_and_table_show_failed_evaluations(tmp_path):
    # ~1 body in 16 fails (hash prefix "a"): few enough for the runs to finish, visible in the summary
    spec = ExperimentSpec.from_dict({
        "name": "f", "protocol": "debug", "params": {"fail": "raise", "fail_prefix": "a"}, "seeds": 1,
        "budgets": 50, "tasks": ["Walker-v0"], "sizes": [5],
        "variants": [{"name": "ga", "method": "ga"}, {"name": "auto", "method": "auto", "options": {"llm": "offline"}}],
        "table": "table1"})
    out = run_experiment(spec, tmp_path / "f", executor="inline", log=None)
    assert out.ok
    rows = list(csv.DictReader((tmp_path / "f" / "runs.csv").read_text().splitlines()))
    assert all(r["failed"].isdigit() for r in rows)
    failed = {r["variant"]: int(r["failed"]) for r in rows}
    assert sum(failed.values()) > 0
    md = (tmp_path / "f" / "table1.md").read_text()
    for variant, n in failed.items():
        if n:
            assert f"{variant} seed 0: {n} of its 50 evaluations failed" in md
