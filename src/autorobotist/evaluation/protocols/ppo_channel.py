"""The transport between the PPO loop and its env helpers (:mod:`.ppo_envs`): frames on one end of a socket pair.

A frame is what :class:`multiprocessing.connection.Connection` sends (a 4-byte big-endian length, then the
bytes), so either end can be a ``Connection``; :class:`Channel` writes a frame with one ``sendmsg`` and reads
one into a caller's buffer with two ``recv_into``.  The two processes step in lock-step about every
millisecond, so a read first tries for up to :data:`SPIN_S` without blocking (``MSG_DONTWAIT``: the try that
finds the frame is its header's read, no separate poll) before it blocks: a process that sleeps for every
reply pays a wake-up and cold caches on every step.

A read may have a deadline (:class:`TimeoutError` after it) and a frame's length is checked against
:data:`MAX_FRAME_BYTES` before anything is allocated (:class:`FrameError`): a peer that hangs or whose
stream is out of step is an error, never an endless wait or a huge allocation.
"""

from __future__ import annotations

import select
import socket
import struct
import time

SPIN_S = 0.002
"""How long a side tries to read its socket without blocking before it blocks (seconds): covers the
learner's per-step inference between two steps; a longer wait (the PPO update) blocks."""

MAX_FRAME_BYTES = 1 << 30
"""Largest frame either side sends or accepts (bytes): far above any frame of a run (a rollout's
observations for the critic's update, a critic's weights), far below what the 4-byte header could claim."""

_HEADER = struct.Struct("!i")


class FrameError(ValueError):
    """A frame whose length is negative or over :data:`MAX_FRAME_BYTES`: the stream is out of step."""


class Channel:
    """One end of a socket pair carrying frames as :class:`multiprocessing.connection.Connection` frames
    them (a 4-byte big-endian length, then the bytes), read into a caller's buffer: a step's frame costs
    one ``sendmsg`` and two ``recv_into``, no Python framing loops.  A closed peer raises EOFError on a
    read, OSError on a write."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._header = bytearray(_HEADER.size)
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN)

    def send_bytes(self, data: bytes | bytearray | memoryview) -> None:
        """One frame; a ValueError (nothing sent) for one over :data:`MAX_FRAME_BYTES`."""
        if len(data) > MAX_FRAME_BYTES:
            raise ValueError(f"a {len(data)}-byte frame is over the channel's limit of {MAX_FRAME_BYTES} bytes")
        header = _HEADER.pack(len(data))
        sent = self.sock.sendmsg([header, data])
        if sent < len(header) + len(data):  # a large frame the socket took in part: the rest in full
            self.sock.sendall((header + bytes(data))[sent:])

    def _read_into(self, view: memoryview, deadline: float | None = None) -> None:
        """Fill ``view``; ``deadline`` (``time.monotonic()``): TimeoutError once it passes with bytes missing."""
        got, n = 0, len(view)
        while got < n:
            if deadline is None:
                k = self.sock.recv_into(view[got:], n - got)
            else:
                try:  # what has arrived, without waiting (a frame usually has: one sendmsg)
                    k = self.sock.recv_into(view[got:], n - got, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self._poll.poll(int(left * 1000) + 1):
                        raise TimeoutError("no frame from the peer before the deadline") from None
                    continue
            if k == 0:
                raise EOFError("the peer closed the channel")
            got += k

    def _spin_header(self, spin_s: float) -> int:
        """Bytes of the next header read without blocking within ``spin_s`` seconds (0: none came)."""
        deadline = time.perf_counter() + spin_s
        while True:
            try:
                k = self.sock.recv_into(self._header, _HEADER.size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                if time.perf_counter() >= deadline:
                    return 0
                continue
            if k == 0:
                raise EOFError("the peer closed the channel")
            return k

    def recv_bytes(self, into: bytearray | None = None, spin_s: float = 0.0,
                   deadline_s: float | None = None) -> bytearray:
        """The next frame's bytes: in ``into`` when the frame has exactly its length (then ``into`` is
        returned), else in a new buffer.  ``spin_s``: first try for up to that long without blocking
        (keeping this core awake), then block.  ``deadline_s``: the longest wait for the whole frame
        (TimeoutError after it; None: no limit).  A length out of range is a :class:`FrameError`."""
        deadline = None if deadline_s is None else time.monotonic() + deadline_s
        got = self._spin_header(spin_s) if spin_s > 0 else 0
        if got < _HEADER.size:
            self._read_into(memoryview(self._header)[got:], deadline)
        (n,) = _HEADER.unpack(self._header)
        if not 0 <= n <= MAX_FRAME_BYTES:
            raise FrameError(f"a frame length of {n} bytes (expected 0..{MAX_FRAME_BYTES}): the stream is out of step")
        buf = into if into is not None and len(into) == n else bytearray(n)
        self._read_into(memoryview(buf), deadline)
        return buf

    def close(self) -> None:
        self.sock.close()


__all__ = ["MAX_FRAME_BYTES", "SPIN_S", "Channel", "FrameError"]
