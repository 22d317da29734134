"""The backend registry and the OpenAI-compatible backend against a scripted loopback server."""

from __future__ import annotations

import json
import logging
import time

import pytest
from fake_openai import DEFAULT_CONTENT, PROSE_CONTENT, FakeOpenAI, closed_port_url

from autorobotist.llm import (
    BACKENDS,
    ERR_BUDGET,
    ERR_CONNECTION,
    ERR_EMPTY,
    ERR_HTTP,
    ERR_TIMEOUT,
    ERR_UNAVAILABLE,
    OFFLINE_LABEL,
    LLMBudgetExceeded,
    LLMConfigError,
    LLMRequest,
    LLMUnavailable,
    OfflineBackend,
    OpenAIBackend,
    RecordingBackend,
    ReplayBackend,
    default_backend_spec,
    make_backend,
)
from autorobotist.llm.openai_backend import DEFAULT_MAX_TOKENS, DUMMY_API_KEY, parse_retry_after

KEY = "sk-test-SECRET123"


class FakeSleep:
    """Records requested delays instead of sleeping."""

    def __init__(self) -> None:
        self.calls: list[float] = []

    def __call__(self, seconds: float) -> None:
        self.calls.append(seconds)


def backend(server_url: str, sleep: FakeSleep | None = None, **kw) -> OpenAIBackend:
    kw.setdefault("timeout_s", 5.0)
    return OpenAIBackend("test-model", api_key=KEY, base_url=server_url, sleep=sleep or FakeSleep(), seed=0, **kw)


def req(prompt: str = "Return JSON: {}", op: str = "propose") -> LLMRequest:
    return LLMRequest(op, prompt, {})


# ----- registry ------------------------------------------------------------------------------------
def test_registry_and_specs(tmp_path):
    assert set(BACKENDS) >= {"openai", "offline", "replay"}
    assert isinstance(make_backend("offline"), OfflineBackend)
    be = make_backend("openai:my-model", base_url="http://127.0.0.1:9/v1")
    assert isinstance(be, OpenAIBackend) and be.model == "my-model"
    assert make_backend("openai", api_key=KEY).model == "gpt-5.5"
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps({"seq": 0, "operation": "add", "prompt": "p", "text": "{}"}) + "\n")
    assert isinstance(make_backend(f"replay:{path}"), ReplayBackend)
    one = [{"seq": 0, "operation": "add", "prompt": "p", "text": "{}"}]
    assert isinstance(make_backend("replay:runs/x", records=lambda src: one), ReplayBackend)
    with pytest.raises(LLMConfigError, match="holds no LLM records"):  # issue 11: not a silent GA run
        make_backend("replay:runs/x", records=lambda src: [])
    with pytest.raises(LLMConfigError, match="needs a records source"):
        make_backend("replay:", records=lambda src: one)
    with pytest.raises(LLMConfigError, match="unknown LLM backend 'claude:x'"):
        make_backend("claude:x")
    with pytest.raises(LLMConfigError, match="empty"):
        make_backend("  ")
    with pytest.raises(LLMConfigError, match="no LLM records"):
        make_backend(f"replay:{tmp_path / 'missing'}")
    with pytest.raises(LLMConfigError, match="unknown openai backend option"):
        make_backend("openai:m", api_key=KEY, bogus=1)


def test_default_spec():
    assert default_backend_spec({}) == "offline"
    assert default_backend_spec({"OPENAI_API_KEY": "  "}) == "offline"
    assert default_backend_spec({"OPENAI_API_KEY": KEY}) == "openai:gpt-5.5"
    assert default_backend_spec({"OPENAI_BASE_URL": "http://localhost:8000/v1"}) == "openai"
    assert default_backend_spec({"OPENAI_BASE_URL": "http://localhost:8000/v1", "OPENAI_API_KEY": KEY}) == "openai"
    assert default_backend_spec() == "offline"  # the test environment clears both


def test_openai_needs_key_or_base_url():
    with pytest.raises(LLMConfigError, match="OPENAI_API_KEY"):
        OpenAIBackend("m", env={})


def test_labels():
    assert OfflineBackend().label == OFFLINE_LABEL == "offline heuristic — no language model"
    assert OfflineBackend().is_language_model is False
    be = OpenAIBackend("m", base_url="http://user:pw@127.0.0.1:9/v1", env={})
    assert be.is_language_model and be.label == "m via http://127.0.0.1:9/v1"
    assert "pw" not in repr(be) and "pw" not in be.label


