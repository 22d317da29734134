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
