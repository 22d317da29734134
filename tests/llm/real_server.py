"""A real OpenAI-compatible server for the ``real_llm`` tests: llama-cpp-python's server on a tiny model.

:class:`LlamaServer` starts ``python -m llama_cpp.server`` on a GGUF file (``tiny_gguf``) in its own
process group, on a free loopback port, with a small context; llama-cpp-python decodes one request at
a time (its server holds one lock around the model: one slot; by default a request that waits for
the lock ends the stream in progress, ``--interrupt_requests``).  :meth:`LlamaServer.start` waits until
``GET /v1/models`` answers (bounded: a server that exits or stays silent fails the test with the tail
of its log); :meth:`LlamaServer.stop` ends that process alone, by its pid.  :func:`require_llama_cpp`
skips a test, with the reason, where ``llama-cpp-python[server]`` or ``gguf`` is not installed
(``make test-llm`` installs them).
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

try:  # the HTTP client the installed openai package brings: httpx2 (openai 3) or httpx (openai 1-2)
    import httpx2 as httpx
except ImportError:  # pragma: no cover
    import httpx

#: The id the server lists for the model (``--model_alias``).
MODEL_ALIAS = "tiny-llama"
#: The server's context, in tokens (``--n_ctx``).
N_CTX = 2048
#: Seconds a start may take before the test fails (model load is well under a second; imports take a few).
START_TIMEOUT_S = 90.0
_NEEDED = ("llama_cpp", "gguf", "uvicorn", "fastapi", "sse_starlette", "starlette_context", "pydantic_settings")


def require_llama_cpp() -> None:
    """Skip the calling test where the server or the GGUF writer cannot be imported."""
    missing = [m for m in _NEEDED if importlib.util.find_spec(m) is None]
    if missing:
        pytest.skip(f"llama-cpp-python[server] and gguf are not installed (missing: {', '.join(missing)}); "
                    "`make test-llm` installs them and runs these tests")


def free_port() -> int:
    """A loopback TCP port nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LlamaServer:
    """One ``llama_cpp.server`` process serving ``model`` as :data:`MODEL_ALIAS` on 127.0.0.1."""

    def __init__(self, model: Path, log_dir: Path, *, n_ctx: int = N_CTX, port: int | None = None,
                 extra_args: tuple[str, ...] = ()) -> None:
        self.model = Path(model)
        self.extra_args = tuple(extra_args)
        self.log_dir = Path(log_dir)
        self.n_ctx = n_ctx
        self.port = port or free_port()
        self.proc: subprocess.Popen[bytes] | None = None
        self.log_path = self.log_dir / f"llama-server-{self.port}.log"
        self.starts = 0

    @property
    def root(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def base_url(self) -> str:
        """The OpenAI base URL (what ``OPENAI_BASE_URL`` is set to)."""
        return f"{self.root}/v1"

    def command(self) -> list[str]:
        return [sys.executable, "-m", "llama_cpp.server", "--model", str(self.model),
                "--model_alias", MODEL_ALIAS, "--n_ctx", str(self.n_ctx), "--n_threads", "1",
                "--n_batch", "512", "--host", "127.0.0.1", "--port", str(self.port), *self.extra_args]

    def _env(self) -> dict[str, str]:
        # llama-cpp-python's settings also read environment variables named like its flags (MODEL, PORT,
        # N_CTX, ...): the server gets a small environment of its own so none of the caller's leaks in.
        keep = ("PATH", "HOME", "TMPDIR", "LANG", "LC_ALL", "SYSTEMROOT")
        env = {k: os.environ[k] for k in keep if k in os.environ}
        env.update(OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1", NO_PROXY="127.0.0.1,localhost")
        return env

    def start(self, timeout_s: float = START_TIMEOUT_S) -> LlamaServer:
        """Start the process and return once ``/v1/models`` answers 200 (else fail the test)."""
        if self.proc is not None and self.proc.poll() is None:
            raise RuntimeError(f"llama server on port {self.port} is already running (pid {self.proc.pid})")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab")  # noqa: SIM115 (the child holds it; closed below)
        try:
            self.proc = subprocess.Popen(self.command(), stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT, env=self._env(), start_new_session=True)
        finally:
            log.close()
        self.starts += 1
        deadline = time.monotonic() + timeout_s
        with httpx.Client(timeout=2.0, trust_env=False) as c:
            while True:
                code = self.proc.poll()
                if code is not None:
                    pytest.fail(f"llama server exited with code {code} before answering; log:\n{self.log_tail()}")
                try:
                    if c.get(f"{self.base_url}/models").status_code == 200:
                        return self
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    self.stop()
                    pytest.fail(f"llama server did not answer GET /v1/models within {timeout_s:g} s; log:\n"
                                f"{self.log_tail()}")
                time.sleep(0.2)

    def kill(self) -> None:
        """SIGKILL the server (a crash as the client sees it) and reap it."""
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM the server, SIGKILL it after 10 s, and reap it; only this process, by its pid."""
        if self.proc is None or self.proc.poll() is not None:
            return
        os.kill(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.kill()

    def log_tail(self, n: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except OSError:
            return "(no log)"
