"""bench/bench_suite_stress.py: the suite N times under load, one row per run, the busy loops stopped by pid."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import bench_suite_stress as stress  # noqa: E402
from _results import read_jsonl  # noqa: E402

TINY = '''
def test_passes():
    assert 1 + 1 == 2

def test_fails():
    assert 1 + 1 == 3

def test_skips():
    import pytest
    pytest.skip("not here")
'''


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_the_busy_loops_run_during_the_block_and_are_gone_after():
    with stress.busy_load(2) as pids:
        assert len(pids) == 2 and all(_alive(p) for p in pids)
    assert not any(_alive(p) for p in pids)


def test_two_runs_give_two_rows_with_counts_and_the_failing_test(tmp_path, capsys):
    (tmp_path / "test_tiny.py").write_text(TINY)
    data, log = tmp_path / "rows.jsonl", tmp_path / "log"
    code = stress.main(["--runs", "2", "--load", "external", "--load-note", "none, a test", "--data", str(data),
                        "--log", str(log), "--", str(tmp_path / "test_tiny.py"), "--rootdir", str(tmp_path)])
    assert code == 1  # a test failed in each run
    rows = read_jsonl(data)
    assert [r["params"]["run"] for r in rows] == [1, 2]
    for row in rows:
        assert row["what"] == stress.WHAT and row["params"]["load"] == "external"
        assert row["params"]["load_note"] == "none, a test" and row["params"]["code"] == stress.code_id()
        assert row["params"]["python"] == ".".join(map(str, sys.version_info[:3]))
        f = row["figures"]
        assert (f["passed"], f["failed"], f["errors"], f["skipped"]) == (1, 1, 0, 1)
        assert f["rc"] == 1 and len(f["failures"]) == 1  # node ids are relative to the checkout pytest runs in
        assert f["failures"][0].endswith("test_tiny.py::test_fails")
        assert f["load_min"] is not None and f["load_min"] <= f["load_mean"]
    assert sorted(p.name for p in log.iterdir()) == ["run-1.log", "run-2.log"]
    out = capsys.readouterr().out
    failing = rows[0]["figures"]["failures"][0]
    assert f"[run 2] FAILED {failing}" in out and "2 of 2 runs failed" in out
    section = stress.report(data)
    assert section.count(f"`{failing}`") == 3  # two table rows and the tally
    assert f"`{failing}` 2" in section


def test_a_passing_run_under_busy_loops_exits_0(tmp_path):
    (tmp_path / "test_ok.py").write_text("def test_ok():\n    pass\n")
    data = tmp_path / "rows.jsonl"
    assert stress.main(["--runs", "1", "--data", str(data), "--log", str(tmp_path / "log"), "--",
                        str(tmp_path / "test_ok.py"), "--rootdir", str(tmp_path)]) == 0
    (row,) = read_jsonl(data)
    assert row["params"]["load"] == "busy" and row["figures"]["passed"] == 1 and row["figures"]["failures"] == []


HANGS = '''
import subprocess, sys, time
from pathlib import Path

def test_hangs_with_a_child():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
    Path(__file__).with_name("child.pid").write_text(str(child.pid))
    time.sleep(300)
'''


def test_stopping_it_mid_run_stops_the_tests_and_what_they_started(tmp_path):
    (tmp_path / "test_hangs.py").write_text(HANGS)
    proc = subprocess.Popen([sys.executable, str(ROOT / "bench" / "run.py"), "suite-stress", "--runs", "1", "--load",
                             "external", "--load-note", "a test", "--data", str(tmp_path / "rows.jsonl"), "--log",
                             str(tmp_path / "log"), "--", str(tmp_path / "test_hangs.py"), "--rootdir", str(tmp_path),
                             "-p", "no:timeout"])
    pid_file = tmp_path / "child.pid"
    deadline = time.monotonic() + 120
    while not pid_file.exists() and time.monotonic() < deadline:  # the test's child has started
        time.sleep(0.1)
    assert pid_file.exists(), "the hanging test never started its child"
    child = int(pid_file.read_text())
    proc.terminate()
    assert proc.wait(60) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 30
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child)
    assert not (tmp_path / "rows.jsonl").exists()  # a run that was stopped is not a row


def _row(python: str, code: str, rc: int) -> dict:
    return {"what": stress.WHAT, "params": {"python": python, "code": code}, "figures": {"rc": rc}}


def test_the_streak_counts_passing_runs_of_the_newest_code_back_from_the_last():
    rows = [_row("3.11.7", "a", 0), _row("3.11.7", "b", 0), _row("3.11.7", "b", 1), _row("3.11.7", "b", 0),
            _row("3.11.7", "b", 0), _row("3.13.1", "a", 0), _row("3.13.1", "a", 0), _row("3.13.1", "b", 0)]
    assert stress.streaks(rows) == {"3.11.7": 2, "3.13.1": 1}


def test_the_code_id_ignores_rows_and_pages_but_not_code(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "rows.jsonl").write_text("{}\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    first = stress.code_id(tmp_path)
    assert len(first) == 12
    (tmp_path / "rows.jsonl").write_text("{}\n{}\n")
    (tmp_path / "page.md").write_text("new\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "rows")
    assert stress.code_id(tmp_path) == first
    (tmp_path / "a.py").write_text("x = 2\n")
    assert stress.code_id(tmp_path) == first + "+dirty"
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "code")
    assert stress.code_id(tmp_path) not in (first, first + "+dirty")


def test_the_summary_line_and_short_summary_are_parsed():
    text = ("..F.s\nFAILED tests/a.py::test_x[1] - assert 0\nERROR tests/b.py::test_y - boom\n"
            "1 failed, 3 passed, 1 skipped, 1 error in 2.00s\n")
    assert stress.parse_output(text) == {"passed": 3, "failed": 1, "errors": 1, "skipped": 1,
                                         "failures": ["tests/a.py::test_x[1]", "tests/b.py::test_y"]}


@pytest.mark.parametrize("argv, message", [(["--runs", "0"], "--runs must be at least 1"),
                                           (["--load-note", "x"], "--load-note names an external load")])
def test_bad_arguments_give_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        stress.main(argv)
    assert stop.value.code == 2 and message in capsys.readouterr().err
