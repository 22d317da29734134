"""Code that runs inside an evaluation worker (or in-process): one job in, one result out."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
import time
import traceback
import warnings

from autorobotist.evaluation.types import EvalJob, EvalResult, InfrastructureError


def limit_threads() -> None:
    """One BLAS/torch thread per evaluation: workers are the unit of parallelism."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def run_job(job: EvalJob) -> EvalResult:
    """Evaluate one job, turning any Python exception into an error result (never fitness 0.0); an
    :class:`~autorobotist.evaluation.types.InfrastructureError` gives one marked ``infrastructure``, which
    the executors run again."""
    from autorobotist.design.validity import check
    from autorobotist.evaluation.protocols import make_protocol

    t0 = time.perf_counter()
    violations = check(job.body, job.size)
    if violations:
        return EvalResult(job, None, "invalid body: " + "; ".join(map(str, violations)), 0.0)
    try:
        protocol = make_protocol(job.protocol, job.protocol_params)
        protocol.cores = job.cores
        outcome = protocol.evaluate(job.body, job.task, job.size, job.seed)
        fitness = float(outcome.fitness)
        if fitness != fitness or fitness in (float("inf"), float("-inf")):
            return EvalResult(job, None, f"protocol returned a non-finite fitness ({fitness})",
                              time.perf_counter() - t0, details=dict(outcome.details))
        details = dict(outcome.details)
        details.setdefault("env_steps", outcome.env_steps)
        return EvalResult(job, fitness, None, time.perf_counter() - t0, details=details,
                          artifacts=dict(outcome.artifacts))
    except Exception as exc:
        tb = traceback.format_exc(limit=6)
        return EvalResult(job, None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0,
                          details={"traceback": tb}, infrastructure=isinstance(exc, InfrastructureError))


class _QuietStdout(io.TextIOBase):
    """Drops EvoGym's per-episode chatter ("SIMULATION UNSTABLE...", the version banner) from a
    worker's stdout; everything else passes through.  Instability is part of the episode return."""

    _DROP = ("SIMULATION UNSTABLE", "Using Evolution Gym Simulator")
    drops_simulator_chatter = True
    """Said to whoever starts a process from here (a PPO env helper's output then goes nowhere)."""

    def __init__(self, inner):
        self.inner = inner

    def write(self, text: str) -> int:
        if not any(d in text for d in self._DROP):
            self.inner.write(text)
        return len(text)

    def flush(self) -> None:
        self.inner.flush()


def prepare_worker() -> None:
    """Quiet, single-threaded evaluation process: import EvoGym once, silence harmless warnings."""
    limit_threads()
    warnings.filterwarnings("ignore", message=".*is out of date")
    warnings.filterwarnings("ignore", message="pkg_resources is deprecated")
    sys.stdout = _QuietStdout(sys.stdout)
    silence_simulator_banner()


_banner_silenced = False


def silence_simulator_banner() -> None:
    """Keep EvoGym's version banner off stdout (once per process; in-process evaluation and rollouts
    call it too, so ``evaluate --inline --json`` prints nothing but the JSON).

    EvoGym's C++ core prints "Using Evolution Gym Simulator ..." straight to file descriptor 1 when the
    first simulation of a process is built: build a tiny one with fd 1 pointed at /dev/null.
    """
    global _banner_silenced
    if _banner_silenced:
        return
    _banner_silenced = True
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        with contextlib.suppress(Exception):
            from autorobotist.design.samples import sample
            from autorobotist.tasks.envs import make_env

            make_env("Walker-v0", 5, sample("block")).close()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _tie_to_parent() -> None:
    """Ignore Ctrl-C (the parent stops the pool; no worker tracebacks) and, on Linux, die with the parent
    (a parent killed by SIGTERM or SIGKILL leaves no orphan computing)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # the pool starts workers with SIGINT blocked: ignored now
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            if os.getppid() == 1:  # the parent died before the call
                os._exit(1)


def worker_main(conn) -> None:  # pragma: no cover - runs in a child process
    """Loop of a pool worker: say ``("ready", None)`` once set up, then receive jobs over ``conn``, send
    results back, exit on None."""
    _tie_to_parent()
    prepare_worker()
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        slot, job = msg
        conn.send((slot, run_job(job)))
