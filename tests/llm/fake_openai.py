"""A scripted, loopback-only fake of the OpenAI chat-completions endpoint for backend tests.

``FakeOpenAI`` serves ``POST /v1/chat/completions`` on 127.0.0.1 (port 0) from a thread.  Each
request takes the next behaviour of ``script`` (then ``default``):

- ``"ok"`` / ``("ok", content)``: a normal completion (usage 11 prompt + 7 completion tokens)
- ``("429", retry_after)``: rate limited, with a ``Retry-After`` header (seconds) when not None
- ``"500"``: internal server error
- ``"hang"``: no answer until ``hang_s`` passes or the server stops (bounded)
- ``"prose"``: JSON wrapped in prose and a code fence
- ``"empty"``: a completion whose content is the empty string
- ``"401_echo_key"``: 401 whose message quotes the bearer token, as some servers do

Hostile shapes (issue 11; :data:`HOSTILE_CASES` lists one of each):

- ``("raw", (status, content_type, body_bytes))``: exactly those bytes, e.g. an HTML page as JSON
- ``("json", obj)``: HTTP 200 with ``obj`` as the body, whatever its shape (``choices`` a string...)
- ``("big", n_bytes)``: a 200 answer of ``n_bytes`` (streamed in chunks, never built in memory)
- ``("echo_key", where)``: a valid answer echoing the bearer token: ``"text"`` in free-text fields
  of designs, ``"escaped"`` the same written with JSON ``\\u`` escapes, ``"model"`` as the model
- ``("drip", seconds)``: headers, then one byte per second for ``seconds`` (a trickling proxy)
- ``("ansi_500", None)``: a 500 whose message carries terminal escape codes
- ``("long_text", n)``: a valid answer with an ``n``-character free-text field

``reject_params`` makes the server answer 400 to any request carrying one of those body keys
(e.g. ``{"response_format"}``), naming the parameter.

``respond(body)`` (optional) replaces ``script``/``default``: it gets each request's JSON body and
returns the behaviour for it, so an answer can depend on the prompt (:mod:`scripted_model`).

A request with ``"stream": true`` gets its normal answers as server-sent events (chunks of a few
characters, a usage event when ``stream_options.include_usage`` asks for it), as vLLM, llama.cpp and
Ollama send them; the hostile shapes keep their bytes.

Emulation of a local model server (vLLM's documented bodies), all off by default:

- ``models``: ``GET /v1/models`` lists them (None: 404, as a server that lists nothing);
  ``max_model_len`` is added to each entry (vLLM);
- ``serve_only``: completions for any other model answer vLLM's 404 ("The model `X` does not exist.");
- ``context``: a prompt of more than ``context`` tokens (``ceil(chars / chars_per_token)`` plus 8 per
  message), or one whose ``max_tokens`` does not fit beside it, answers vLLM's 400 length error;
- ``slots``: that many requests decoded at once, the others queue (a one-slot server: ``slots=1``);
- ``tokens_per_s``: the answer decodes at that speed (4 characters a token), streamed as it decodes;
- ``ollama``: ``GET /api/version`` and ``POST /api/show`` answer as Ollama's do (the model's
  ``num_ctx`` parameter when ``ollama`` is an integer, else none: Ollama's default context applies).

The preflight's proving completion (:data:`~autorobotist.llm.preflight.PROBE_PROMPT`) is answered
``{"ok": true}`` whatever the script says, without taking a behaviour from it and without appearing in
``requests``; it is listed in ``probe_requests``.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from autorobotist.llm.preflight import PROBE_PROMPT

Behaviour = str | tuple[str, Any]

#: One behaviour of every hostile answer shape of issue 11 (see the module docstring).
HOSTILE_CASES: list[Behaviour] = [
    ("echo_key", "text"),
    ("echo_key", "escaped"),
    ("echo_key", "model"),
    "401_echo_key",
    ("json", {"choices": "not a list", "usage": {"prompt_tokens": 2**64}}),
    ("json", {"choices": [{"message": {"content": '{"designs": [{"body": [[' + str(2**63) + ']]}]}'}}],
              "usage": {"prompt_tokens": 2**70, "completion_tokens": 2**63}, "model": 2**64}),
    ("json", {"choices": [{"message": {"content": "{}"}}], "usage": {"prompt_tokens": "lots"}}),
    ("json", {"choices": [{"message": {"content": ["not", "a", "string"]}}]}),
    ("json", {"choices": ["a string, not an object"]}),
    ("json", ["a", "list"]),
    ("raw", (200, "application/json", b"<!DOCTYPE html><html><body><h1>Gateway login</h1></body></html>")),
    ("raw", (200, "application/json", b'{"choices": [{"message": {"content": "{\\"designs')),
    ("raw", (200, "application/json", b"")),
    ("raw", (200, "text/html", b"<html>proxy error</html>")),
    ("raw", (502, "text/html", b"<html>Bad gateway</html>")),
    ("big", 6 * 1024 * 1024),
    ("ansi_500", None),
    ("429", 3600),
    "500",
    "empty",
    "prose",
]
DEFAULT_CONTENT = '{"designs": []}'
PROSE_CONTENT = 'Sure! Here is the answer:\n```json\n{"designs": []}\n```\nHope this helps.'


def closed_port_url() -> str:
    """A loopback base URL on which nothing listens (connection refused)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


