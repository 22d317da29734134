"""A local model server on the first try: the behaviours of vLLM, llama.cpp and Ollama, emulated.

The fake endpoint (:class:`fake_openai.FakeOpenAI`) serves one model, states an 8,192-token context,
answers vLLM's error bodies (404 for another model, 400 for a prompt that does not fit), decodes one
request at a time and streams; :class:`scripted_model.ScriptedModel` answers the agent's operations.
"""

from __future__ import annotations

import json
import threading
import time

import pytest
from fake_openai import FakeOpenAI, closed_port_url
from scripted_model import ScriptedModel

from autorobotist.cli.commands_run import EXIT_NO_MODEL_DESIGNS
from autorobotist.cli.main import main
from autorobotist.llm.base import ERR_TOO_LONG, LLMRequest
from autorobotist.llm.openai_backend import OpenAIBackend
from autorobotist.llm.preflight import LLMPreflightError, probe
from autorobotist.llm.recording import RecordingBackend
from autorobotist.report.fallback import run_fallback_share
from autorobotist.run.services import forget_probes
from autorobotist.store import RunStore

MODEL = "qwen2.5-7b-instruct"
RUN = ["run", "--task", "walker", "--method", "auto", "--protocol", "debug", "--executor", "inline",
       "--no-cache", "--quiet"]


@pytest.fixture(autouse=True)
def _fresh_probes():
    forget_probes()
    yield
    forget_probes()


def _local(**kw) -> FakeOpenAI:
    """A server as a researcher runs one: one model, an 8k context, vLLM's bodies, one slot, streaming."""
    opts = dict(models=[MODEL], max_model_len=8192, serve_only=MODEL, context=8192, slots=1)
    opts.update(kw)
    return FakeOpenAI(**opts)


def test_only_the_base_url_set_runs_the_served_model_and_its_designs(tmp_path, monkeypatch, capsys):
    """The done-when of a first real use: designs from the local model, GA fallback at most 20 %."""
    model = ScriptedModel(seed=1)
    with _local(respond=model, tokens_per_s=40) as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        code = main([*RUN[:-1], "--budget", "50", "--out", str(tmp_path / "r")])  # not --quiet: the probe's line
        err = capsys.readouterr().err
        bodies = [r["body"] for r in srv.requests]
    assert code == 0, err
    assert f"model '{MODEL}' (the only model it serves); context 8192 tokens (vLLM max_model_len)" in err
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())["options"]
    assert cfg["llm"] == f"openai:{MODEL}" and cfg["llm_context"] == 8192 and cfg["llm_host"].startswith("127.0.0.1:")
    assert srv.length_errors == 0  # every max_tokens fitted its prompt
    assert all(b["model"] == MODEL and b["stream"] is True and b["response_format"] == {"type": "json_object"}
               and b["max_tokens"] <= 8192 for b in bodies)
    fb = run_fallback_share(tmp_path / "r")
    assert fb.share is not None and fb.share <= 0.2, fb.line()
    with RunStore.open(tmp_path / "r", readonly=True) as s:
        origins = [r.origin for r in s.evaluations()]
        preflight = json.loads(s.meta("llm_preflight"))
    assert origins.count("llm_init") + origins.count("llm") >= 30 and preflight["model"] == MODEL
    assert main(["show", str(tmp_path / "r")]) == 0
    assert "LLM tokens:" in capsys.readouterr().out


def test_a_model_the_server_does_not_serve_stops_within_seconds_and_writes_nothing(tmp_path, monkeypatch, capsys):
    with _local() as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        t0 = time.perf_counter()
        code = main([*RUN, "--budget", "50", "--llm", "openai:gpt-5.5", "--out", str(tmp_path / "r")])
        took = time.perf_counter() - t0
        assert srv.requests == [] and srv.probe_requests == []
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and took < 10 and not (tmp_path / "r").exists()
    assert len(err) == 1 and "does not serve model 'gpt-5.5'" in err[0] and f"'{MODEL}'" in err[0], err
    assert f"--llm openai:{MODEL}" in err[0]


