"""A loopback fake of an OpenAI-compatible endpoint that takes its time: for the LLM-concurrency bench and tests.

``SlowDesigner`` serves ``POST /v1/chat/completions`` on 127.0.0.1 (port 0), one thread per request.
Each request sleeps ``delay_s`` (a number, or ``(low, high)``: uniform, drawn from a generator seeded
with ``seed``, so answers arrive out of order), then answers with ``exactly N`` valid random bodies
(N read from the prompt, "exactly N ..."; 5x5 unless the prompt says otherwise) drawn from a generator
seeded by the prompt's sha256: the answer is a function of the prompt alone, whatever the order or
timing of the requests.  The answer is a ``designs`` list, which Propose and Propose-init read; the
other operations find it unusable and carry on without their update, as with a poor model.

``max_in_flight`` is the largest number of requests it was answering at the same time.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np

from autorobotist.design.ops import sample_body

_N = re.compile(r"exactly (\d+)")
_GRID = re.compile(r"<(\d+)x\1 matrix")


def designs_for(prompt: str, size: int = 5) -> str:
    """The answer text for ``prompt``: ``{"designs": [...]}`` with one valid body per requested slot."""
    m = _N.search(prompt)
    n = min(int(m.group(1)), 50) if m else 1
    g = _GRID.search(prompt)
    size = int(g.group(1)) if g and int(g.group(1)) in (5, 10) else size
    rng = np.random.default_rng(int(hashlib.sha256(prompt.encode()).hexdigest()[:16], 16))
    designs = [{"slot_index": i, "body": sample_body(size, rng).to_list(), "reasoning": "fake"} for i in range(n)]
    return json.dumps({"designs": designs})


class SlowDesigner:
    """Context manager running the fake; ``n_requests`` counts what it answered."""

    def __init__(self, delay_s: float | tuple[float, float] = 2.0, seed: int = 0) -> None:
        self.delay_s = delay_s
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.n_requests = 0
        self.in_flight = 0
        self.max_in_flight = 0
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> SlowDesigner:
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler_class())
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        daemon=True)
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

    def _delay(self) -> float:
        if isinstance(self.delay_s, tuple):
            with self._lock:
                return self._rng.uniform(*self.delay_s)
        return float(self.delay_s)

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # silence stderr
                return

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(length) or b"{}")
                prompt = "".join(str(m.get("content", "")) for m in body.get("messages", []) if m.get("role") == "user")
                with fake._lock:
                    fake.in_flight += 1
                    fake.max_in_flight = max(fake.max_in_flight, fake.in_flight)
                try:
                    fake._stop.wait(fake._delay())
                    content = designs_for(prompt)
                finally:
                    with fake._lock:
                        fake.in_flight -= 1
                        fake.n_requests += 1
                data = json.dumps({
                    "id": "chatcmpl-fake", "object": "chat.completion", "created": int(time.time()),
                    "model": body.get("model", "fake-model"),
                    "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                                 "finish_reason": "stop"}],
                    "usage": {"prompt_tokens": len(prompt) // 4, "completion_tokens": len(content) // 4},
                }).encode()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        return Handler
