"""Reaching a Ray cluster from the driver: the address checks, Ray's GCS timeout, Ray's own log lines.

- :func:`check_reachable`: before ``ray.init`` joins an address, its port must accept a connection and
  answer as a gRPC server (Ray's GCS) does; a URL, an HTTP service (the dashboard), a silent port or
  another protocol is a :class:`RayUnavailableError` in seconds, not minutes of Ray's own retries.
- :func:`single_local_instance`: ``auto`` must not pick one of several local instances silently.
- :func:`driver_outlives_its_cluster`: Ray's core must not end a driver whose cluster is lost before
  the executor notices and stops the runs with their summary.
- :class:`RayLog`: Ray's messages in the driver go to one file, not to the terminal.

Nothing here imports Ray at module import; the executor (:mod:`autorobotist.evaluation.ray_executor`)
calls these.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
from pathlib import Path
from typing import Any

DRIVER_GCS_RECONNECT_S = 600
"""How long Ray's core lets this driver wait for a lost cluster's GCS before it ends the process
(``RAY_gcs_rpc_server_reconnect_timeout_s``; Ray's default, 60 s, ends it with Ray's own fatal log line
and exit status 1, no summary).  Raised in a driver that joins a cluster, before Ray is imported (a lower
setting in the environment too), so that the executor's own detection (``ray_executor.CLUSTER_LOST_S``)
and the orderly stop after it (tables, ``runs.csv``, the summary line) always come first, however loaded the
machine is: on a busy driver that stop alone can take tens of seconds."""


class RayUnavailableError(ValueError):
    """Ray is not installed, or the cluster cannot be reached."""


H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
"""An HTTP/2 client's connection preface and an empty SETTINGS frame: what a gRPC client sends first."""


def _speaks_http1(sock: socket.socket, timeout_s: float) -> bool:
    """True when the peer answers an HTTP/1.0 request with an HTTP/1 status line."""
    try:
        sock.settimeout(timeout_s)
        sock.sendall(b"GET / HTTP/1.0\r\nHost: ray\r\n\r\n")
        return sock.recv(16).startswith(b"HTTP/1")
    except OSError:
        return False


def _gcs_answer(sock: socket.socket, timeout_s: float) -> str:
    """How the peer answers :data:`H2_PREFACE`: ``"grpc"`` (an HTTP/2 server's SETTINGS frame, as Ray's
    GCS, a gRPC server, sends at once), ``"http1"`` (an HTTP/1 server: a dashboard, a web service),
    ``"silent"`` (nothing within ``timeout_s``, or the connection closed) or ``"other"`` (other bytes)."""
    data = b""
    try:
        sock.settimeout(timeout_s)
        sock.sendall(H2_PREFACE)
        end = time.monotonic() + timeout_s
        while len(data) < 9 and time.monotonic() < end:
            chunk = sock.recv(64)
            if not chunk:
                break
            data += chunk
    except OSError:
        pass
    if data.startswith(b"HTTP/1"):
        return "http1"
    if len(data) >= 4 and data[3] == 0x04:  # frame header: 3 bytes length, 1 byte type (4 = SETTINGS)
        return "grpc"
    return "silent" if not data else "other"


def _probe(host: str, port: int, timeout_s: float) -> str:
    """How the service at ``host:port`` answers: :func:`_gcs_answer`'s word, where ``"other"`` is asked once
    more as an HTTP/1 request on a second connection (an HTTP/1 server may answer the preface without a status
    line), or ``"tls"`` without asking under ``RAY_USE_TLS`` (a TLS GCS answers a handshake, not a bare preface:
    ``ray.init`` checks it). Raises :class:`OSError` when a connection fails."""
    with socket.create_connection((host, port), timeout=timeout_s) as sock:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return "tls"
        answer = _gcs_answer(sock, timeout_s)
    if answer == "other":
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            if _speaks_http1(sock, timeout_s):
                return "http1"
    return answer


