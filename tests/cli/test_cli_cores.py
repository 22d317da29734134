"""``--cores-per-eval``: checked at the command line, passed to the executor, same results."""

from __future__ import annotations

import json

import pytest

from autorobotist.cli.main import main

RUN = ["run", "--task", "walker", "--budget", "5", "--pop-size", "5", "--quiet", "--no-cache", "--protocol", "debug"]


@pytest.mark.parametrize("value", ["0", "-2", "300"])
def test_bad_cores_per_eval_exits_2_naming_the_flag(tmp_path, capsys, value):
    assert main([*RUN, "--cores-per-eval", value, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "--cores-per-eval" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_cores_per_eval_leaves_results_unchanged(tmp_path, capsys):
    for name, cores in (("one", "1"), ("two", "2")):
        assert main([*RUN, "--executor", "inline", "--cores-per-eval", cores, "--out", str(tmp_path / name)]) == 0
    capsys.readouterr()
    shows = []
    for name in ("one", "two"):
        assert main(["show", str(tmp_path / name), "--json"]) == 0
        shows.append(json.loads(capsys.readouterr().out))
    assert shows[0]["best_fitness"] == shows[1]["best_fitness"]


def test_experiment_cores_per_eval_overrides_the_config(tmp_path, capsys):
    """``experiment --cores-per-eval N`` is the config's ``cores_per_eval`` for this command: the dry-run
    spreads each PPO evaluation's envs over N cores (a shorter critical path, more core-hours held)."""
    out = tmp_path / "x"
    assert main(["experiment", "paper-table1", "--dry-run", "--out", str(out)]) == 0
    one = capsys.readouterr().out
    assert main(["experiment", "paper-table1", "--dry-run", "--cores-per-eval", "4", "--out", str(out)]) == 0
    four = capsys.readouterr().out
    assert "cores_per_eval 4: each evaluation holds 4 cores" in four and "cores_per_eval 4" not in one

    def path_h(text: str) -> float:
        line = next(x for x in text.splitlines() if x.startswith("critical path ≈"))
        value, unit = line.split("≈ ")[1].split()[:2]
        return float(value) * (24 if unit.startswith("day") else 1)

    assert path_h(four) < path_h(one)
    assert main(["experiment", "paper-table1", "--dry-run", "--cores-per-eval", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--cores-per-eval" in err and len(err.strip().splitlines()) == 1
