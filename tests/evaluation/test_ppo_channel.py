"""The PPO loop's transport to its env helpers (``evaluation/protocols/ppo_channel.py``)."""

from __future__ import annotations

import numpy as np
import pytest


def test_the_helpers_channel_frames_as_multiprocessing_and_reads_into_kept_buffers():
    """``Channel`` frames like ``multiprocessing.connection.Connection`` (either side can be one), reads a
    frame of the kept buffer's length into it and any other into a new one, sends a frame larger than the
    socket's buffer in full, reads a frame that comes after its non-blocking tries (by blocking), and says
    when the peer closed."""
    import socket
    import threading
    import time
    from multiprocessing.connection import Connection

    from autorobotist.evaluation.protocols.ppo_channel import Channel

    a, b = socket.socketpair()
    mine, theirs = Channel(a), Connection(b.detach())
    try:
        mine.send_bytes(b"hello")
        assert theirs.recv_bytes() == b"hello"
        theirs.send_bytes(b"12345")
        kept = bytearray(5)
        assert mine.recv_bytes(kept, spin_s=0.01) is kept and kept == b"12345"  # found while trying
        theirs.send_bytes(b"longer frame")
        other = mine.recv_bytes(kept)
        assert other is not kept and other == b"longer frame" and kept == b"12345"
        late = threading.Timer(0.2, lambda: theirs.send_bytes(b"late!"))
        late.start()
        t0 = time.perf_counter()
        assert mine.recv_bytes(kept, spin_s=0.01) is kept and kept == b"late!"  # tried 10 ms, then blocked
        assert time.perf_counter() - t0 >= 0.15
        late.join()
        big = np.random.default_rng(0).bytes(5_000_000)  # far beyond a socket buffer: written while read
        got: list[bytes] = []
        reader = threading.Thread(target=lambda: got.append(theirs.recv_bytes()))
        reader.start()
        mine.send_bytes(big)
        reader.join(timeout=30)
        assert got == [big]
        theirs.close()
        with pytest.raises(EOFError):  # the peer closed: a read raises, trying or blocking
            mine.recv_bytes(spin_s=0.01)
        with pytest.raises(EOFError):
            mine.recv_bytes()
    finally:
        mine.close()
