"""A store modified outside autorobotist is named in one line, never an internal error (issue 21, Lows)."""

from __future__ import annotations

import sqlite3

import pytest

from autorobotist.cli.main import main

GA = ["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--executor", "inline", "--quiet",
      "--no-cache", "--protocol", "debug", "--method", "ga"]


@pytest.mark.parametrize("damage, why", [
    ("UPDATE evaluations SET fitness = 'abc' WHERE eval_index = 3", "fitness that is not a number"),
    ("DELETE FROM meta WHERE key = 'config'", "no readable run configuration"),
    ("UPDATE meta SET value = '[1, 2' WHERE key = 'config'", "no readable run configuration"),
])
@pytest.mark.parametrize("command", ["show", "resume", "report", "export"])
def test_a_damaged_store_is_one_line_exit_2(tmp_path, capsys, damage, why, command) -> None:
    run = tmp_path / "r"
    assert main([*GA, "--out", str(run)]) == 0
    con = sqlite3.connect(run / "run.sqlite")
    con.execute(damage)
    con.execute("UPDATE meta SET value = 'running' WHERE key = 'status'")
    con.commit()
    con.close()
    capsys.readouterr()
    argv = {"show": ["show", str(run)], "resume": ["resume", str(run), "--executor", "inline", "--no-cache"],
            "report": ["report", str(run), "-o", str(tmp_path / "rep")],
            "export": ["export", str(run), "-o", str(tmp_path / "e.csv")]}[command]
    code = main(argv)
    err = capsys.readouterr().err
    if command == "export" and "config" in damage:
        assert code == 0  # export reads only the evaluations
        return
    assert code == 2 and len(err.strip().splitlines()) == 1 and why in err, err


def test_a_binary_experiment_file_is_named(tmp_path, capsys) -> None:
    cfg = tmp_path / "bin.yaml"
    cfg.write_bytes(b"name: x\nseeds: \x00\xff\n")
    assert main(["experiment", str(cfg), "--dry-run"]) == 2
    assert f"{cfg}: not a UTF-8 text file" in capsys.readouterr().err
