"""The preflight and the wire protocol against a real OpenAI-compatible server: llama-cpp-python's.

The server (``real_server.LlamaServer``) serves a tiny random-weight llama model that the test writes
itself (``tiny_gguf``) with a context of ``N_CTX`` tokens, decoding one request at a time.  Its answers
are junk; what is tested is what the server does around them: the model listing, JSON mode, length
errors (their exact bodies are asserted here, as the client must read them), streaming, queueing.
Opt-in: marker ``real_llm``, run by ``make test-llm`` (which installs ``llama-cpp-python[server]`` and
``gguf``); skipped, with the reason, where they are not installed or not selected (``-m real_llm``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from real_server import MODEL_ALIAS, N_CTX, LlamaServer, httpx, require_llama_cpp
from tiny_gguf import write_tiny_llama

from autorobotist.llm.preflight import LLMPreflightError, probe

pytestmark = pytest.mark.real_llm

#: The chat-completion length error of llama-cpp-python's server (``llama_cpp/server/errors.py``), as
#: it answers a prompt that does not fit the context.  "None in the completion" when no max_tokens is sent.
CHAT_LENGTH_MESSAGE = re.compile(
    r"This model's maximum context length is (\d+) tokens\. However, you requested (\d+) tokens "
    r"\((\d+) in the messages, (\d+|None) in the completion\)\. Please reduce the length of the messages "
    r"or completion\.")


def prompt_corpus() -> str:
    """The agent's prompt templates: their words become pieces of the tiny vocabulary."""
    import autorobotist

    folder = Path(autorobotist.__file__).parent / "prompts"
    return "".join(p.read_text() for p in sorted(folder.glob("*.txt")))


@pytest.fixture(scope="module", autouse=True)
def _only_when_selected(request):
    # opt-in: `make test` (no -m) skips these even where llama-cpp-python is installed
    expr = request.config.getoption("markexpr") or ""
    if "real_llm" not in expr or "not real_llm" in expr:
        pytest.skip("the real-server tests run when selected: pytest -m real_llm (make test-llm)")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    require_llama_cpp()
    return write_tiny_llama(tmp_path_factory.mktemp("gguf") / "tiny.gguf", seed=0, corpus=prompt_corpus())


@pytest.fixture(scope="module")
def server(tiny_model, tmp_path_factory):
    srv = LlamaServer(tiny_model.path, tmp_path_factory.mktemp("llama-logs"))
    srv.start()
    yield srv
    srv.stop()


def chat(server: LlamaServer, content: str = "Say something.", *, timeout_s: float = 120.0,
         **params) -> httpx.Response:
    body = {"model": MODEL_ALIAS, "messages": [{"role": "user", "content": content}], "max_tokens": 16,
            "temperature": 0, **params}
    with httpx.Client(timeout=timeout_s, trust_env=False) as c:
        return c.post(f"{server.base_url}/chat/completions", json=body)


def count_tokens(server: LlamaServer, text: str) -> int:
    with httpx.Client(timeout=30, trust_env=False) as c:
        r = c.post(f"{server.root}/extras/tokenize/count", json={"input": text})
    assert r.status_code == 200, r.text
    return int(r.json()["count"])


def test_tiny_model_bytes_follow_the_seed(tmp_path):
    pytest.importorskip("gguf", reason="gguf is not installed (`make test-llm` installs it)")
    a = write_tiny_llama(tmp_path / "a.gguf", seed=3).path.read_bytes()
    b = write_tiny_llama(tmp_path / "b.gguf", seed=3).path.read_bytes()
    c = write_tiny_llama(tmp_path / "c.gguf", seed=4).path.read_bytes()
    assert a == b and a != c and len(a) < 2_000_000


def test_the_server_lists_the_one_model(server):
    with httpx.Client(timeout=10, trust_env=False) as c:
        listing = c.get(f"{server.base_url}/models").json()
        props = c.get(f"{server.root}/props")
    assert [m["id"] for m in listing["data"]] == [MODEL_ALIAS]
    # llama-cpp-python's server states no context length: no /props (llama.cpp's own server has one)
    # and no n_ctx in /v1/models; the client learns it from the first length error or --llm-context.
    assert props.status_code == 404
    assert "meta" not in listing["data"][0] and "max_model_len" not in listing["data"][0]


