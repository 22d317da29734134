"""Replay stays exact after a crash (issue 11): a resumed run's LLM records replay to exactly that run."""

from __future__ import annotations

import numpy as np
import pytest

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm.base import LLMBackend, LLMResponse, make_backend
from autorobotist.search.runner import RunConfig, RunContext, resume_run, start_run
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


def _cfg(llm_spec: str = "openai:moody") -> RunConfig:
    p = make_protocol("debug")
    return RunConfig("Walker-v0", 5, "auto", 100, "debug", p.params(), 3, options={"llm": llm_spec})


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
