"""One writer per run folder (issue 11): an flock that kill -9 releases, atomic creation, read-only readers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from autorobotist.cli.main import main
from autorobotist.store import RunLocked, RunStore, StoreError, lock_holder


def _make_run(path):
    with RunStore.create(path, {"task": "Walker-v0"}) as s:
        s.set_meta("status", "stopped")


def test_second_writer_is_refused_naming_the_holder(tmp_path):
    _make_run(tmp_path / "r")
    with RunStore.open(tmp_path / "r", writer=True):
        assert lock_holder(tmp_path / "r") == os.getpid()
        with pytest.raises(RunLocked, match=f"being written by process {os.getpid()}"):
            RunStore.open(tmp_path / "r", writer=True)
        with RunStore.open(tmp_path / "r", readonly=True) as reader:  # readers are never refused
            assert reader.status == "stopped"
    assert lock_holder(tmp_path / "r") is None
    with RunStore.open(tmp_path / "r", writer=True):  # released on close
        pass


def test_kill_9_releases_the_lock(tmp_path):
    _make_run(tmp_path / "r")
    code = ("import sys, time; from autorobotist.store import RunStore; "
            "s = RunStore.open(sys.argv[1], writer=True); print('locked', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "r")], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        assert lock_holder(tmp_path / "r") == proc.pid
        with pytest.raises(RunLocked, match=str(proc.pid)):
            RunStore.open(tmp_path / "r", writer=True)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert lock_holder(tmp_path / "r") is None
    with RunStore.open(tmp_path / "r", writer=True):
        pass


def test_simultaneous_creates_exactly_one_wins(tmp_path):
    for attempt in range(5):
        path = tmp_path / f"r{attempt}"
        barrier = threading.Barrier(6)
        results: list[object] = []

        def create(path=path, barrier=barrier, results=results):
            barrier.wait()
            try:
                store = RunStore.create(path, {"task": "Walker-v0"})
            except (FileExistsError, RunLocked, StoreError) as exc:
                results.append(exc)
                return
            results.append("won")
            time.sleep(0.05)
            store.close()

        threads = [threading.Thread(target=create) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert results.count("won") == 1, results


def test_cli_second_run_into_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "r"
    args = [sys.executable, "-m", "autorobotist", "run", "--task", "walker", "--budget", "60", "--protocol",
            "debug", "--param", "delay_s=0.1", "--executor", "inline", "--quiet", "--no-cache", "--out", str(out)]
    first = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while lock_holder(out) != first.pid and time.time() < deadline:
            time.sleep(0.05)
        assert lock_holder(out) == first.pid
        second = subprocess.run([sys.executable, "-m", "autorobotist", "resume", str(out), "--executor", "inline",
                                 "--quiet", "--no-cache"], capture_output=True, text=True, timeout=60)
        assert second.returncode == 2
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f"being written by process {first.pid}" in lines[0]
        again = subprocess.run(args, capture_output=True, text=True, timeout=60)
        assert again.returncode == 2 and "already holds a run" in again.stderr
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    show = subprocess.run([sys.executable, "-m", "autorobotist", "show", str(out)], capture_output=True, text=True)
    assert "status interrupted" in show.stdout  # killed: no process holds the lock any more


def test_run_refuses_a_non_run_folder_and_an_empty_path(tmp_path, capsys):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "config.json").write_text('{"mine": true}')
    common = ["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--protocol", "debug",
              "--executor", "inline", "--quiet", "--no-cache"]
    assert main([*common, "--out", str(user)]) == 2
    assert "not empty and holds no run" in capsys.readouterr().err
    assert (user / "config.json").read_text() == '{"mine": true}' and sorted(os.listdir(user)) == ["config.json"]
    assert main([*common, "--out", ""]) == 2
    assert "path is empty" in capsys.readouterr().err
    assert main([*common, "--out", str(tmp_path / "new")]) == 0  # a new or empty folder is fine


def _snapshot(path):
    """Files of a run folder and their contents (SQLite's own -wal/-shm of a reader aside)."""
    return {p.name: p.read_bytes() for p in path.rglob("*") if p.is_file() and not p.name.endswith(("-wal", "-shm"))}


def test_reading_commands_never_write_the_run_folder(tmp_path, capsys):
    run = tmp_path / "r"
    assert main(["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--protocol", "debug",
                 "--executor", "inline", "--quiet", "--no-cache", "--out", str(run)]) == 0
    before = _snapshot(run)
    assert main(["show", str(run)]) == 0
    assert main(["export", str(run), "--format", "jsonl", "-o", str(tmp_path / "e.jsonl")]) == 0
    assert main(["compare", str(run), str(run)]) == 0
    assert main(["report", str(run), "-o", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    assert _snapshot(run) == before  # nothing written
    with RunStore.open(run, readonly=True) as s, pytest.raises(Exception, match="readonly"):
        s.set_meta("status", "x")


def _make_read_only(paths, on: bool) -> bool:
    """chmod (or, as root, who ignores modes, ``chattr +i``) ``paths``; False when neither works here."""
    if os.geteuid() != 0:
        for p in paths:
            p.chmod(p.stat().st_mode & ~0o222 if on else p.stat().st_mode | 0o200)
        return True
    flag = "+i" if on else "-i"
    done = subprocess.run(["chattr", flag, *map(str, paths)], capture_output=True).returncode == 0
    return done


def test_read_only_folder_can_be_shown_exported_compared_and_reported(tmp_path, capsys):
    run = tmp_path / "r"
    assert main(["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--protocol", "debug",
                 "--executor", "inline", "--quiet", "--no-cache", "--out", str(run)]) == 0
    paths = [*run.rglob("*"), run]
    if not _make_read_only(paths, True):
        pytest.skip("cannot make a folder read-only here")
    try:
        with pytest.raises(OSError):
            (run / "probe").write_text("x")
        assert main(["show", str(run)]) == 0
        assert main(["export", str(run), "--format", "csv", "-o", str(tmp_path / "e.csv")]) == 0
        assert main(["compare", str(run), str(run)]) == 0
        assert main(["report", str(run), "-o", str(tmp_path / "rep")]) == 0
        assert "status finished" in capsys.readouterr().out
    finally:
        _make_read_only(paths, False)