def test_parse_retry_after():
    assert parse_retry_after({"Retry-After": "3"}) == 3.0
    assert parse_retry_after({"retry-after-ms": "250"}) == 0.25
    assert parse_retry_after({"Retry-After": "Thu, 01 Jan 1970 00:00:10 GMT"}, now=4.0) == pytest.approx(6.0)
    assert parse_retry_after({"Retry-After": "soon"}) is None
    assert parse_retry_after({}) is None


# ----- success paths -------------------------------------------------------------------------------
def test_success_sends_json_mode_and_counts_usage():
    with FakeOpenAI([("ok", '{"designs": [1]}')]) as srv:
        be = backend(srv.base_url)
        resp = be.complete(LLMRequest("propose", "Return JSON please", {}, {"max_tokens": 50}, request_id="r1"))
        assert resp.ok and resp.text == '{"designs": [1]}'
        assert (resp.tokens_in, resp.tokens_out, resp.attempts, resp.request_id) == (11, 7, 1, "r1")
        assert resp.model == "test-model" and resp.backend == be.label
        body = srv.requests[0]["body"]
        assert body["response_format"] == {"type": "json_object"}
        assert body["temperature"] == 1.0 and body["max_tokens"] == 50 and body["model"] == "test-model"
        assert body["messages"][-1] == {"role": "user", "content": "Return JSON please"}
        assert srv.requests[0]["headers"]["authorization"] == f"Bearer {KEY}"
        u = be.usage()
        assert (u.calls, u.errors, u.requests_sent, u.tokens_total) == (1, 0, 1, 18)


def test_params_override_model_and_temperature():
    with FakeOpenAI() as srv:
        be = backend(srv.base_url)
        be.complete(LLMRequest("add", "json", {}, {"model": "other", "temperature": 0.2}))
        body = srv.requests[0]["body"]
        assert body["model"] == "other" and body["temperature"] == 0.2
        assert body["max_tokens"] == DEFAULT_MAX_TOKENS  # capped by default (issue 11)


def test_base_url_without_key_uses_dummy_key():
    with FakeOpenAI() as srv:
        be = OpenAIBackend("m", env={"OPENAI_BASE_URL": srv.base_url}, sleep=FakeSleep())
        assert be.complete(req()).ok
        assert srv.requests[0]["headers"]["authorization"] == f"Bearer {DUMMY_API_KEY}"


def test_prose_wrapped_json_passes_through_unchanged():
    with FakeOpenAI(["prose"]) as srv:
        resp = backend(srv.base_url).complete(req())
        assert resp.ok and resp.text == PROSE_CONTENT


def test_empty_content_is_an_error():
    with FakeOpenAI(["empty"]) as srv:
        resp = backend(srv.base_url).complete(req())
        assert not resp.ok and resp.error_kind == ERR_EMPTY and "empty response" in resp.error


# ----- retries -------------------------------------------------------------------------------------
def test_429_honours_retry_after():
    sleep = FakeSleep()
    with FakeOpenAI([("429", 3), "ok"]) as srv:
        resp = backend(srv.base_url, sleep).complete(req())
        assert resp.ok and resp.attempts == 2 and srv.n_requests == 2
        assert sleep.calls == [3.0]


def test_500_exponential_backoff_with_jitter():
    sleep = FakeSleep()
    with FakeOpenAI(["500", "500", "500", "ok"]) as srv:
        resp = backend(srv.base_url, sleep, backoff_base_s=0.5, jitter=0.25).complete(req())
        assert resp.ok and resp.attempts == 4
    assert len(sleep.calls) == 3
    for i, d in enumerate(sleep.calls):
        assert 0.5 * 2**i <= d <= 0.5 * 2**i * 1.25


def test_retries_give_up_and_report():
    sleep = FakeSleep()
    with FakeOpenAI(default="500") as srv:
        resp = backend(srv.base_url, sleep, max_retries=2).complete(req())
        assert not resp.ok and resp.error_kind == ERR_HTTP and "HTTP 500" in resp.error
        assert "after 2 retries" in resp.error and srv.n_requests == 3 and resp.attempts == 3


