"""Whole agent runs against a loopback OpenAI-compatible fake that answers after random delays (issue 20).

The fake's answer is a function of the prompt alone (``bench/_fake_llm.py``), so the only thing the
delays can change is the order the answers arrive in.  Runs with ``--llm-concurrency`` 2 and 8 must
be byte-identical (records included, in slot order), a replay of one must reproduce it, and a run
killed mid-generation must resume to the same run.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from autorobotist.cli.main import main
from autorobotist.llm import OpenAIBackend, RecordingBackend
from autorobotist.llm.base import LLMBackend
from autorobotist.search.auto import UNAVAILABLE_FALLBACK, AgentConfig, AutoRobotist
from autorobotist.search.base import Evaluated

_ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(_ROOT / "bench"))
sys.path.insert(0, str(_ROOT / "tests"))
from _fake_llm import SlowDesigner  # noqa: E402

from refactor_baseline import canonical, dump_run, interrupt  # noqa: E402

ARGS = ["--task", "Walker-v0", "--method", "auto", "--llm", "openai:fake-model", "--budget", "75",
        "--pop-size", "25", "--seed", "5", "--protocol", "debug", "--executor", "inline", "--no-cache", "--quiet"]
# what differs between two runs of one configuration: the LLM timeline's bookkeeping of abandoned calls
_TIMELINE = ("llm_abandoned", "llm_marks")


@pytest.fixture
def endpoint(monkeypatch):
    with SlowDesigner(delay_s=(0.0, 0.08), seed=1) as fake:
        monkeypatch.delenv("OPENAI_API_KEY", raising=False)
        monkeypatch.setenv("OPENAI_BASE_URL", fake.base_url)
        monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
        yield fake


def _run(root: Path, name: str, *extra: str) -> dict:
    assert main(["run", *ARGS, *extra, "--out", str(root / name)]) == 0
    return dump_run(root / name, root)


def _same_run(a: dict, b: dict, skip: tuple[str, ...] = ()) -> None:
    for key in sorted(set(a) | set(b)):
        if key not in skip:
            assert canonical(a.get(key)) == canonical(b.get(key)), key


def _propose_calls(dump: dict) -> dict[int, int]:
    """Per generation, the number of propose records."""
    out: dict[int, int] = {}
    for r in dump["llm_records"]:
        if r["record"]["operation"] == "propose":
            out[r["generation"]] = out.get(r["generation"], 0) + 1
    return out


def test_concurrency_changes_nothing_but_the_wall_time(tmp_path, endpoint):
    two = _run(tmp_path, "c2", "--llm-concurrency", "2")
    eight = _run(tmp_path, "c8", "--llm-concurrency", "8")
    assert endpoint.max_in_flight >= 3  # the second run really had several calls in flight
    _same_run(two, eight, skip=("config.json", "meta"))
    assert two["config.json"]["options"]["llm_concurrency"] == 2
    assert _propose_calls(eight) == {1: 5, 2: 5}  # one call per elite parent, recorded in slot order
    seqs = [r["seq"] for r in eight["llm_records"]]
    assert seqs == list(range(1, len(seqs) + 1))


def test_default_concurrency_of_a_language_model_is_the_batched_one(tmp_path, endpoint):
    default = _run(tmp_path, "default")
    four = _run(tmp_path, "c4", "--llm-concurrency", "4")
    _same_run(default, four, skip=("config.json", "meta"))
    assert "llm_concurrency" not in default["config.json"]["options"]


def test_a_replay_of_a_concurrent_run_is_the_same_run(tmp_path, endpoint):
    orig = _run(tmp_path, "orig", "--llm-concurrency", "4")
    n = endpoint.n_requests
    replay = _run(tmp_path, "replay", "--llm", f"replay:{tmp_path / 'orig'}", "--llm-concurrency", "4")
    assert endpoint.n_requests == n  # nothing was asked of the endpoint
    assert orig["evaluations"] == replay["evaluations"]
    assert orig["library.json"] == replay["library.json"]
    assert [r["record"]["text"] for r in orig["llm_records"]] == [r["record"]["text"] for r in replay["llm_records"]]


def test_a_concurrent_run_killed_mid_generation_resumes_to_the_same_run(tmp_path, endpoint):
    whole = _run(tmp_path, "whole", "--llm-concurrency", "4")
    shutil.copytree(tmp_path / "whole", tmp_path / "cut")
    interrupt(tmp_path / "cut", 40)  # generation 1 asked (its batch recorded), half evaluated
    assert main(["resume", str(tmp_path / "cut"), "--executor", "inline", "--no-cache", "--quiet"]) == 0
    resumed = dump_run(tmp_path / "cut", tmp_path)
    _same_run(whole, resumed, skip=_TIMELINE)


def test_bad_llm_concurrency_exits_2_naming_the_flag(tmp_path, capsys):
    assert main(["run", *ARGS, "--llm", "offline", "--llm-concurrency", "0", "--out", str(tmp_path / "x")]) == 2
    assert "--llm-concurrency must be an integer 1..64, got 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def _agent(llm: LLMBackend) -> AutoRobotist:
    return AutoRobotist(AgentConfig(size=5), 75, np.random.default_rng(0), llm, "Walker-v0", warn=lambda m: None)


def _tell_generation_0(agent: AutoRobotist) -> None:
    cands = agent.ask()
    agent.tell([Evaluated(c, float(i), None, i) for i, c in enumerate(cands)])


def test_the_circuit_opening_mid_batch_degrades_the_rest_as_one_call_at_a_time_does(tmp_path, monkeypatch):
    sys.path.insert(0, str(_ROOT / "tests" / "llm"))
    from fake_openai import FakeOpenAI

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    # generation 0: one answer; then every call gets a 401, which opens the circuit at once
    with FakeOpenAI(["ok"], default="401_echo_key") as fake:
        records: list[dict] = []
        inner = OpenAIBackend("fake-model", base_url=fake.base_url, max_retries=0)
        agent = _agent(RecordingBackend(inner, records.append, concurrency=4))
        _tell_generation_0(agent)
        children = agent.ask()
    assert not inner.available and agent.degraded
    # up to four proposes were in flight when the first 401 came back (how many had left depends on thread
    # start-up: on a loaded machine the 401 can come back before the fourth is sent); the fifth never went
    sent = fake.n_requests - 1
    assert 1 <= sent <= 4
    assert [r["operation"] for r in records] == ["propose_init"] + ["propose"] * sent
    fallbacks = [c.meta.get("fallback") for c in children if c.meta.get("path") == "A"]
    # the unsent parents' slots (3 each), as the sequential path marks them
    assert fallbacks.count(UNAVAILABLE_FALLBACK) == 3 * (5 - sent)
    assert agent.llm_calls["propose_init"] == 1 and agent.llm_calls["propose"] >= sent