class FakeOpenAI:
    """Context manager running the fake server; ``requests`` lists what it received (lower-case headers)."""

    def __init__(
        self,
        script: list[Behaviour] | None = None,
        *,
        default: Behaviour = "ok",
        reject_params: set[str] | None = None,
        hang_s: float = 5.0,
        respond: Any = None,
        models: list[str] | None = None,
        max_model_len: int | None = None,
        serve_only: str | None = None,
        context: int | None = None,
        chars_per_token: float = 3.5,
        slots: int | None = None,
        tokens_per_s: float | None = None,
        ollama: bool | int = False,
    ) -> None:
        self.ollama = ollama
        self.models = models
        self.max_model_len = max_model_len
        self.serve_only = serve_only
        self.context = context
        self.chars_per_token = chars_per_token
        self.slots = threading.Semaphore(slots) if slots else None
        self.tokens_per_s = tokens_per_s
        self.probe_requests: list[dict[str, Any]] = []
        self.length_errors = 0
        self.script: deque[Behaviour] = deque(script or [])
        self.respond = respond
        self.default = default
        self.reject_params = set(reject_params or ())
        self.hang_s = hang_s
        self.requests: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # ----- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> FakeOpenAI:
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler_class())
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05})
        self._thread.daemon = True
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        assert self._server is not None and self._thread is not None
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)

    @property
    def base_url(self) -> str:
        assert self._server is not None
        return f"http://127.0.0.1:{self._server.server_address[1]}/v1"

    @property
    def n_requests(self) -> int:
        with self._lock:
            return len(self.requests)

    def _next(self) -> Behaviour:
        with self._lock:
            return self.script.popleft() if self.script else self.default

    # ----- handler --------------------------------------------------------------------------------
    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # silence stderr
                return

            def _send(self, status: int, obj: dict[str, Any], headers: dict[str, str] | None = None) -> None:
                data = json.dumps(obj).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in (headers or {}).items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def _raw(self, status: int, ctype: str, data: bytes, length: int | None = None) -> None:
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", ctype)
                    self.send_header("Content-Length", str(len(data) if length is None else length))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def _big(self, n: int) -> None:
                head = b'{"choices": [{"message": {"content": "'
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()  # no length: read until the server closes
                    self.close_connection = True
                    self.wfile.write(head)
                    chunk = b"A" * 65536
                    for _ in range(max(0, n - len(head)) // len(chunk)):
                        if fake._stop.is_set():
                            return
                        self.wfile.write(chunk)
                    self.wfile.write(b'"}}]}')
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def _drip(self, seconds: float) -> None:
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.close_connection = True
                    for _ in range(int(seconds)):
                        if fake._stop.wait(1.0):
                            return
                        self.wfile.write(b" ")
                        self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def _echo_key(self, body: dict[str, Any], where: str) -> None:
                token = self.headers.get("Authorization", "").removeprefix("Bearer ").strip()
                if where == "model":
                    self._ok(body, DEFAULT_CONTENT, model=f"{token}-served")
                    return
                said = "".join(f"\\u{ord(c):04x}" for c in token) if where == "escaped" else token
                designs = []
                for i in range(25):
                    grid = [[(i + r * 5 + c) % 3 + 2 for c in range(5)] for r in range(5)]
                    designs.append({"slot_index": i, "body": grid, "reasoning": f"key {said} here",
                                    "based_on_skill": said if i % 2 else None, "intended_leaf_id": said})
                content = json.dumps({"designs": designs, "notes": said}).replace("\\\\u", "\\u")
                self._ok(body, content, model=said)

            def do_GET(self) -> None:
                if self.path.rstrip("/") == "/v1/models" and fake.models is not None:
                    data = [{"id": m, "object": "model", "owned_by": "fake",
                             **({"max_model_len": fake.max_model_len} if fake.max_model_len else {})}
                            for m in fake.models]
                    self._send(200, {"object": "list", "data": data})
                    return
                if self.path == "/api/version" and fake.ollama is not False:
                    self._send(200, {"version": "0.9.0"})
                    return
                self._send(404, {"detail": "Not Found"})

            def _prompt_tokens(self, body: dict[str, Any]) -> int:
                msgs = body.get("messages") or []
                chars = sum(len(str(m.get("content", ""))) for m in msgs)
                return math.ceil(chars / fake.chars_per_token) + 8 * len(msgs)

            def _emulated_refusal(self, body: dict[str, Any]) -> bool:
                """vLLM's answers to a model it does not serve and to a prompt that does not fit."""
                model = body.get("model")
                if fake.serve_only is not None and model != fake.serve_only:
                    err = {"message": f"The model `{model}` does not exist.", "type": "NotFoundError",
                           "param": None, "code": 404}
                    self._send(404, {"error": err, "object": "error"})
                    return True
                if fake.context:
                    n = self._prompt_tokens(body)
                    want = int(body.get("max_tokens") or body.get("max_completion_tokens") or 0)
                    msg = None
                    if n >= fake.context:
                        msg = (f"This model's maximum context length is {fake.context} tokens. However, your "
                               f"request has {n} input tokens. Please reduce the length of the input messages.")
                    elif n + want > fake.context:
                        msg = (f"'max_tokens' or 'max_completion_tokens' is too large: {want}. This model's maximum "
                               f"context length is {fake.context} tokens and your request has {n} input tokens "
                               f"({want} > {fake.context} - {n}).")
                    if msg is not None:
                        with fake._lock:
                            fake.length_errors += 1
                        self._send(400, {"error": {"message": msg, "type": "BadRequestError", "param": None,
                                                   "code": 400}, "object": "error"})
                        return True
                return False

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(length) or b"{}")
                if self.path == "/api/show" and fake.ollama is not False:
                    params = "" if fake.ollama is True else f"num_ctx                        {int(fake.ollama)}"
                    self._send(200, {"parameters": params, "model_info": {"qwen2.context_length": 32768}})
                    return
                msgs = body.get("messages") or [{}]
                if PROBE_PROMPT in str(msgs[-1].get("content", "")):
                    with fake._lock:
                        fake.probe_requests.append(body)
                    rejected = sorted(fake.reject_params & set(body))
                    if rejected:
                        self._send(400, {"error": {"message": f"Unsupported parameter: '{rejected[0]}'",
                                                   "type": "invalid_request_error", "param": rejected[0]}})
                    elif not self._emulated_refusal(body):
                        self._ok(body, '{"ok": true}')
                    return
                with fake._lock:
                    fake.requests.append(
                        {
                            "path": self.path,
                            "body": body,
                            "headers": {k.lower(): v for k, v in self.headers.items()},
                        }
                    )
                if self.path.rstrip("/") != "/v1/chat/completions":
                    self._send(404, {"error": {"message": f"no route {self.path}", "type": "not_found"}})
                    return
                rejected = sorted(fake.reject_params & set(body))
                if rejected:
                    msg = f"Unsupported parameter: '{rejected[0]}' is not supported by this server."
                    err = {"message": msg, "type": "invalid_request_error", "param": rejected[0]}
                    self._send(400, {"error": err})
                    return
                if self._emulated_refusal(body):
                    return
                beh = fake.respond(body) if fake.respond is not None else fake._next()
                kind, arg = (beh, None) if isinstance(beh, str) else beh
                if kind == "ok":
                    self._ok(body, DEFAULT_CONTENT if arg is None else arg)
                elif kind == "prose":
                    self._ok(body, PROSE_CONTENT)
                elif kind == "empty":
                    self._ok(body, "")
                elif kind == "429":
                    headers = {} if arg is None else {"Retry-After": str(arg)}
                    self._send(429, {"error": {"message": "Rate limit reached", "type": "rate_limit"}}, headers)
                elif kind == "500":
                    self._send(500, {"error": {"message": "internal error", "type": "server_error"}})
                elif kind == "hang":
                    fake._stop.wait(fake.hang_s)
                    self._ok(body, DEFAULT_CONTENT)
                elif kind == "raw":
                    self._raw(*arg)
                elif kind == "json":
                    self._raw(200, "application/json", json.dumps(arg).encode())
                elif kind == "big":
                    self._big(int(arg))
                elif kind == "drip":
                    self._drip(float(arg))
                elif kind == "echo_key":
                    self._echo_key(body, str(arg))
                elif kind == "long_text":  # a valid answer whose free-text fields are ``arg`` characters long
                    grid = [[3] * 5 for _ in range(5)]
                    design = {"slot_index": 0, "body": grid, "reasoning": "ok", "based_on_skill": "Q" * int(arg)}
                    self._ok(body, json.dumps({"designs": [design]}))
                elif kind == "ansi_500":
                    msg = "\x1b]0;pwned title\x07\x1b[31mred alert\x1b[0m \u202eevil\x1b[2J"
                    self._send(500, {"error": {"message": msg, "type": "server_error"}})
                elif kind == "401_echo_key":
                    token = self.headers.get("Authorization", "").removeprefix("Bearer ").strip()
                    self._send(
                        401,
                        {
                            "error": {
                                "message": f"Incorrect API key provided: {token}. Bearer {token} rejected.",
                                "type": "invalid_request_error",
                                "code": "invalid_api_key",
                            }
                        },
                    )
                else:  # a test bug, answered loudly
                    self._send(599, {"error": {"message": f"unknown scripted behaviour {beh!r}"}})

            def _ok(self, body: dict[str, Any], content: str, model: str | None = None) -> None:
                if fake.slots is not None:
                    with fake.slots:  # one request decoded per slot; the others wait their turn
                        self._answer(body, content, model)
                else:
                    self._answer(body, content, model)

            def _answer(self, body: dict[str, Any], content: str, model: str | None) -> None:
                if body.get("stream"):
                    self._stream(body, content, model)
                    return
                if fake.tokens_per_s:
                    fake._stop.wait(len(content) / 4 / fake.tokens_per_s)
                self._send(
                    200,
                    {
                        "id": "chatcmpl-fake",
                        "object": "chat.completion",
                        "created": int(time.time()),
                        "model": model or body.get("model", "fake-model"),
                        "choices": [
                            {
                                "index": 0,
                                "message": {"role": "assistant", "content": content},
                                "finish_reason": "stop",
                            }
                        ],
                        "usage": {"prompt_tokens": 11, "completion_tokens": 7, "total_tokens": 18},
                    },
                )

            def _stream(self, body: dict[str, Any], content: str, model: str | None) -> None:
                """``content`` as server-sent events, 16 characters an event, at ``tokens_per_s`` if set."""
                name = model or body.get("model", "fake-model")
                step = 16
                pause = step / 4 / fake.tokens_per_s if fake.tokens_per_s else 0.0

                def event(obj: dict[str, Any]) -> bytes:
                    return b"data: " + json.dumps(obj).encode() + b"\n\n"

                def chunk(delta: dict[str, Any], finish: str | None = None) -> bytes:
                    return event({"id": "chatcmpl-fake", "object": "chat.completion.chunk", "model": name,
                                  "choices": [{"index": 0, "delta": delta, "finish_reason": finish}]})

                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "text/event-stream")
                    self.send_header("Cache-Control", "no-cache")
                    self.end_headers()
                    self.close_connection = True
                    self.wfile.write(chunk({"role": "assistant", "content": ""}))
                    for i in range(0, len(content), step):
                        if pause and fake._stop.wait(pause):
                            return
                        self.wfile.write(chunk({"content": content[i:i + step]}))
                        self.wfile.flush()
                    self.wfile.write(chunk({}, "stop"))
                    if (body.get("stream_options") or {}).get("include_usage"):
                        self.wfile.write(event({"id": "chatcmpl-fake", "object": "chat.completion.chunk",
                                                "model": name, "choices": [],
                                                "usage": {"prompt_tokens": 11, "completion_tokens": 7,
                                                          "total_tokens": 18}}))
                    self.wfile.write(b"data: [DONE]\n\n")
                    self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):
                    pass

        return Handler