def test_preflight_with_the_served_model_named(server):
    r = probe(server.base_url, api_key="none", model=MODEL_ALIAS)
    assert (r.model, r.chosen, r.served) == (MODEL_ALIAS, "named", (MODEL_ALIAS,))
    assert r.json_mode is True and r.completion_s is not None and r.warnings == ()
    assert r.context_tokens in (None, N_CTX)  # not stated by this server (see the test above)
    assert MODEL_ALIAS in r.line() and server.base_url in r.line()
    given = probe(server.base_url, api_key="none", model=MODEL_ALIAS, context_tokens=N_CTX)
    assert (given.context_tokens, given.context_source) == (N_CTX, "--llm-context")


def test_preflight_with_no_model_named_takes_the_only_one(server):
    r = probe(server.base_url, api_key="none", model=None)
    assert (r.model, r.chosen) == (MODEL_ALIAS, "only served model")
    assert "the only model it serves" in r.line()


def test_preflight_with_a_model_not_served_names_the_served_one(server):
    t0 = time.monotonic()
    with pytest.raises(LLMPreflightError) as e:
        probe(server.base_url, api_key="none", model="gpt-5.5")
    msg = str(e.value)
    assert "'gpt-5.5'" in msg and f"'{MODEL_ALIAS}'" in msg and f"--llm openai:{MODEL_ALIAS}" in msg
    assert "\n" not in msg and time.monotonic() - t0 < 10
    # Why the listing must be read first: asked for a model it does not serve, llama-cpp-python's server
    # answers 200 with its one model (it echoes the name asked for); no 404 ever tells the client.
    r = chat(server, model="gpt-5.5")
    assert r.status_code == 200 and r.json()["model"] == "gpt-5.5"


def test_json_mode_completion(server):
    r = chat(server, "Reply with a JSON object.", max_tokens=24, response_format={"type": "json_object"})
    assert r.status_code == 200, r.text
    body = r.json()
    text = body["choices"][0]["message"]["content"]
    assert text.startswith("{")  # the server's JSON grammar holds even for random weights
    assert body["usage"]["completion_tokens"] <= 24


def test_a_prompt_longer_than_the_context_is_a_400_with_the_lengths(server):
    prompt = "x " * (N_CTX + 200)
    assert count_tokens(server, prompt) > N_CTX + 200  # "▁x" is one token of the tiny vocabulary
    r = chat(server, prompt, max_tokens=64)
    assert r.status_code == 400
    err = r.json()["error"]
    assert set(r.json()) == {"error"}
    assert (err["type"], err["param"], err["code"]) == ("invalid_request_error", "messages", "context_length_exceeded")
    m = CHAT_LENGTH_MESSAGE.fullmatch(err["message"])
    assert m, err["message"]
    ctx, total, prompt_tokens, completion = m.groups()
    assert int(ctx) == N_CTX and int(prompt_tokens) > N_CTX and completion == "64"
    assert int(total) == int(prompt_tokens) + 64
    # without max_tokens the message says "None in the completion"
    err2 = chat(server, prompt, max_tokens=None).json()["error"]
    assert CHAT_LENGTH_MESSAGE.fullmatch(err2["message"]).group(4) == "None"


def test_max_tokens_beyond_the_context_is_cut_silently(server):
    # llama-cpp-python answers a request whose prompt fits but whose max_tokens does not with a shorter
    # completion (prompt + completion <= n_ctx), not a length error; llama.cpp's and vLLM's servers differ.
    prompt = "x " * (N_CTX - 200)
    r = chat(server, prompt, max_tokens=4 * N_CTX, temperature=1.0, seed=1)
    assert r.status_code == 200, r.text
    usage = r.json()["usage"]
    assert usage["prompt_tokens"] + usage["completion_tokens"] <= N_CTX


def test_unknown_request_fields_are_ignored(server):
    # max_completion_tokens is not a field of llama-cpp-python's request: it is dropped without a word,
    # and max_tokens stays unset (generation up to the context's end).  A client must send max_tokens.
    # (The prompt leaves 100 tokens of the context, so the unbounded answer stays short.)
    prompt = "x " * (N_CTX - 100)
    r = chat(server, prompt, max_tokens=None, max_completion_tokens=8, temperature=1.0, seed=2)
    assert r.status_code == 200, r.text
    usage, finish = r.json()["usage"], r.json()["choices"][0]["finish_reason"]
    assert usage["completion_tokens"] > 8 or finish == "stop"
    assert finish == "stop" or usage["prompt_tokens"] + usage["completion_tokens"] == N_CTX


