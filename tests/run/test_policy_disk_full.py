"""A full disk loses no kept policy and stops a run with one line naming it (``run/observers.py``,
``store/run.py``)."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.run.config import RunConfig
from autorobotist.run.runner import resume_run, start_run
from autorobotist.store import RunStore
from autorobotist.store.run import StoreFullError


class PolicyExecutor(InlineExecutor):
    """The debug protocol's results, each with a policy artifact made from its body (as PPO's carry one)."""

    def run(self, jobs):
        for i, r in super().run(jobs):
            r.artifacts = {"policy": f"policy of {r.job.body.hash}".encode() * 100}
            yield i, r


def _cfg() -> RunConfig:
    p = make_protocol("debug", {})
    return RunConfig("Walker-v0", 5, "ga", 20, "debug", p.params(), 3, pop_size=5)


def _rows(path: Path) -> list[tuple]:
    with RunStore.open(path) as s:
        return [(r.eval_index, r.body_hash, r.fitness, r.error) for r in s.evaluations()]


def _policies(path: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted((path / "policies").iterdir())}


@pytest.mark.parametrize("keep", ["all", "top-3"])
def test_a_policy_write_on_a_full_disk_leaves_its_evaluation_uncommitted_and_resume_writes_it(
        tmp_path, monkeypatch, keep):
    start_run(_cfg(), tmp_path / "calm", executor=PolicyExecutor(), progress=False, keep_policies=keep)
    calm = _policies(tmp_path / "calm")
    assert calm and all(name.endswith(".npz") for name in calm)

    real = Path.write_bytes
    writes = {"n": 0}

    def write_bytes(self: Path, data: bytes) -> int:  # the 4th policy meets a full disk half-way
        if self.suffix == ".tmp" and self.parent.name == "policies":
            writes["n"] += 1
            if writes["n"] == 4:
                real(self, data[: len(data) // 2])
                raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", write_bytes)
    run = tmp_path / "full"
    with pytest.raises(OSError, match="No space left"):
        start_run(_cfg(), run, executor=PolicyExecutor(), progress=False, keep_policies=keep)
    monkeypatch.undo()
    committed = _rows(run)
    assert not list((run / "policies").glob("*.tmp"))  # the partial file went with the failed write
    if keep == "all":  # every committed evaluation has its policy; the one that failed is not committed
        assert {f"{h}.npz" for _, h, _, _ in committed} == set(_policies(run))
        assert len(committed) == 3
    (run / "policies" / "0123abcd.tmp").write_bytes(b"half")  # as a run killed mid-write leaves one
    resume_run(run, executor=PolicyExecutor(), progress=False)
    assert _rows(run) == _rows(tmp_path / "calm")
    assert _policies(run) == calm


def test_a_full_database_is_one_error_naming_the_run_and_resume_continues(tmp_path, monkeypatch, capsys):
    """SQLite's "database or disk is full" (here: a page limit on the run's database connection) is a
    ``StoreFullError``: one line, exit 2, naming the run; after space is freed, ``resume`` finishes the run
    as an undisturbed one."""
    from autorobotist.cli.main import main

    args = ["run", "--task", "walker", "--budget", "20", "--pop-size", "5", "--quiet", "--no-cache",
            "--protocol", "debug", "--executor", "inline", "--seed", "3"]
    assert main([*args, "--out", str(tmp_path / "calm")]) == 0
    real = RunStore.write_evaluation

    def write_evaluation(self: RunStore, rec) -> None:  # from the 8th evaluation on, the file may not grow
        if rec.eval_index == 7:
            pages = self._db.execute("PRAGMA page_count").fetchone()[0]
            self._db.execute(f"PRAGMA max_page_count = {pages}")
        real(self, rec)

    monkeypatch.setattr(RunStore, "write_evaluation", write_evaluation)
    run = tmp_path / "full"
    capsys.readouterr()
    assert main([*args, "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "database or disk is full" in err and str(run) in err
    assert "internal error" not in err and f"resume {run}" in err
    monkeypatch.undo()
    assert main(["resume", str(run), "--quiet", "--no-cache", "--executor", "inline"]) == 0
    assert _rows(run) == _rows(tmp_path / "calm")


def test_a_store_write_that_finds_the_disk_full_raises_store_full_error(tmp_path):
    with RunStore.create(tmp_path / "r", {"x": 1}) as s:
        pages = s._db.execute("PRAGMA page_count").fetchone()[0]
        s._db.execute(f"PRAGMA max_page_count = {pages}")
        with pytest.raises(StoreFullError, match="the disk is full"):
            s.set_meta("big", "x" * 100_000)
        assert s.meta("big") is None and not s._db.in_transaction
