"""Recording every call to a sink, and replaying a run from the records."""

from __future__ import annotations

import json

import pytest
from fake_openai import FakeOpenAI

from autorobotist.llm import (
    ERR_HTTP,
    ERR_REPLAY_MISS,
    RECORDS_FILENAME,
    JsonlSink,
    LLMReplayMiss,
    LLMRequest,
    OfflineBackend,
    OpenAIBackend,
    RecordingBackend,
    ReplayBackend,
    load_records,
    make_backend,
    sha256_text,
)
from autorobotist.llm.recording import RECORD_KEYS

KEY = "sk-test-SECRET123"


def _openai(url: str) -> OpenAIBackend:
    return OpenAIBackend("test-model", api_key=KEY, base_url=url, sleep=lambda s: None, max_retries=0)


def _init_req(prompt: str, n: int = 2) -> LLMRequest:
    return LLMRequest(
        "propose_init",
        prompt,
        {"task": "Walker-v0", "task_desc": "walk", "grid_size": 5, "n_designs": n},
        {"temperature": 1.0},
    )


def test_records_have_every_field():
    records: list[dict] = []
    be = RecordingBackend(OfflineBackend(), records.append, start_seq=5)
    r = be.complete(_init_req("p0"))
    be.complete(_init_req("p1"))
    assert [rec["seq"] for rec in records] == [5, 6] and be.next_seq == 7
    rec = records[0]
    assert set(RECORD_KEYS) <= set(rec)
    assert rec["operation"] == "propose_init" and rec["prompt"] == "p0"
    assert rec["prompt_sha256"] == sha256_text("p0") and rec["text"] == r.text
    assert rec["params"] == {"temperature": 1.0} and rec["error"] is None
    assert rec["backend"] == "offline heuristic — no language model" and rec["is_language_model"] is False
    assert rec["tokens_out"] == len(r.text) // 4 and rec["latency_s"] >= 0
    json.dumps(records)  # JSON-able
    assert be.label == OfflineBackend().label and be.available and be.usage().calls == 2


def test_record_then_replay_returns_identical_texts_in_order(tmp_path):
    contents = [f'{{"designs": [{i}]}}' for i in range(4)]
    path = tmp_path / "run" / RECORDS_FILENAME
    with FakeOpenAI([("ok", c) for c in contents]) as srv:
        be = RecordingBackend(_openai(srv.base_url), JsonlSink(path))
        # the same prompt twice, then two different ones
        prompts = [("propose", "same"), ("propose", "same"), ("add", "same"), ("propose", "other")]
        live = [be.complete(LLMRequest(op, p)).text for op, p in prompts]
    assert live == contents
    for replay in (
        make_backend(f"replay:{path.parent}"),
        make_backend(f"replay:{path}"),
        ReplayBackend(load_records(path)),
    ):
        assert replay.is_language_model and "test-model" in replay.label
        again = [replay.complete(LLMRequest(op, p)).text for op, p in prompts]
        assert again == contents
        assert replay.remaining == 0


def test_replay_order_is_per_key_not_global():
    recs = [
        {"seq": 0, "operation": "add", "prompt": "a", "text": "A1"},
        {"seq": 1, "operation": "merge", "prompt": "m", "text": "M1"},
        {"seq": 2, "operation": "add", "prompt": "a", "text": "A2"},
    ]
    rb = ReplayBackend(list(reversed(recs)))  # order restored from seq
    assert rb.complete(LLMRequest("merge", "m")).text == "M1"
    assert [rb.complete(LLMRequest("add", "a")).text for _ in range(2)] == ["A1", "A2"]


def test_replay_miss_message_and_strict_mode():
    recs = [{"seq": 0, "operation": "add", "prompt": "a", "text": "A1"}]
    rb = ReplayBackend(recs)
    resp = rb.complete(LLMRequest("merge", "a"))
    sha = sha256_text("a")
    assert not resp.ok and resp.error_kind == ERR_REPLAY_MISS
    assert resp.error.startswith(f"no recorded response for operation merge (prompt sha256 {sha[:16]}")
    rb.complete(LLMRequest("add", "a"))
    assert "no recorded response for operation add" in rb.complete(LLMRequest("add", "a")).error
    with pytest.raises(LLMReplayMiss, match="operation add"):
        ReplayBackend(recs, strict=True).complete(LLMRequest("add", "zzz"))


def test_recorded_errors_are_replayed(tmp_path):
    records: list[dict] = []
    with FakeOpenAI(["500"]) as srv:
        RecordingBackend(_openai(srv.base_url), records.append).complete(LLMRequest("add", "x"))
    assert records[0]["error_kind"] == ERR_HTTP and records[0]["attempts"] == 1
    resp = ReplayBackend(records).complete(LLMRequest("add", "x"))
    assert resp.error == records[0]["error"] and resp.error_kind == ERR_HTTP and resp.attempts == 0


def test_offline_records_replay_as_heuristic(tmp_path):
    records: list[dict] = []
    RecordingBackend(OfflineBackend(), records.append).complete(_init_req("p"))
    rb = ReplayBackend(records)
    assert rb.is_language_model is False and "offline heuristic" in rb.label
    assert rb.complete(_init_req("p")).text == records[0]["text"]


def test_replay_resume_skips_consumed_records():
    recs = [{"seq": i, "operation": "add", "prompt": "a", "text": f"A{i}"} for i in range(3)]
    rb = ReplayBackend(recs)
    rb.complete(LLMRequest("add", "a"))
    state = json.loads(json.dumps(rb.state_dict()))
    resumed = ReplayBackend(recs)
    resumed.load_state_dict(state)
    assert resumed.complete(LLMRequest("add", "a")).text == "A1" and resumed.remaining == 1


def test_bad_records_are_reported(tmp_path):
    p = tmp_path / "bad.jsonl"
    p.write_text('{"seq": 0, "operation": "add", "prompt": "a", "text": "x"}\n\nnot json\n')
    with pytest.raises(ValueError, match=r"bad.jsonl:3: not a JSON record"):
        load_records(p)
    with pytest.raises(ValueError, match="lacks 'operation'"):
        ReplayBackend([{"text": "x"}])


def test_recording_scrubs_key_from_text_fields():
    records: list[dict] = []
    be = RecordingBackend(OfflineBackend(), records.append, env={"OPENAI_API_KEY": KEY})
    be.complete(_init_req(f"prompt mentioning {KEY}"))
    assert KEY not in json.dumps(records)
