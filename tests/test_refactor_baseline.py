"""Runs stay byte-identical across the issue-13 redesign (and any later move of code).

A GA run, an offline agent run and a replay of the agent run (``debug`` protocol, tiny budgets, fixed
seeds, through ``autorobotist run``) are re-run and their canonical dumps (every table of
``run.sqlite``, ``config.json``, ``library.json`` and the library snapshots; wall times, timestamps and
LLM request ids removed) compared byte for byte with the files recorded before the first move.  A run
folder written before the move, stopped mid-generation, resumes to the same GA run.
"""

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the suite runs with --import-mode=importlib
from autorobotist.cli.main import main
from refactor_baseline import DATA, canonical, dump_run, run_all


@pytest.fixture(scope="module")
def texts(tmp_path_factory):
    return run_all(tmp_path_factory.mktemp("baseline"))


@pytest.mark.parametrize("name", ["ga", "auto", "replay"])
def test_run_is_byte_identical_to_the_recorded_baseline(texts, name):
    expected = (DATA / f"{name}.json").read_text()
    got = texts[name]
    if got != expected:  # name the first differing line, not a 1 MB diff
        for i, (a, b) in enumerate(zip(expected.splitlines(), got.splitlines(), strict=False)):
            if a != b:
                pytest.fail(f"{name}: line {i + 1} differs: recorded {a.strip()!r}, now {b.strip()!r}")
        pytest.fail(f"{name}: the dumps differ in length ({len(expected)} vs {len(got)} bytes)")


def test_replay_reproduces_the_agent_run(texts):
    import json

    auto, replay = json.loads(texts["auto"]), json.loads(texts["replay"])
    assert auto["evaluations"] == replay["evaluations"]
    assert auto["library.json"] == replay["library.json"]
    assert auto["library_snapshots"] == replay["library_snapshots"]


# bookkeeping a folder written before issue 11 cannot hold for its first generations (the marks of
# the LLM-record timeline, one per batch and generation written since)
NEWER_THAN_THE_FOLDER = ("llm_marks",)


def _old_generations(folder: Path) -> set[int]:
    import sqlite3

    db = sqlite3.connect(f"file:{folder / 'run.sqlite'}?mode=ro", uri=True)
    try:
        return {int(g) for (g,) in db.execute("SELECT generation FROM generations")}
    finally:
        db.close()


def test_an_old_run_folder_resumes_to_the_same_run(tmp_path):
    import json

    shutil.copytree(DATA / "ga-interrupted", tmp_path / "ga")
    # the generations the folder already holds keep their statistics as the code of that time computed
    # them: their "mean" was a plain sum() (issue 21 made it math.fsum, exact on every Python); the
    # generations the resume writes must match the baseline in full
    old = _old_generations(tmp_path / "ga")
    assert old and main(["resume", str(tmp_path / "ga"), "--executor", "inline", "--no-cache", "--quiet"]) == 0
    got = dump_run(tmp_path / "ga", tmp_path)
    expected = json.loads((DATA / "ga.json").read_text())
    for key in NEWER_THAN_THE_FOLDER:
        got.pop(key, None)
        expected.pop(key, None)
    for dump in (got, expected):
        for row in dump["generations"]:
            if row["generation"] in old:
                row["stats"].pop("mean")
    assert canonical(got) == canonical(expected)