def sse_events(server: LlamaServer, **params) -> list[str]:
    body = {"model": MODEL_ALIAS, "messages": [{"role": "user", "content": "Stream something."}],
            "max_tokens": 12, "temperature": 0, "stream": True, **params}
    with httpx.Client(timeout=60, trust_env=False) as c, \
            c.stream("POST", f"{server.base_url}/chat/completions", json=body) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        return [line[len("data: "):] for line in r.iter_lines() if line.startswith("data: ")]


def test_streaming(server):
    events = sse_events(server, stream_options={"include_usage": True})
    assert events[-1] == "[DONE]"
    chunks = [json.loads(e) for e in events[:-1]]
    assert all(c["object"] == "chat.completion.chunk" for c in chunks)
    finishes = [ch["finish_reason"] for c in chunks for ch in c["choices"] if ch.get("finish_reason")]
    assert finishes and finishes[-1] in ("length", "stop")
    # stream_options is accepted but ignored: no chunk carries usage, so token counts of a streamed
    # answer must come from the client's own count (or a non-streamed call)
    assert not any(c.get("usage") for c in chunks)
    # the openai client (what the backend uses) reads the same stream
    import openai

    client = openai.OpenAI(base_url=server.base_url, api_key="none", max_retries=0, timeout=60)
    stream = client.chat.completions.create(model=MODEL_ALIAS, messages=[{"role": "user", "content": "Hi."}],
                                            max_tokens=8, temperature=0, stream=True)
    got = list(stream)
    assert got and got[-1].choices[0].finish_reason in ("length", "stop")


def stream_outcome(server: LlamaServer, i: int) -> tuple[str | None, str]:
    """``(finish_reason or None, text)`` of one streamed call."""
    chunks = [json.loads(e) for e in sse_events(server, max_tokens=48, temperature=1.0, seed=i)[:-1]]
    finish = next((ch["finish_reason"] for c in chunks for ch in c["choices"] if ch.get("finish_reason")), None)
    text = "".join(ch["delta"].get("content") or "" for c in chunks for ch in c["choices"])
    return finish, text


def test_concurrent_streams_interrupt_each_other_by_default(server):
    # llama-cpp-python's --interrupt_requests (default true): while a request waits for the model, the
    # stream in progress is ended with "data: [DONE]" and no finish_reason, usually before any content.
    with ThreadPoolExecutor(3) as pool:
        outcomes = list(pool.map(lambda i: stream_outcome(server, i), range(3)))
    assert any(finish is None for finish, _ in outcomes), outcomes
    assert any(finish is not None for finish, _ in outcomes), outcomes  # the last one runs to its end


def test_concurrent_streams_complete_with_interrupts_off(tiny_model, tmp_path, request):
    srv = LlamaServer(tiny_model.path, tmp_path, extra_args=("--interrupt_requests", "False"))
    request.addfinalizer(srv.stop)
    srv.start()
    with ThreadPoolExecutor(3) as pool:
        outcomes = list(pool.map(lambda i: stream_outcome(srv, i), range(3)))
    assert all(finish in ("length", "stop") for finish, _ in outcomes), outcomes


def test_more_concurrent_calls_than_slots_all_complete(server):
    # one slot: the server takes one request at a time and queues the rest (no 429/503)
    n = 4
    with ThreadPoolExecutor(n) as pool:
        t0 = time.monotonic()
        replies = list(pool.map(lambda i: chat(server, f"call {i}", max_tokens=32, temperature=1.0, seed=i),
                                range(n)))
        wall = time.monotonic() - t0
    assert [r.status_code for r in replies] == [200] * n, [r.text[:200] for r in replies]
    assert all(r.json()["choices"][0]["message"]["content"] is not None for r in replies)
    assert wall < 120


def test_a_streamed_prompt_longer_than_the_context_is_an_empty_200(server):
    # Streamed, the same request gets no error at all: the event stream starts (200) before the model
    # sees the prompt, and the ValueError ("Requested tokens (N) exceed context window of 2048") only
    # reaches the server's log; the stream ends with no event, not even [DONE].
    body = {"model": MODEL_ALIAS, "messages": [{"role": "user", "content": "x " * (N_CTX + 200)}],
            "max_tokens": 32, "stream": True}
    with httpx.Client(timeout=60, trust_env=False) as c, \
            c.stream("POST", f"{server.base_url}/chat/completions", json=body) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        assert r.read() == b""


