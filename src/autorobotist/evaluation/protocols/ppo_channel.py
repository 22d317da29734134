"""The transport between the PPO loop and its env helpers (:mod:`.ppo_envs`): frames on one end of a socket pair.

A frame is what :class:`multiprocessing.connection.Connection` sends (a 4-byte big-endian length, then the
bytes), so either end can be a ``Connection``; :class:`Channel` writes a frame with one ``sendmsg`` and reads
one into a caller's buffer with two ``recv_into``, through a poll object made once.  The two processes step
in lock-step about every millisecond, so each side polls for up to :data:`SPIN_S` before its read blocks
(:func:`wait`): a process that sleeps for every reply pays a wake-up and cold caches on every step.
"""

from __future__ import annotations

import select
import socket
import struct
import time

SPIN_S = 0.002
"""How long a side polls its socket before blocking on it (seconds): covers the learner's per-step
inference between two steps; a longer wait (the PPO update) blocks."""

_HEADER = struct.Struct("!i")


class Channel:
    """One end of a socket pair carrying frames as :class:`multiprocessing.connection.Connection` frames
    them (a 4-byte big-endian length, then the bytes), with a poll object made once and reads into a
    caller's buffer: a step's frame costs two ``recv_into`` and one ``sendmsg``, no Python framing
    loops.  A closed peer raises EOFError on a read, OSError on a write."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._poller = select.poll()
        self._poller.register(sock.fileno(), select.POLLIN)
        self._header = bytearray(_HEADER.size)

    def poll(self) -> bool:
        """Whether a read would not block (data, or the peer closed)."""
        return bool(self._poller.poll(0))

    def send_bytes(self, data: bytes | bytearray | memoryview) -> None:
        header = _HEADER.pack(len(data))
        sent = self.sock.sendmsg([header, data])
        if sent < len(header) + len(data):  # a large frame the socket took in part: the rest in full
            self.sock.sendall((header + bytes(data))[sent:])

    def _read_into(self, view: memoryview) -> None:
        got, n = 0, len(view)
        while got < n:
            k = self.sock.recv_into(view[got:], n - got)
            if k == 0:
                raise EOFError("the peer closed the channel")
            got += k

    def recv_bytes(self, into: bytearray | None = None) -> bytearray:
        """The next frame's bytes: in ``into`` when the frame has exactly its length (then ``into`` is
        returned), else in a new buffer."""
        self._read_into(memoryview(self._header))
        (n,) = _HEADER.unpack(self._header)
        buf = into if into is not None and len(into) == n else bytearray(n)
        self._read_into(memoryview(buf))
        return buf

    def close(self) -> None:
        self.sock.close()


def wait(conn: Channel, spin_s: float = SPIN_S) -> None:
    """Poll ``conn`` for up to ``spin_s`` (keeping this core awake), then return; the caller's read blocks."""
    if conn.poll():
        return
    deadline = time.perf_counter() + spin_s
    while time.perf_counter() < deadline:
        if conn.poll():
            return


__all__ = ["SPIN_S", "Channel", "wait"]
