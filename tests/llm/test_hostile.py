"""Hostile endpoints (issue 11): every answer shape is one failed (or clean) call, never a dead run or a leak.

The loopback server of ``fake_openai`` plays each case of ``HOSTILE_CASES``; first call by call, then
all of them through one whole agent run (debug protocol, tiny budget), after which no file of the run
folder, its library snapshots or its HTML report may hold the canary key.
"""

from __future__ import annotations

import json
import logging
import re
from collections import deque

import pytest
from fake_openai import HOSTILE_CASES, FakeOpenAI

from autorobotist.evaluation import InlineExecutor
from autorobotist.evaluation.protocols import make_protocol
from autorobotist.llm import ERR_MALFORMED, LLMConfigError, LLMRequest, OpenAIBackend
from autorobotist.llm.sanitize import strip_control
from autorobotist.run.runner import RunConfig, RunContext, start_run
from autorobotist.store import RunStore

CANARY = "sk-canary-7f3c9e1d2b4a6f8e0c1d"
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _backend(url: str, **kw) -> OpenAIBackend:
    opts = dict(timeout_s=3.0, call_deadline_s=6.0, max_retries=1, max_response_bytes=1024 * 1024,
                failure_threshold=1000)
    opts.update(kw)
    return OpenAIBackend("test-model", api_key=CANARY, base_url=url, sleep=lambda s: None, seed=0, **opts)


def _escaped(key: str) -> str:
    return "".join(f"\\u{ord(c):04x}" for c in key)


def _leaks(data: bytes) -> bool:
    text = data.decode("utf-8", errors="replace")
    return CANARY in text or _escaped(CANARY) in text.lower() or CANARY.removeprefix("sk-") in text


@pytest.mark.parametrize("case", HOSTILE_CASES, ids=lambda c: c if isinstance(c, str) else f"{c[0]}")
def test_each_hostile_answer_is_one_clean_call(case, caplog):
    caplog.set_level(logging.INFO)
    with FakeOpenAI([case], default="500") as srv:
        be = _backend(srv.base_url)
        resp = be.complete(LLMRequest("propose", "Return JSON.", {}))
    assert resp.ok or resp.error_kind
    for text in (resp.text, resp.error or "", resp.model, resp.backend):
        assert CANARY not in text and CANARY.removeprefix("sk-") not in text
    assert not _CONTROL.search(resp.error or "") and not _CONTROL.search(resp.model)
    assert len(resp.text) <= be.config.max_text_chars
    assert CANARY not in caplog.text and "\x1b" not in caplog.text
    assert be.usage().tokens_total < 10**10  # absurd token counts are not believed


def test_malformed_answers_fail_and_too_large_is_bounded():
    with FakeOpenAI([("raw", (200, "application/json", b"<html>login</html>")),
                     ("json", {"choices": "x"}), ("big", 3 * 1024 * 1024)]) as srv:
        be = _backend(srv.base_url)
        r1, r2, r3 = (be.complete(LLMRequest("propose", "json", {})) for _ in range(3))
    assert r1.error_kind == ERR_MALFORMED and "not JSON" in r1.error
    assert r2.error_kind == ERR_MALFORMED and "'choices' is a str" in r2.error
    assert r3.error_kind == ERR_MALFORMED and "too large" in r3.error
    assert srv.n_requests == 3  # a malformed answer is not retried


def test_hanging_and_trickling_endpoints_stop_at_the_call_deadline(caplog):
    caplog.set_level(logging.WARNING)
    with FakeOpenAI(default="hang", hang_s=20) as srv:
        be = _backend(srv.base_url, timeout_s=0.3, first_token_timeout_s=0.3, call_deadline_s=2.0, max_retries=5,
                      backoff_base_s=0.05, slow_call_s=1.0)
        hang = be.complete(LLMRequest("propose", "json", {}))
    with FakeOpenAI([("drip", 20)]) as srv:
        be = _backend(srv.base_url, timeout_s=3.0, call_deadline_s=2.0, max_retries=5, slow_call_s=1.0)
        drip = be.complete(LLMRequest("propose", "json", {}))
    assert hang.error_kind == "timeout" and hang.attempts >= 2 and hang.latency_s < 4
    assert drip.error and "deadline" in drip.error and drip.latency_s < 4
    assert "retry 1/5" in caplog.text and "slow LLM call" in caplog.text  # visible lines


def test_large_retry_after_respects_the_deadline():
    waits: list[float] = []
    with FakeOpenAI([("429", 3600)], default="ok") as srv:
        be = OpenAIBackend("m", api_key=CANARY, base_url=srv.base_url, sleep=waits.append, call_deadline_s=30)
        r = be.complete(LLMRequest("propose", "json", {}))
    assert r.error and "deadline" in r.error and waits == []  # a 60 s wait would pass the 30 s deadline


@pytest.mark.parametrize("bad", [{"timeout_s": float("nan")}, {"timeout_s": 0}, {"call_deadline_s": -1},
                                 {"max_retries": -1}, {"max_tokens": 0}, {"max_response_bytes": 0}])
def test_bad_backend_settings_are_refused(bad):
    with pytest.raises(LLMConfigError, match=next(iter(bad))):
        OpenAIBackend("m", api_key=CANARY, base_url="http://127.0.0.1:9/v1", **bad)


def test_control_characters_are_stripped():
    assert strip_control("a\x1b]0;title\x07b\x1b[31mc\x1b[0m\u202ed\ne\tf\x00") == "abcd\ne\tf"


