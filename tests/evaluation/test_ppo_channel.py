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


def test_a_frame_length_out_of_range_is_refused_before_anything_is_allocated():
    """A negative length, or one over ``MAX_FRAME_BYTES`` (2**31 - 1 would allocate 2 GB), is a
    ``FrameError``; a sender refuses such a frame and sends nothing."""
    import socket
    import struct

    from autorobotist.evaluation.protocols import ppo_channel
    from autorobotist.evaluation.protocols.ppo_channel import Channel, FrameError

    a, b = socket.socketpair()
    mine, theirs = Channel(a), Channel(b)
    try:
        for n in (-1, 2**31 - 1, ppo_channel.MAX_FRAME_BYTES + 1):
            b.sendall(struct.pack("!i", n))
            with pytest.raises(FrameError, match=f"frame length of {n} bytes"):
                mine.recv_bytes(spin_s=0.001)
        ppo_channel.MAX_FRAME_BYTES, cap = 8, ppo_channel.MAX_FRAME_BYTES
        try:
            with pytest.raises(ValueError, match="over the channel's limit of 8 bytes"):
                theirs.send_bytes(b"123456789")
            theirs.send_bytes(b"12345678")
        finally:
            ppo_channel.MAX_FRAME_BYTES = cap
        assert mine.recv_bytes() == b"12345678"  # the refused frame left nothing on the wire
    finally:
        mine.close()
        theirs.close()


def test_a_read_with_a_deadline_ends_when_the_peer_says_nothing_or_stops_mid_frame():
    """A silent peer, and one that sent a header and part of its frame, raise TimeoutError at the deadline;
    without a deadline, or within it, a read is as before."""
    import socket
    import struct

    from autorobotist.evaluation.protocols.ppo_channel import Channel

    a, b = socket.socketpair()
    mine = Channel(a)
    try:
        with pytest.raises(TimeoutError):
            mine.recv_bytes(spin_s=0.001, deadline_s=0.05)
        b.sendall(struct.pack("!i", 100) + b"x" * 10)  # 90 bytes never come
        with pytest.raises(TimeoutError):
            mine.recv_bytes(deadline_s=0.05)
        c, d = socket.socketpair()
        other = Channel(c)
        try:
            d.sendall(struct.pack("!i", 3) + b"abc")
            assert other.recv_bytes(deadline_s=30) == b"abc"
            d.close()
            with pytest.raises(EOFError):
                other.recv_bytes(deadline_s=30)
        finally:
            other.close()
    finally:
        mine.close()
        b.close()