def length_probe(server: LlamaServer, *, stream: bool):
    """The project's backend as a run builds it from OPENAI_BASE_URL alone, after one over-long prompt."""
    from autorobotist.llm.base import LLMRequest
    from autorobotist.llm.openai_backend import OpenAIBackend

    backend = OpenAIBackend(MODEL_ALIAS, env={"OPENAI_BASE_URL": server.base_url}, max_retries=0, max_tokens=32,
                            stream=stream)
    assert backend.state_dict()["context_tokens"] is None  # the server states none
    first = backend.complete(LLMRequest("propose", "x " * (N_CTX + 200)))
    return backend, first


def test_the_backend_learns_the_context_from_the_length_error(server):
    from autorobotist.llm.base import ERR_TOO_LONG, LLMRequest

    backend, first = length_probe(server, stream=False)
    assert first.error_kind == ERR_TOO_LONG
    state = backend.state_dict()
    assert state["context_tokens"] == N_CTX and state["json_mode"]  # a length error never drops JSON mode
    assert state["consecutive_failures"] == 0  # the server is not at fault
    # the next over-long prompt is refused before it is sent
    again = backend.complete(LLMRequest("propose", "x " * (N_CTX + 100)))
    assert again.error_kind == ERR_TOO_LONG and again.attempts == 0
    short = backend.complete(LLMRequest("propose", "Reply with a JSON object."))
    assert short.ok and short.text.startswith("{")


def test_the_streaming_backend_learns_the_context_from_the_length_error(server):
    from autorobotist.llm.base import ERR_TOO_LONG

    backend, first = length_probe(server, stream=True)
    state = backend.state_dict()
    assert first.error_kind == ERR_TOO_LONG and state["context_tokens"] == N_CTX, first.error
    assert state["consecutive_failures"] == 0


def concurrent_backend_calls(server: LlamaServer, *, stream: bool, n: int = 4) -> list:
    from autorobotist.llm.base import LLMRequest
    from autorobotist.llm.openai_backend import OpenAIBackend

    # retries as a run has them: a stream the server cuts off for a waiting request is sent again, fewer at once
    backend = OpenAIBackend(MODEL_ALIAS, env={"OPENAI_BASE_URL": server.base_url}, max_retries=3, max_tokens=96,
                            stream=stream, backoff_base_s=0.2)
    reqs = [LLMRequest("propose", f"Reply with a JSON object, call {i}.") for i in range(n)]
    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(backend.complete, reqs))


def test_backend_calls_beyond_the_one_slot_queue_and_complete(server):
    replies = concurrent_backend_calls(server, stream=False)
    assert all(r.ok and r.text.startswith("{") for r in replies), [(r.error_kind, r.error) for r in replies]


def test_streamed_backend_calls_beyond_the_one_slot_complete(server):
    replies = concurrent_backend_calls(server, stream=True)
    assert all(r.ok for r in replies), [(r.error_kind, r.error) for r in replies]


# --- the CLI end to end: `autorobotist run --method auto` with only OPENAI_BASE_URL set ---------------

#: The context of the server the agent runs against: the agent's 5x5 prompts take a few thousand tokens.
AGENT_N_CTX = 8192
RUN_ARGS = ["--task", "walker", "--size", "5", "--method", "auto", "--protocol", "debug", "--executor", "inline",
            "--seed", "5", "--quiet", "--llm-max-tokens", "64", "--llm-retries", "0", "--llm-timeout", "20",
            "--llm-deadline", "30", "--llm-cooldown", "1"]


def cli_env(server: LlamaServer) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OPENAI_")}
    env.update(OPENAI_BASE_URL=server.base_url, NO_PROXY="127.0.0.1,localhost")
    return env


def run_cli(server: LlamaServer, *args: str, timeout_s: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "autorobotist", *args], env=cli_env(server), capture_output=True,
                          text=True, timeout=timeout_s)


def db_rows(run: Path, sql: str) -> list[tuple]:
    db = run / "run.sqlite"
    if not db.exists():
        return []
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute(sql).fetchall()
        finally:
            con.close()
    except sqlite3.OperationalError:
        return []


def evaluations(run: Path) -> list[tuple]:
    return db_rows(run, "SELECT eval_index, generation, body_hash, parent, origin, fitness FROM evaluations "
                        "ORDER BY eval_index")


def n_llm_records(run: Path) -> int:
    rows = db_rows(run, "SELECT COUNT(*) FROM llm_records")
    return int(rows[0][0]) if rows else 0


