"""Connecting to a Ray cluster is bounded: a URL, an HTTP service on the port, or several local instances
behind ``auto`` stop with one line at once; a real head's GCS port passes."""

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

ray = pytest.importorskip("ray")

from autorobotist.evaluation.ray_executor import RayUnavailableError, _check_reachable  # noqa: E402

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
        _check_reachable("http://127.0.0.1:8265", 15.0)
    assert time.monotonic() - t0 < 1


def test_an_http_service_on_the_port_is_not_ray():
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Quiet)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        t0 = time.monotonic()
        with pytest.raises(RayUnavailableError, match="answers HTTP, not Ray's GCS"):
            _check_reachable(f"127.0.0.1:{srv.server_address[1]}", 15.0)
        assert time.monotonic() - t0 < 6
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.mark.slow
def test_a_real_head_passes_quickly():
    with local_cluster(head_cpus=0) as c:
        t0 = time.monotonic()
        _check_reachable(c.address, 15.0)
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
