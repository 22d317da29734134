"""Replay stays exact after a crash (issue 11): a resumed run's LLM records replay to exactly that run."""

from __future__ import annotations

import numpy as np
import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import LLMBackend, LLMResponse, make_backend
from autorobotist.run.runner import RunConfig, RunContext, resume_run, start_run
from autorobotist.store import RunStore

TELL_OPS = ("attribute", "add", "diagnose", "merge")


class Moody(LLMBackend):
    """A non-deterministic model: the offline heuristic, but each call fails with probability 1/2
    (its own unseeded-looking RNG), so two runs of the same prompts get different answers.
    ``crash_at(op_index, op)`` raises KeyboardInterrupt (a kill) at a chosen call."""

    name = "moody"

    def __init__(self, seed: int, crash=None):
        super().__init__()
        self.inner = make_backend("offline")
        self.rng = np.random.default_rng(seed)
        self.crash = crash
        self.ops: list[str] = []

    def _complete(self, req):
        self.ops.append(req.operation)
        if self.crash is not None and self.crash(self.ops):
            raise KeyboardInterrupt("killed")
        if self.rng.random() < 0.5:
            return LLMResponse("", error="HTTP 503 from the server: busy", error_kind="http_error")
        return self.inner.complete(req)


def _cfg(llm_spec: str = "openai:moody", budget: int = 100) -> RunConfig:
    p = make_protocol("debug")
    return RunConfig("Walker-v0", 5, "auto", budget, "debug", p.params(), 3, options={"llm": llm_spec})


def _evals(path):
    with RunStore.open(path, readonly=True) as s:
        return [(r.eval_index, r.body_hash, r.origin, r.fitness) for r in s.evaluations()]


def _in_tell(ops):  # the second library-update call of generation 1 (the first one is recorded)
    return ops.count("propose") == 5 and len(ops) > 2 and ops[-1] in TELL_OPS and ops[-2] in TELL_OPS


def _in_ask(ops):  # mid-way through generation 2's proposals (its batch is not committed yet)
    return ops.count("propose") == 8


@pytest.mark.parametrize("crash", [_in_tell, _in_ask], ids=["killed-in-tell", "killed-in-ask"])
def test_resumed_run_replays_exactly(tmp_path, crash):
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        start_run(_cfg(), run, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=Moody(1, crash)))
    with RunStore.open(run, readonly=True) as s:
        killed_records = len(s.llm_records())
    # resumed with a model that answers differently (a real LLM at temperature 1 does)
    out = resume_run(run, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=Moody(2)))
    assert out.reason == "finished" and out.evaluations == 100
    with RunStore.open(run, readonly=True) as s:
        records = s.llm_records()
        abandoned = s.n_abandoned_llm_records()
    assert abandoned >= 1 and killed_records >= abandoned  # the killed calls are kept aside, not replayed
    assert [r["seq"] for r in records] == list(range(len(records)))  # no reused sequence numbers
    replay = _cfg(f"replay:{run}")
    start_run(replay, tmp_path / "replayed", executor=InlineExecutor(), progress=False,
              ctx=RunContext(llm=make_backend(f"replay:{run}", records=records)))
    assert _evals(tmp_path / "replayed") == _evals(run)
    with RunStore.open(tmp_path / "replayed", readonly=True) as s:
        again = s.llm_records()
    assert [r["error_kind"] for r in again] == [r["error_kind"] for r in records]  # no replay misses


def test_library_files_follow_the_commit_after_a_crash(tmp_path, monkeypatch):
    """Killed between a generation's commit and its library write: resume and transfer use the commit."""
    from autorobotist.run import observers as auto
    from autorobotist.run.transfer import load_source
    from autorobotist.skills.library import SkillLibrary

    run = tmp_path / "run"
    real_write = auto.LibraryObserver.write

    def write_then_die(self, generation, lib):
        if generation == 2:
            raise KeyboardInterrupt("killed after the commit of generation 2")
        real_write(self, generation, lib)

    monkeypatch.setattr(auto.LibraryObserver, "write", write_then_die)
    cfg = _cfg("offline")
    with pytest.raises(KeyboardInterrupt):
        start_run(cfg, run, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=make_backend("offline")))
    monkeypatch.setattr(auto.LibraryObserver, "write", real_write)
    with RunStore.open(run, readonly=True) as s:
        gen, committed = auto.committed_library(s)
    assert gen == 2 and not (run / "library" / "gen_0002.json").exists()
    stale = SkillLibrary.load(run / "library.json")
    assert stale.to_dict() != committed.to_dict()  # library.json is generation 1's
    # transfer imports the committed library, not the stale file
    monkeypatch.setattr(SkillLibrary, "load", classmethod(lambda cls, p: pytest.fail("read stale library.json")))
    lib, _ = load_source(run, "Walker-v0")
    assert set(lib.skills) == set(committed.skills)
    monkeypatch.undo()
    # resume rewrites the missing snapshot and library.json from the commit before going on
    out = resume_run(run, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=make_backend("offline")))
    assert out.reason == "finished"
    assert SkillLibrary.load(run / "library" / "gen_0002.json").to_dict() == committed.to_dict()