def test_every_hostile_shape_through_a_whole_agent_run(tmp_path, monkeypatch):
    """The run finishes its budget, records each failure, and no canary lands anywhere on disk."""
    from autorobotist.cli.main import main

    monkeypatch.setenv("OPENAI_API_KEY", CANARY)
    # a 401 opens the circuit for good (as it should): it comes last
    long_answer = ("long_text", 190_000)  # under max_text_chars: accepted, so its text must not multiply
    script = [c for c in HOSTILE_CASES if c != "401_echo_key"] + [long_answer, "401_echo_key"]
    p = make_protocol("debug")
    # one call at a time (a language model's default is 5 at once), so record i answers script[i]
    cfg = RunConfig("Walker-v0", 5, "auto", 150, "debug", p.params(), 0,
                    options={"llm": "openai:test-model", "llm_concurrency": 1})
    with FakeOpenAI(script, default=("echo_key", "text")) as srv:
        llm = _backend(srv.base_url, max_retries=0)
        out = start_run(cfg, tmp_path / "run", executor=InlineExecutor(), progress=False, ctx=RunContext(llm=llm))
        served = srv.n_requests
    assert srv.script == deque()  # every shape was played, the 401 last
    assert out.reason == "finished" and out.evaluations == 150
    assert served >= len(HOSTILE_CASES)  # every shape was played
    with RunStore.open(tmp_path / "run", readonly=True) as s:
        records = s.llm_records()
    # calls refused by an open circuit are recorded too (issue 17: the agent keeps calling, the circuit
    # half-opens); the calls that reached the server are one record each (no retries here)
    refused = [r for r in records if not r["attempts"]]
    assert all(r["error_kind"] == "unavailable" for r in refused)
    records = [r for r in records if r["attempts"]]
    assert len(records) == served
    kinds = {r["error_kind"] for r in records}
    assert {ERR_MALFORMED, "http_error", "empty_response"} <= kinds
    # calls are sequential, so record i answers script[i]: each failure is recorded as one failed call
    # valid completions (what the agent then makes of them is its business): the key echoes, prose,
    # content "{}" with non-numeric usage, and a body holding 2**63
    valid = [HOSTILE_CASES[i] for i in (0, 1, 2, 5, 6, 20)] + [long_answer]
    assert valid[4][1]["usage"]["prompt_tokens"] == "lots" and valid[5] == "prose"
    ok_calls = [i for i, r in enumerate(records[: len(script)]) if not r["error"]]
    assert ok_calls == [i for i, c in enumerate(script) if c in valid]
    assert main(["report", str(tmp_path / "run"), "-o", str(tmp_path / "report")]) == 0
    files = [f for f in tmp_path.rglob("*") if f.is_file()]
    assert any(f.name == "library.json" for f in files) and any(f.suffix == ".html" for f in files)
    leaked = [str(f) for f in files if _leaks(f.read_bytes())]
    assert leaked == []
    total = sum(f.stat().st_size for f in (tmp_path / "run").rglob("*") if f.is_file())
    assert total < 20 * 1024 * 1024  # the 6 MB answer was refused, not stored
    long_copies = sum(f.read_bytes().count(b"Q" * 1000) for f in files)
    assert 0 < long_copies <= 2 * 190  # the long field is stored once (its record), maybe once in the report
    assert all(not _CONTROL.search(json.dumps(r, ensure_ascii=False).replace("\\n", "")) for r in records)


def test_llm_timeout_retries_and_deadline_from_the_cli(tmp_path, monkeypatch, caplog):
    """A hanging endpoint costs what the flags say, visibly, and the settings are kept with the run."""
    from autorobotist.cli.commands_run import EXIT_NO_MODEL_DESIGNS
    from autorobotist.cli.main import main

    caplog.set_level(logging.WARNING)
    with FakeOpenAI(default="hang", hang_s=20) as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        code = main(["run", "--task", "walker", "--budget", "50", "--method", "auto",
                     "--llm", "openai:test-model", "--llm-timeout", "0.3", "--llm-first-token", "0.3",
                     "--llm-retries", "0", "--llm-deadline", "5", "--protocol", "debug", "--executor", "inline",
                     "--quiet", "--no-cache", "--out", str(tmp_path / "r")])
    assert code == EXIT_NO_MODEL_DESIGNS  # the run finished, but not one design came from the model
    config = json.loads((tmp_path / "r" / "config.json").read_text())
    assert config["options"]["llm_options"] == {"timeout_s": 0.3, "first_token_timeout_s": 0.3, "max_retries": 0,
                                                "call_deadline_s": 5.0}
    with RunStore.open(tmp_path / "r", readonly=True) as s:
        records = s.llm_records()
    sent = [r for r in records if r["attempts"]]  # the others: refused by the open circuit (issue 17)
    assert sent and all("timed out after 0.3s" in r["error"] and r["attempts"] == 1 for r in sent)
    assert all(r["error_kind"] == "unavailable" for r in records if not r["attempts"])
    assert "UNAVAILABLE" in caplog.text  # after 5 quick failures, not 5 x 180 s


def test_a_backend_that_raises_is_one_failed_call():
    from autorobotist.llm.base import ERR_BACKEND, LLMBackend

    class Broken(LLMBackend):
        def _complete(self, req):
            raise OverflowError(f"int too large; key {CANARY}")

    resp = Broken().complete(LLMRequest("propose", "p", {}))
    assert resp.error_kind == ERR_BACKEND and "OverflowError" in resp.error and CANARY not in resp.error
    with pytest.raises(OverflowError):  # an unknown operation is the caller's bug: it raises
        Broken().complete(LLMRequest("summarise", "p", {}))