def test_timeout_is_retried_then_reported():
    with FakeOpenAI(["hang", "hang"], hang_s=3.0) as srv:
        t0 = time.perf_counter()
        resp = backend(srv.base_url, timeout_s=0.3, first_token_timeout_s=0.3, max_retries=1).complete(req())
        elapsed = time.perf_counter() - t0
        assert not resp.ok and resp.error_kind == ERR_TIMEOUT and "timed out" in resp.error
        assert resp.attempts == 2 and elapsed < 2.5


def test_a_queued_answer_waits_for_its_first_token_beyond_the_silence_timeout():
    """A one-slot server answers a queued call late but then streams: the wait is the first-token timeout's."""
    with FakeOpenAI(["hang"], hang_s=1.0) as srv:
        resp = backend(srv.base_url, timeout_s=0.3, first_token_timeout_s=5.0, max_retries=0).complete(req())
        assert resp.ok and resp.attempts == 1


def test_response_format_rejection_falls_back_and_is_remembered():
    with FakeOpenAI(reject_params={"response_format"}) as srv:
        be = backend(srv.base_url)
        r1 = be.complete(req())
        assert r1.ok and r1.attempts == 2 and be.json_mode is False
        assert "response_format" in srv.requests[0]["body"] and "response_format" not in srv.requests[1]["body"]
        r2 = be.complete(req())
        assert r2.ok and r2.attempts == 1 and "response_format" not in srv.requests[2]["body"]


def test_max_tokens_parameter_rejection_switches_name():
    with FakeOpenAI(reject_params={"max_tokens"}) as srv:
        be = backend(srv.base_url, max_tokens=64)
        assert be.complete(req()).ok
        assert srv.requests[-1]["body"]["max_completion_tokens"] == 64 and be.json_mode


def test_non_retryable_client_error_is_not_retried():
    sleep = FakeSleep()
    with FakeOpenAI(["401_echo_key"]) as srv:
        be = backend(srv.base_url, sleep)
        resp = be.complete(req())
        assert resp.error_kind == ERR_HTTP and "401" in resp.error and sleep.calls == [] and srv.n_requests == 1
        assert not be.available  # a rejected key never starts working: circuit opens at once


# ----- budget --------------------------------------------------------------------------------------
def test_token_budget_stops_calling_the_server():
    with FakeOpenAI() as srv:
        be = backend(srv.base_url, max_tokens_total=30)  # 18 tokens per call
        assert be.complete(req()).ok and be.complete(req()).ok
        r3 = be.complete(req())
        assert not r3.ok and r3.error_kind == ERR_BUDGET and "budget exceeded" in r3.error
        assert r3.attempts == 0 and srv.n_requests == 2
        with pytest.raises(LLMBudgetExceeded):
            r3.raise_for_error()
        assert be.available  # budget is not an outage


def test_cost_budget():
    with FakeOpenAI() as srv:
        be = backend(srv.base_url, max_cost_usd=0.02, price_in_per_1k=1.0, price_out_per_1k=1.0)
        r1 = be.complete(req())
        assert r1.cost_usd == pytest.approx(0.018)
        assert be.complete(req()).ok  # 0.018 < 0.02 before the call
        r3 = be.complete(req())
        assert r3.error_kind == ERR_BUDGET and "max_cost_usd" in r3.error and srv.n_requests == 2
        assert be.usage().cost_usd == pytest.approx(0.036)


# ----- circuit -------------------------------------------------------------------------------------
def test_circuit_opens_when_endpoint_is_down_for_the_whole_run(caplog):
    sleep = FakeSleep()
    be = OpenAIBackend(
        "m",
        api_key=KEY,
        base_url=closed_port_url(),
        sleep=sleep,
        max_retries=1,
        failure_threshold=3,
        timeout_s=2,
    )
    with caplog.at_level(logging.INFO, logger="autorobotist.llm"):
        errors = [be.complete(req()) for _ in range(3)]
    assert all(r.error_kind == ERR_CONNECTION for r in errors)
    assert not be.available and "3 consecutive failed calls" in be.unavailable_reason
    assert any("UNAVAILABLE" in rec.getMessage() and rec.levelno == logging.WARNING for rec in caplog.records)
    sent = be.usage().requests_sent
    assert sent == 6 and len(sleep.calls) == 3
    r = be.complete(req())
    assert r.error_kind == ERR_UNAVAILABLE and r.attempts == 0 and be.usage().requests_sent == sent
    with pytest.raises(LLMUnavailable):
        r.raise_for_error()
    be.reset_circuit()
    assert be.available