def assert_agent_exit(proc: subprocess.CompletedProcess[str]) -> None:
    # junk answers: the run may finish with designs from the model (0) or with none of them (3, one line)
    assert proc.returncode in (0, 3), proc.stdout[-2000:] + proc.stderr[-2000:]
    if proc.returncode == 3:
        assert "no design of this run came from the language model" in proc.stderr


@pytest.fixture(scope="module")
def agent_server(tiny_model, tmp_path_factory):
    srv = LlamaServer(tiny_model.path, tmp_path_factory.mktemp("llama-logs"), n_ctx=AGENT_N_CTX)
    srv.start()
    yield srv
    srv.stop()


def test_agent_run_with_only_the_base_url_set(agent_server, tmp_path):
    server = agent_server
    out = tmp_path / "run"
    args = [a for a in RUN_ARGS if a != "--quiet"]  # the preflight's line is part of the announcement
    proc = run_cli(server, "run", *args, "--budget", "40", "--out", str(out))
    assert_agent_exit(proc)
    said = proc.stdout + proc.stderr
    assert f"model '{MODEL_ALIAS}'" in said and "the only model it serves" in said, said[-2000:]
    show = json.loads(run_cli(server, "show", str(out), "--json").stdout)
    assert show["status"] == "finished" and show["evaluations"] == 40
    assert n_llm_records(out) > 0
    with sqlite3.connect(out / "run.sqlite") as con:
        recs = [json.loads(r) for (r,) in con.execute("SELECT record FROM llm_records ORDER BY seq")]
    assert {r.get("model") for r in recs if r.get("model")} == {MODEL_ALIAS}


def test_agent_run_with_a_model_not_served_stops_before_the_run_folder(agent_server, tmp_path):
    server = agent_server
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = run_cli(server, "run", *RUN_ARGS, "--llm", "openai:gpt-5.5", "--budget", "40", "--out", str(out))
    assert proc.returncode != 0 and time.monotonic() - t0 < 60
    assert f"'{MODEL_ALIAS}'" in proc.stderr and "gpt-5.5" in proc.stderr
    assert not out.exists()


def llm_errors_after(run: Path, seq: int) -> list[str | None]:
    rows = db_rows(run, f"SELECT record FROM llm_records WHERE seq > {int(seq)} ORDER BY seq")
    return [json.loads(r).get("error") for (r,) in rows]


def test_server_killed_and_restarted_mid_run_then_resume(tiny_model, tmp_path, request):
    srv = LlamaServer(tiny_model.path, tmp_path / "logs", n_ctx=AGENT_N_CTX)
    request.addfinalizer(srv.stop)  # however the test ends
    srv.start()
    out = tmp_path / "run"
    budget = 56
    # retries with backoff (1, 2, 4, 8 s) carry the calls over the server's restart
    args = ["run", *RUN_ARGS, "--llm-retries", "4", "--pop-size", "16", "--budget", str(budget), "--out", str(out)]
    run = subprocess.Popen([sys.executable, "-m", "autorobotist", *args], env=cli_env(srv),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while n_llm_records(out) < 3 and run.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if run.poll() is not None:
            pytest.fail(f"the run ended (exit {run.returncode}) before the server could be killed: "
                        f"{run.communicate()[1][-2000:]}")
        srv.kill()  # a crash of the server mid-run
        time.sleep(1.0)
        srv.start()  # back on the same port
        seq = max((r[0] for r in db_rows(out, "SELECT seq FROM llm_records")), default=0)
        while (None not in llm_errors_after(out, seq) and run.poll() is None
               and time.monotonic() < deadline):
            time.sleep(0.1)
        assert None in llm_errors_after(out, seq), "no call succeeded after the server came back"
        if run.poll() is None:  # the run is killed too, as a crash would; resume finishes it
            os.killpg(run.pid, signal.SIGKILL)
        run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    before = evaluations(out)
    res = run_cli(srv, "resume", str(out), "--quiet", "--llm-max-tokens", "64", "--llm-timeout", "20",
                  "--llm-deadline", "30")
    assert_agent_exit(res)
    after = evaluations(out)
    assert len(after) == budget and len(before) > 0
    assert after[: len(before)] == before  # what was stored before the crash stays as it was
    show = json.loads(run_cli(srv, "show", str(out), "--json").stdout)
    assert show["status"] == "finished"
