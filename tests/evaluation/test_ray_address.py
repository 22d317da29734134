"""Connecting to a Ray cluster is bounded: a URL, an HTTP service on the port, a service that stays silent
or speaks another protocol, or several local instances behind ``auto`` stop with one line at once; a real
head's GCS port passes."""

import contextlib
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

ray = pytest.importorskip("ray")

from autorobotist.evaluation.ray_connect import RayUnavailableError, check_reachable  # noqa: E402

from .ray_cluster_util import local_cluster  # noqa: E402


class _Quiet(BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(200)
        self.end_headers()
        self.wfile.write(b"a dashboard")

    def log_message(self, *args):
        return


def test_a_url_is_refused_at_once():
    t0 = time.monotonic()
    with pytest.raises(RayUnavailableError, match="is a URL"):
        check_reachable("http://127.0.0.1:8265", 15.0)
    assert time.monotonic() - t0 < 1


def test_an_http_service_on_the_port_is_not_ray():
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Quiet)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        t0 = time.monotonic()
        with pytest.raises(RayUnavailableError, match="answers HTTP, not Ray's GCS"):
            check_reachable(f"127.0.0.1:{srv.server_address[1]}", 15.0)
        assert time.monotonic() - t0 < 6
    finally:
        srv.shutdown()
        srv.server_close()


@contextlib.contextmanager
def tcp_service(greeting: bytes | None) -> Iterator[str]:
    """A TCP service on 127.0.0.1 that accepts every connection and sends ``greeting`` (None: says nothing)."""
    srv = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                conn, _ = srv.accept()
                held.append(conn)
                if greeting is not None:
                    conn.sendall(greeting)

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield f"127.0.0.1:{srv.getsockname()[1]}"
    finally:
        srv.close()
        for conn in held:
            conn.close()


def test_a_silent_service_on_the_port_is_not_ray():
    with tcp_service(None) as address:
        t0 = time.monotonic()
        with pytest.raises(RayUnavailableError, match=r"does not answer as Ray's GCS .*no answer in 5 s"):
            check_reachable(address, 15.0)
        assert time.monotonic() - t0 < 8


def test_a_service_speaking_another_protocol_is_not_ray():
    with tcp_service(b"SSH-2.0-OpenSSH_9.2\r\n") as address, \
            pytest.raises(RayUnavailableError, match=r"does not answer as Ray's GCS .*another protocol"):
        check_reachable(address, 15.0)


def test_the_cli_stops_on_a_silent_port_with_one_line_and_exit_2(tmp_path):
    """What a user sees: ``run --executor ray`` at a port that accepts and never answers (Ray itself would
    retry for minutes, printing its own log lines)."""
    with tcp_service(None) as address:
        p = subprocess.run([sys.executable, "-m", "autorobotist", "run", "--task", "Walker-v0", "--method", "ga",
                            "--budget", "2", "--pop-size", "2", "--protocol", "open-loop", "--no-cache",
                            "--executor", "ray", "--ray-address", address, "--out", str(tmp_path / "r")],
                           capture_output=True, text=True, timeout=120)  # a guard against a hang only
    assert p.returncode == 2, p.stdout + p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "does not answer as Ray's GCS" in lines[0], p.stderr


@pytest.mark.slow
def test_a_real_head_passes_quickly():
    with local_cluster(head_cpus=0) as c:
        t0 = time.monotonic()
        check_reachable(c.address, 15.0)
        assert time.monotonic() - t0 < 6


def test_a_local_runtime_that_fails_to_start_is_one_line(monkeypatch):
    """Under load ``ray.init`` can raise a bare ``Exception`` ("... timed out during startup"): it becomes the
    executor's one-line error, not a traceback."""
    import ray

    from autorobotist.evaluation.ray_executor import RayExecutor

    def fail(*args, **kwargs):
        raise Exception("The current node timed out during startup.")

    monkeypatch.setattr(ray, "init", fail)
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    with pytest.raises(RayUnavailableError, match=r"cannot start or reach .*timed out during startup"):
        RayExecutor(workers=1)
