"""Hostile inputs, round two (issue 21), through the command line: one line and exit 2, never a lost run."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from autorobotist.cli.main import main

RUN = ["run", "--task", "walker", "--budget", "50", "--executor", "inline", "--quiet", "--no-cache",
       "--protocol", "debug"]


@pytest.fixture(scope="module")
def auto_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hostile") / "auto"
    assert main([*RUN, "--method", "auto", "--llm", "offline", "--out", str(out)]) == 0
    return out


def _one_line_exit_2(capsys, code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "internal error" not in err and "Traceback" not in err
    for n in needles:
        assert n in err, err
    return err


# ----- body files through `evaluate` ----------------------------------------------------------------
@pytest.mark.parametrize("kind", ["json_bigint", "json_bigfloat", "json_5000_digits", "json_deep", "json_strings",
                                  "text_bigint", "npz_bigfloat", "npz_deep", "npz_strings", "npz_truncated",
                                  "npz_objects"])
def test_evaluate_refuses_hostile_body_files(tmp_path, capsys, kind) -> None:
    fmt, what = kind.split("_", 1)
    path = tmp_path / f"body.{'txt' if fmt == 'text' else fmt}"
    if fmt == "json":
        text = {"bigint": json.dumps({"body": [[10**30] * 5] * 5}),
                "bigfloat": json.dumps({"body": [[1e30] * 5] * 5}),
                "5000_digits": '{"body": [[' + "1" * 5000 + "]]}",
                "deep": "[" * 200_000 + "]" * 200_000,
                "strings": json.dumps({"body": [["3"] * 5] * 5})}[what]
        path.write_text(text)
    elif fmt == "text":
        path.write_text("\n".join([" ".join([str(10**30)] * 5)] * 5))
    elif what == "truncated":
        np.savez(path, np.full((5, 5), 3.0), np.zeros((2, 0)))
        path.write_bytes(path.read_bytes()[:-60])
    else:
        arr = {"bigfloat": np.full((5, 5), 1e30), "deep": np.ones((5, 5, 5)),
               "strings": np.full((5, 5), "3"), "objects": np.array([[10**30] * 5] * 5, dtype=object)}[what]
        np.savez(path, arr, np.zeros((2, 0)))
    code = main(["evaluate", "--task", "walker", "--body", str(path), "--protocol", "debug", "--inline"])
    _one_line_exit_2(capsys, code)


def test_a_store_row_with_a_huge_voxel_is_a_clear_refusal(tmp_path, capsys) -> None:
    out = tmp_path / "ga"
    assert main([*RUN, "--method", "ga", "--out", str(out)]) == 0
    capsys.readouterr()
    con = sqlite3.connect(out / "run.sqlite")
    best = con.execute("SELECT eval_index FROM evaluations ORDER BY fitness DESC LIMIT 1").fetchone()[0]
    con.execute("UPDATE evaluations SET body=? WHERE eval_index=?", (json.dumps([[10**30] * 5] * 5), best))
    con.commit()
    con.close()
    _one_line_exit_2(capsys, main(["show", str(out)]), "small integers")
    _one_line_exit_2(capsys, main(["export", str(out), "--format", "npz", "-o", str(tmp_path / "npz")]))


# ----- commands never write onto a run's files (Medium 1) --------------------------------------------
@pytest.mark.parametrize("argv", [
    ["export", "{run}", "-o", "{run}/run.sqlite"],
    ["export", "{run}", "--format", "jsonl", "-o", "{run}/run.sqlite"],
    ["export", "{run}", "-o", "{run}/config.json"],
    ["export", "{run}", "--format", "npz", "-o", "{run}"],
    ["library", "export", "{run}", "-o", "{run}/run.sqlite"],
    ["library", "export", "{run}", "-o", "{run}/library.json"],
    ["rollout", "{run}", "-o", "{run}/run.sqlite"],
    ["curve", "{run}", "-o", "{run}/run.sqlite"],
    ["export", "{run}", "-o", "{link}/run.sqlite"],
])
def test_no_command_writes_onto_a_run_folder(auto_run, tmp_path, capsys, argv) -> None:
    link = tmp_path / "link"
    link.symlink_to(auto_run)
    before = {p.name: p.read_bytes() for p in auto_run.iterdir() if p.is_file()}
    code = main([a.format(run=auto_run, link=link) for a in argv])
    _one_line_exit_2(capsys, code, "inside the run folder")
    after = {p.name: p.read_bytes() for p in auto_run.iterdir() if p.is_file()}
    assert after == before
    assert main(["show", str(auto_run)]) == 0


def test_exports_folder_of_a_run_and_outside_paths_still_work(auto_run, tmp_path, capsys) -> None:
    (auto_run / "exports").mkdir()
    assert main(["export", str(auto_run), "-o", str(auto_run / "exports" / "all.csv")]) == 0
    assert main(["export", str(auto_run), "-o", str(tmp_path / "all.jsonl"), "--format", "jsonl"]) == 0
    assert main(["library", "export", str(auto_run), "-o", str(tmp_path / "lib.json")]) == 0
    assert (auto_run / "exports" / "all.csv").read_text().startswith("eval_index,")
    shutil.rmtree(auto_run / "exports")