def test_circuit_half_opens_after_a_cool_down_of_refused_calls():
    """Issue 17: after ``cooldown_calls`` refused calls one trial goes to the server; a failed trial re-opens
    the circuit for another cool-down, a working one closes it."""
    with FakeOpenAI(["500", "500", "500", "ok", "ok"]) as srv:
        be = backend(srv.base_url, max_retries=0, failure_threshold=2, cooldown_calls=3)
        assert [be.complete(req()).ok for _ in range(2)] == [False, False] and not be.available
        refused = [be.complete(req()) for _ in range(3)]
        assert all(r.error_kind == ERR_UNAVAILABLE and r.attempts == 0 for r in refused) and srv.n_requests == 2
        trial = be.complete(req())  # the 3rd request: HTTP 500, so the circuit stays open
        assert trial.error_kind == ERR_HTTP and srv.n_requests == 3 and not be.available
        assert all(be.complete(req()).error_kind == ERR_UNAVAILABLE for _ in range(3)) and srv.n_requests == 3
        state = json.loads(json.dumps(be.state_dict()))
        assert be.complete(req()).ok and be.available and srv.n_requests == 4  # the trial works: closed
        assert be.complete(req()).ok and srv.n_requests == 5
        fresh = backend(srv.base_url, max_retries=0, failure_threshold=2, cooldown_calls=3)
        fresh.load_state_dict(state)  # a resumed run continues the cool-down where it was
        assert not fresh.available and fresh.complete(req()).ok and fresh.available


def test_a_rejected_key_keeps_the_circuit_open():
    with FakeOpenAI(["401_echo_key"], default="ok") as srv:
        be = backend(srv.base_url, cooldown_calls=1)
        assert not be.complete(req()).ok and not be.available
        assert all(be.complete(req()).error_kind == ERR_UNAVAILABLE for _ in range(5)) and srv.n_requests == 1


def test_success_resets_failure_count():
    with FakeOpenAI(["500", "ok", "500", "ok", "500"]) as srv:
        be = backend(srv.base_url, max_retries=0, failure_threshold=2)
        results = [be.complete(req()).ok for _ in range(5)]
        assert results == [False, True, False, True, False] and be.available
        assert srv.n_requests == 5


def test_state_dict_round_trip():
    with FakeOpenAI(reject_params={"response_format"}) as srv:
        be = backend(srv.base_url, max_tokens_total=100)
        be.complete(req())
        state = json.loads(json.dumps(be.state_dict()))
        fresh = backend(srv.base_url, max_tokens_total=100)
        fresh.load_state_dict(state)
        assert fresh.usage().tokens_total == 18 and fresh.json_mode is False


# ----- secrets -------------------------------------------------------------------------------------
def test_api_key_never_appears(caplog):
    records: list[dict] = []
    with FakeOpenAI(["401_echo_key"]) as srv, caplog.at_level(logging.DEBUG):
        inner = backend(srv.base_url)
        be = RecordingBackend(inner, records.append, env={"OPENAI_API_KEY": KEY})
        resp = be.complete(LLMRequest("add", "json", {}, {"model": "test-model", "api_key": KEY}))
        assert srv.requests[0]["headers"]["authorization"] == f"Bearer {KEY}"  # the key was really used
    assert not resp.ok and "Incorrect API key" in resp.error
    dumped = [
        resp.error,
        repr(resp),
        repr(inner),
        repr(be),
        inner.label,
        json.dumps(records),
        json.dumps(inner.state_dict()),
        caplog.text,
    ]
    for text in dumped:
        assert KEY not in text and "SECRET123" not in text
    assert "api_key" not in records[0]["params"]
    assert "[REDACTED]" in resp.error


def test_scrub_removes_key_like_strings():
    be = OpenAIBackend("m", api_key=KEY, base_url="http://127.0.0.1:9/v1")
    assert be.scrub(f"x {KEY} y Bearer abcdefghij sk-otherKEY123456") == "x [REDACTED] y [REDACTED] [REDACTED]"


def test_default_content_constant_is_json():
    assert json.loads(DEFAULT_CONTENT) == {"designs": []}