def test_replay_sources_jsonl_empty_and_diverging(tmp_path, capsys, caplog):
    """JSONL replay works; a source without records is refused; a diverging replay says so."""
    import json
    import logging

    from autorobotist.cli.main import main

    common = ["run", "--task", "walker", "--budget", "50", "--method", "auto", "--protocol", "debug",
              "--executor", "inline", "--quiet", "--no-cache"]
    assert main([*common, "--llm", "offline", "--out", str(tmp_path / "src")]) == 0
    with RunStore.open(tmp_path / "src", readonly=True) as s:
        records = s.llm_records()
    jsonl = tmp_path / "records.jsonl"
    jsonl.write_text("".join(json.dumps(r) + "\n" for r in records))
    assert main([*common, "--llm", f"replay:{jsonl}", "--out", str(tmp_path / "from_jsonl")]) == 0
    assert [e[1:] for e in _evals(tmp_path / "from_jsonl")] == [e[1:] for e in _evals(tmp_path / "src")]
    ga = ["run", "--task", "walker", "--budget", "10", "--pop-size", "5", "--protocol", "debug",
          "--executor", "inline", "--quiet", "--no-cache"]
    assert main([*ga, "--out", str(tmp_path / "ga")]) == 0
    capsys.readouterr()
    for source in (tmp_path / "ga", ""):
        assert main([*common, "--llm", f"replay:{source}", "--out", str(tmp_path / "x")]) == 2
        assert "holds no LLM records" in capsys.readouterr().err or not source
    caplog.set_level(logging.WARNING)
    assert main([*common, "--seed", "5", "--llm", f"replay:{tmp_path / 'src'}", "--out", str(tmp_path / "d")]) == 0
    assert "no longer the recorded one" in caplog.text


def test_a_wholly_failed_generation_0_can_be_retried(tmp_path):
    """Every evaluation of generation 0 failed for an environmental reason: resume --retry-failed redoes it."""
    from autorobotist.evaluation import EvalResult
    from autorobotist.evaluation.engine import Executor

    class BrokenInstall(Executor):
        name = "broken"

        def run(self, jobs):
            for i, job in enumerate(jobs):
                yield i, EvalResult(job, None, "worker died: ImportError: libGL.so.1", 0.0)

    run = tmp_path / "run"
    cfg = _cfg("offline", budget=50)
    out = start_run(cfg, run, executor=BrokenInstall(), progress=False, ctx=RunContext(llm=make_backend("offline")))
    # 25 of 25 failed: past the failure share, the run stops and says why (it used to say "exhausted")
    assert out.reason.startswith("stopped: 25 of the 25 evaluations") and "libGL" in out.reason
    assert out.best_fitness is None and out.evaluations == 25
    again = resume_run(run, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=make_backend("offline")))
    assert again.reason.startswith("exhausted")  # a plain resume cannot get past it
    fixed = resume_run(run, executor=InlineExecutor(), progress=False, ctx=RunContext(llm=make_backend("offline")),
                       retry_failed=True)
    assert fixed.reason == "finished" and fixed.evaluations == 50 and fixed.best_fitness is not None
    ref = start_run(cfg, tmp_path / "ref", executor=InlineExecutor(), progress=False,
                    ctx=RunContext(llm=make_backend("offline")))
    assert ref.best_fitness == fixed.best_fitness
    assert [e[1:] for e in _evals(run)] == [e[1:] for e in _evals(tmp_path / "ref")]  # as if it never failed