def test_several_served_models_and_none_named_asks_for_one(tmp_path, monkeypatch, capsys):
    with _local(models=["a-model", "b-model"], serve_only=None) as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        code = main([*RUN, "--budget", "50", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "r").exists() and "serves 2 models" in err and "'a-model'" in err


def test_nothing_listening_stops_before_the_run_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("OPENAI_BASE_URL", closed_port_url())
    code = main([*RUN, "--budget", "50", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not (tmp_path / "r").exists() and len(err) == 1 and "cannot reach the LLM server" in err[0]


def test_a_rejected_key_stops_the_probe_with_one_line():
    from autorobotist.llm.preflight import HTTPReply

    def refuse(method, url, body, timeout_s):
        return HTTPReply(401, b'{"error": {"message": "Incorrect API key provided"}}')

    with pytest.raises(LLMPreflightError, match="refused the API key") as info:
        probe("http://127.0.0.1:9/v1", api_key="sk-wrong-key-0123456789", model="m", transport=refuse)
    assert "\n" not in str(info.value) and "sk-wrong" not in str(info.value)


def test_doctor_llm_probes_the_endpoint(monkeypatch, capsys):
    with _local() as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        assert main(["doctor", "--llm"]) == 0
        out = capsys.readouterr().out
        assert f"model '{MODEL}'" in out and "context 8192 tokens" in out and "test completion ok" in out
        assert main(["doctor", "--llm", "openai:gpt-5.5"]) == 1
        assert "FAILED" in capsys.readouterr().out
    monkeypatch.delenv("OPENAI_BASE_URL")
    assert main(["doctor", "--llm"]) == 0 and "nothing to probe" in capsys.readouterr().out


def test_ollama_default_context_is_a_warning_and_its_set_context_is_read():
    with FakeOpenAI(models=[MODEL], ollama=True) as srv:
        r = probe(srv.base_url, api_key="x", model=None)
    assert r.context_tokens == 4096 and r.context_source == "Ollama default"
    assert any("OLLAMA_CONTEXT_LENGTH" in w for w in r.warnings)
    with FakeOpenAI(models=[MODEL], ollama=8192) as srv:
        r = probe(srv.base_url, api_key="x", model=None)
    assert r.context_tokens == 8192 and r.context_source == "Ollama num_ctx" and not r.warnings


def test_a_length_error_fits_max_tokens_and_keeps_json_mode():
    """No context known: vLLM's 400 names it; the retry fits, JSON mode stays on."""
    with FakeOpenAI(context=2048) as srv:
        be = OpenAIBackend("m", base_url=srv.base_url, max_retries=0)
        resp = be.complete(LLMRequest("propose", "Return JSON: " + "x" * 3000, {}))
        assert resp.ok and resp.attempts == 2 and be.json_mode, resp.error
        first, second = (r["body"] for r in srv.requests)
        assert first["max_tokens"] == 16384 and second["max_tokens"] + 900 <= 2048
        assert "response_format" in second and srv.length_errors == 1
        again = be.complete(LLMRequest("propose", "Return JSON: " + "y" * 3000, {}))
        assert again.ok and again.attempts == 1  # the context is remembered


def test_a_prompt_that_cannot_fit_is_refused_as_too_long_without_opening_the_circuit():
    with FakeOpenAI() as srv:
        be = OpenAIBackend("m", base_url=srv.base_url, context_tokens=1024, failure_threshold=1)
        resp = be.complete(LLMRequest("attribute", "Return JSON: " + "z" * 6000, {}))
        assert resp.error_kind == ERR_TOO_LONG and srv.requests == [] and be.available
        assert be.complete(LLMRequest("attribute", "Return JSON: short", {})).ok
        assert srv.requests[-1]["body"]["max_tokens"] < 1024


def test_the_agent_shortens_a_prompt_to_the_context_and_counts_it(tmp_path, monkeypatch, capsys):
    """A small context: the oldest history and the weakest evidence go first; the run records how often."""
    model = ScriptedModel(seed=2)
    with _local(respond=model, context=3072, max_model_len=3072) as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        code = main([*RUN, "--budget", "100", "--out", str(tmp_path / "r")])
        err = capsys.readouterr().err
    assert code == 0, err
    with RunStore.open(tmp_path / "r", readonly=True) as s:
        state = s.last_generation()["searcher_state"]
    assert state["config"]["llm_context"] == 3072
    shortened = state.get("prompts_shortened") or {}
    assert shortened and all(sum(v.values()) > 0 for v in shortened.values())
    assert main(["show", str(tmp_path / "r")]) == 0
    assert "prompts fitted to the model's context: " in capsys.readouterr().out


def test_streaming_is_used_and_a_refused_stream_option_is_dropped():
    with FakeOpenAI([("ok", '{"designs": [1]}')] * 3, reject_params={"stream_options"}) as srv:
        be = OpenAIBackend("m", base_url=srv.base_url)
        r1 = be.complete(LLMRequest("propose", "Return JSON", {}))
        r2 = be.complete(LLMRequest("propose", "Return JSON", {}))
        assert r1.ok and r1.text == '{"designs": [1]}' and r1.attempts == 2 and r2.attempts == 1
        assert all(r["body"]["stream"] is True for r in srv.requests)
        assert "stream_options" not in srv.requests[-1]["body"]
    with FakeOpenAI([("ok", '{"designs": [2]}')]) as srv:
        r = OpenAIBackend("m", base_url=srv.base_url).complete(LLMRequest("propose", "Return JSON", {}))
        assert r.ok and r.tokens_in == 11 and r.tokens_out == 7  # the usage event of the stream


def test_a_server_that_goes_quiet_mid_answer_is_a_timeout_not_a_hang():
    with FakeOpenAI([("ok", "x" * 400)], tokens_per_s=0.5) as srv:  # one event every 8 s
        be = OpenAIBackend("m", base_url=srv.base_url, timeout_s=1.0, max_retries=0)
        t0 = time.perf_counter()
        r = be.complete(LLMRequest("propose", "Return JSON", {}))
        took = time.perf_counter() - t0
    assert r.error_kind == "timeout" and "stopped for over 1s" in r.error and took < 7


def test_429_lowers_the_calls_at_once_and_records_stay_in_request_order():
    with FakeOpenAI([("429", 0)] * 3, default="ok") as srv:
        inner = OpenAIBackend("m", base_url=srv.base_url, sleep=lambda s: None, backoff_base_s=0.0)
        records: list[dict] = []
        rec = RecordingBackend(inner, records.append, concurrency=5)
        reqs = [LLMRequest("propose", f"Return JSON {i}", {}, request_id=f"r{i}") for i in range(8)]
        out = rec.complete_many(reqs)
    assert all(r.ok for r in out) and [r["request_id"] for r in records] == [f"r{i}" for i in range(8)]
    limit = inner.concurrency_limit()
    assert limit is not None and limit < 5


def test_one_slot_queueing_lowers_the_calls_at_once():
    """Calls queued behind one another on a one-slot server wait for their first token: fewer at once."""
    with FakeOpenAI(default=("ok", "y" * 400), slots=1, tokens_per_s=50) as srv:  # 2 s an answer
        inner = OpenAIBackend("m", base_url=srv.base_url)
        rec = RecordingBackend(inner, lambda r: None, concurrency=5)
        rec.complete_many([LLMRequest("propose", "Return JSON", {})])  # the unqueued first-token time
        out = rec.complete_many([LLMRequest("propose", f"Return JSON {i}", {}) for i in range(5)])
    assert all(r.ok for r in out)
    assert inner.concurrency_limit() is not None and inner.concurrency_limit() < 5


def test_an_agent_run_that_got_no_design_from_the_model_exits_3(tmp_path, monkeypatch, capsys):
    with _local(default="500") as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        code = main([*RUN, "--budget", "50", "--llm-retries", "0", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == EXIT_NO_MODEL_DESIGNS and "no design of this run came from the language model" in err


def test_the_demo_is_offline_whatever_the_environment_says(monkeypatch):
    import argparse

    from autorobotist.cli import commands_demo

    monkeypatch.setenv("OPENAI_API_KEY", "sk-would-spend-money-0000")
    parser = argparse.ArgumentParser()
    commands_demo._configure(parser)
    assert parser.parse_args([]).llm == "offline"


def test_experiment_dry_run_reports_the_probe_without_failing(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("OPENAI_BASE_URL", closed_port_url())
    assert main(["experiment", "quick-table1", "--dry-run", "--out", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert "WARNING" in out and "cannot reach the LLM server" in out
    with _local() as srv:
        monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
        forget_probes()
        assert main(["experiment", "quick-table1", "--dry-run", "--out", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert f"model '{MODEL}'" in out and "LLM tokens to expect: ≈" in out


def test_concurrent_probes_of_one_endpoint_probe_once():
    from autorobotist.run.services import preflight_llm

    with _local() as srv:
        env = {"OPENAI_BASE_URL": srv.base_url}
        results = []
        threads = [threading.Thread(target=lambda: results.append(preflight_llm("openai", env=env)))
                   for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert len({r.model for r in results}) == 1 and len(srv.probe_requests) <= 3
        preflight_llm("openai", env=env)
        assert len(srv.probe_requests) <= 3  # remembered