def single_local_instance() -> None:
    """:class:`RayUnavailableError` when ``--ray-address auto`` would have to pick one of several Ray
    instances running on this machine (Ray itself would join the latest, silently)."""
    try:
        from ray._private.services import find_gcs_addresses

        found = sorted(find_gcs_addresses())
    except Exception:  # a Ray without the helper: let ray.init decide
        return
    if len(found) > 1:
        raise RayUnavailableError(f"--ray-address auto: {len(found)} Ray instances run on this machine "
                                  f"({', '.join(found)}); give the head's address instead (--ray-address HOST:PORT)")


def check_reachable(address: str, timeout_s: float) -> None:
    """Raise :class:`RayUnavailableError` unless the cluster's GCS port accepts a TCP connection and answers
    as a gRPC server does (:func:`_gcs_answer`): an HTTP/1 service (the dashboard's port 8265), a service
    that stays silent or speaks another protocol, or a URL given where the GCS address belongs would
    otherwise leave ``ray.init`` retrying for minutes."""
    if address.startswith("ray://") or address in ("auto", "local"):
        return
    if "://" in address:
        raise RayUnavailableError(f"--ray-address {address!r} is a URL: give the head's GCS address HOST:PORT "
                                  "(port 6379 by default; the dashboard's http:// address is for `ray job submit`)")
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise RayUnavailableError(f"--ray-address must be auto, local, HOST:PORT or ray://HOST:PORT, got {address!r}")
    deadline = time.monotonic() + timeout_s
    last = ""
    while True:
        try:
            answer = _probe(host, int(port), min(5.0, timeout_s))
            if answer in ("grpc", "tls"):
                return
            if answer == "http1":
                raise RayUnavailableError(
                    f"{address} answers HTTP, not Ray's GCS (the dashboard's port?): give the head's GCS "
                    "address, port 6379 by default (`ray start --head --port`)")
            how = f"no answer in {min(5.0, timeout_s):g} s" if answer == "silent" else "it answers in another protocol"
            raise RayUnavailableError(
                f"{address} accepts connections but does not answer as Ray's GCS (a gRPC server; {how}): "
                "give the head's GCS address, port 6379 by default (`ray start --head --port`)")
        except OSError as exc:
            last = f"{type(exc).__name__}: {exc}"
        if time.monotonic() >= deadline:
            raise RayUnavailableError(
                f"cannot reach the Ray cluster at {address}: no answer on {host}:{port} for {timeout_s:g} s ({last}); "
                "is `ray start --head` running there, and is the port open?")
        time.sleep(1.0)


GCS_RECONNECT_ENV = "RAY_gcs_rpc_server_reconnect_timeout_s"
"""Ray's setting behind :data:`DRIVER_GCS_RECONNECT_S` (read by Ray's core when ``ray.init`` connects)."""


def driver_outlives_its_cluster() -> None:
    """Set :data:`GCS_RECONNECT_ENV` to at least :data:`DRIVER_GCS_RECONNECT_S` in this process for good.

    Ray's core ends a driver whose GCS is gone for that long (a fatal log line, exit 1): a lost cluster
    must be ours to notice and to stop from, with the summary.  Called before Ray is first imported in
    a driver that joins a cluster: Ray's core reads the setting at its import, and the GCS client that
    ``ray.init`` makes first (the one the node table is read through) keeps that value; set later, it reaches only
    the clients made afterwards.  Not for a local runtime (its GCS and workers would inherit it)."""
    old = os.environ.get(GCS_RECONNECT_ENV)
    try:
        current = float(old) if old else 0.0
    except ValueError:
        current = 0.0
    if not current >= DRIVER_GCS_RECONNECT_S:  # unset, lower, or not a number
        os.environ[GCS_RECONNECT_ENV] = str(DRIVER_GCS_RECONNECT_S)


