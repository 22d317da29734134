"""A watchdog for one streamed answer: the wait for its first chunk and the silences between chunks.

An HTTP client's read timeout is one number for every read, so it cannot tell a request queued behind
others on a one-slot local server (a long wait, then a steady stream) from a server that went quiet
mid-answer.  :class:`Watch` runs beside the reading thread: until the first chunk it allows
``first_s`` (the queue and the prompt's processing), afterwards ``silence_s`` between chunks and
``answer_s`` in all; past a limit it shuts the connection's socket down, which wakes the blocked read,
and :attr:`Watch.reason` says which limit it was.
"""

from __future__ import annotations

import socket
import threading
import time
from types import ModuleType
from typing import Any

_TICK_S = 0.1


def http_client_module() -> ModuleType:
    """The HTTP client the installed ``openai`` package uses: ``httpx2`` (openai 3) or ``httpx`` (openai 1–2)."""
    try:
        import httpx2

        return httpx2
    except ImportError:
        import httpx

        return httpx


def stream_socket(raw: Any) -> socket.socket | None:
    """The socket under an openai ``with_streaming_response`` answer (httpcore's ``network_stream``),
    or None where the transport exposes none (the watchdog then has nothing to stop)."""
    try:
        response = getattr(raw, "http_response", raw)
        stream = response.extensions.get("network_stream")
        sock = stream.get_extra_info("socket") if stream is not None else None
    except Exception:
        return None
    return sock if isinstance(sock, socket.socket) else None


class Watch:
    """Shuts ``sock`` down when the answer's first chunk is later than ``first_s`` after ``start`` (the
    request's ``time.monotonic()``; default now), a silence between chunks longer than ``silence_s``, or
    the answer longer than ``answer_s`` after its first chunk.

    Call :meth:`chunk` on every chunk read, :meth:`close` when done (a context manager does it).
    """

    def __init__(self, sock: socket.socket | None, *, first_s: float, silence_s: float, answer_s: float,
                 start: float | None = None) -> None:
        self._sock = sock
        self._first_s, self._silence_s, self._answer_s = first_s, silence_s, answer_s
        self._t0 = self._last = time.monotonic() if start is None else start
        self._first: float | None = None
        self._done = threading.Event()
        self.reason: str | None = None
        """Why the watchdog stopped the answer (None: it did not)."""
        self._thread: threading.Thread | None = None
        if sock is not None:
            self._thread = threading.Thread(target=self._run, name="llm-watch", daemon=True)
            self._thread.start()

    @property
    def first_chunk_s(self) -> float | None:
        """Seconds from the request to the first chunk (None: none yet)."""
        return None if self._first is None else self._first - self._t0

    def chunk(self) -> None:
        now = time.monotonic()
        if self._first is None:
            self._first = now
        self._last = now

    def limit_passed(self, now: float | None = None) -> str | None:
        """The limit that has passed at ``now`` (monotonic seconds), else None."""
        now = time.monotonic() if now is None else now
        if self._first is None:
            if now - self._t0 > self._first_s:
                return f"no answer within {self._first_s:g}s (first-token timeout)"
            return None
        if now - self._last > self._silence_s:
            return f"the answer stopped for over {self._silence_s:g}s"
        if now - self._first > self._answer_s:
            return f"the answer was still arriving after {self._answer_s:g}s"
        return None

    def _run(self) -> None:
        while not self._done.wait(_TICK_S):
            why = self.limit_passed()
            if why is not None:
                self.reason = why
                try:
                    assert self._sock is not None
                    self._sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                return

    def close(self) -> None:
        self._done.set()

    def __enter__(self) -> Watch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["Watch", "stream_socket"]