class RayLog(logging.Handler):
    """Ray's own messages in this driver, kept off the terminal and written to one file.

    What it takes: the records of Ray's ``ray`` Python logger (``Connecting to existing Ray cluster
    ...``, Ray's warnings), and the cluster's error messages that Ray's driver prints on its stdout
    from a thread of its own whatever ``log_to_driver`` says (``(raylet) Raylet is terminated ...``
    followed by a state dump of some 40 lines when a node's raylet is killed, ``... has been marked
    dead ...``).  Ray prints those through ``ray._private.worker.print_to_stdstream``, which
    :meth:`install` replaces in this process (and :meth:`uninstall` puts back).  Ray's C++ core logs of
    the driver already go to files in Ray's session folder, not to the terminal.  Messages that come
    before the file is opened (during ``ray.init``) are kept and written when it is.
    """

    MAX_PENDING = 10_000

    def __init__(self) -> None:
        super().__init__()
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        self.path: Path | None = None
        self._file: Any = None
        self._pending: list[str] = []
        self._saved: tuple[list[logging.Handler], bool] | None = None
        self._saved_print: Any = None

    def emit(self, record: logging.LogRecord) -> None:
        with contextlib.suppress(Exception):
            self.write(self.format(record))

    def write(self, text: str) -> None:
        with self.lock:  # type: ignore[union-attr]  # logging.Handler's RLock
            if self._file is None:
                if len(self._pending) < self.MAX_PENDING:
                    self._pending.append(text)
                return
            with contextlib.suppress(OSError, ValueError):
                self._file.write(text.rstrip("\n") + "\n")
                self._file.flush()

    def _print_to_stdstream(self, data: dict[str, Any], ignore_prefix: bool = False) -> None:
        """Ray's ``print_to_stdstream(data, ignore_prefix)``, into this file."""
        pid = data.get("pid", "ray")
        for line in data.get("lines") or ():
            self.write(f"({pid}) {line}")

    def install(self, ray: Any) -> None:
        """Route the ``ray`` logger and Ray's printed cluster messages here (before ``ray.init``)."""
        logger = logging.getLogger("ray")
        self._saved = (list(logger.handlers), logger.propagate)
        logger.handlers = [self]
        logger.propagate = False
        with contextlib.suppress(Exception):  # private; without it those messages stay on stdout
            worker = ray._private.worker
            self._saved_print = worker.print_to_stdstream
            worker.print_to_stdstream = self._print_to_stdstream

    def open(self, path: Path) -> None:
        """Write to ``path`` (appended; its folder made), the messages kept so far first."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with self.lock:  # type: ignore[union-attr]
            self._file = open(path, "a", encoding="utf-8")  # noqa: SIM115  (closed by uninstall)
            self.path = path
            pending, self._pending = self._pending, []
        for text in pending:
            self.write(text)

    def uninstall(self, ray: Any) -> None:
        """Give the ``ray`` logger and Ray's printer back; close the file."""
        logger = logging.getLogger("ray")
        if self._saved is not None and self in logger.handlers:
            logger.handlers, logger.propagate = self._saved
        self._saved = None
        with contextlib.suppress(Exception):
            worker = ray._private.worker
            if self._saved_print is not None and worker.print_to_stdstream == self._print_to_stdstream:
                worker.print_to_stdstream = self._saved_print
        with self.lock:  # type: ignore[union-attr]
            if self._file is not None:
                with contextlib.suppress(OSError):
                    self._file.close()
                self._file = None


def default_ray_log(ray: Any) -> Path:
    """Where Ray's messages go when no ``ray_log`` is given: Ray's own log folder of this session."""
    try:
        logs = Path(ray._private.worker._global_node.get_logs_dir_path())
    except Exception:  # no session folder known: the temp folder
        import tempfile

        logs = Path(tempfile.gettempdir())
    return logs / f"autorobotist-driver-{os.getpid()}.log"
