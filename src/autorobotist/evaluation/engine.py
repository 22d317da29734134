"""The evaluation engine: ``evaluate(jobs) -> results`` over a pluggable executor, with a cache.

Executors
- ``InlineExecutor``: in the calling process (tests, debugging).  A Python exception in a job is
  recorded as that job's error; a hard crash (segfault) would take the caller down, so use the pool
  for anything untrusted.
- ``PoolExecutor``: N long-lived worker processes (default: all cores).  A worker that raises,
  segfaults, is killed, or runs past the per-job timeout yields an error result for *its* job only;
  it is replaced and the other jobs continue.

Retry policy (the same for the pool and the Ray executor): a Python exception in the evaluation
and a timeout are the body's result at once; a worker process that *dies* during the evaluation
(segfault, ``os._exit``, killed) gets the job again in a fresh worker, up to
:data:`CRASH_ATTEMPTS` runs in all (a worker killed once from outside loses nothing; a body that
always crashes its worker costs ``CRASH_ATTEMPTS`` runs on both executors).  An evaluation whose own
machinery failed (:class:`~autorobotist.evaluation.types.InfrastructureError`: a PPO env helper died,
hung or went out of step; its result is marked ``infrastructure``) counts as such a death: the pool and
the inline executor run it again under the same policy.  The Ray executor retries infrastructure
failures (a lost node, a broken node, a failed helper) elsewhere without counting them.

Results stream back in completion order (:meth:`Executor.run`), so a caller can persist each one
as soon as it exists; :func:`evaluate` returns them in job order.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing as mp
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

from autorobotist.evaluation.cache import EvalCache
from autorobotist.evaluation.types import EvalJob, EvalResult
from autorobotist.evaluation.worker import run_job, worker_main

CRASH_ATTEMPTS = 2
"""Runs of a job whose worker process dies during it, before the death is the job's error result."""


class Executor:
    """Runs jobs; yields ``(index, result)`` pairs in completion order."""

    name = "executor"
    workers = 1
    cores_per_eval = 1
    """Cores each evaluation may use (:attr:`EvalJob.cores` of the jobs it runs)."""

    def run(self, jobs: Sequence[EvalJob]) -> Iterator[tuple[int, EvalResult]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release resources (worker processes). Safe to call twice."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def with_cores(job: EvalJob, cores: int) -> EvalJob:
    """``job`` with ``cores`` cores per evaluation (unless the job already asks for more than one)."""
    return dataclasses.replace(job, cores=cores) if cores > 1 and job.cores == 1 else job


MAX_CORES_PER_EVAL = 256
"""The most cores one evaluation may ask for (the one bound: executors, the CLI, experiment configs)."""


def check_cores(cores: object) -> int:
    """Cores per evaluation: an integer 1..:data:`MAX_CORES_PER_EVAL`, or a one-line ValueError naming the setting."""
    if isinstance(cores, bool) or not isinstance(cores, int) or not 1 <= cores <= MAX_CORES_PER_EVAL:
        raise ValueError(f"cores per evaluation must be an integer in 1..{MAX_CORES_PER_EVAL}, got {cores!r}")
    return cores


def oversubscription_note(workers: int, cores_per_eval: int, cpus: int | None = None) -> str | None:
    """The one-line warning when ``workers`` evaluations of ``cores_per_eval`` cores each need more cores than
    the machine's ``cpus`` (default: this machine's); None when they fit."""
    cpus = cpus or os.cpu_count() or 1
    need = workers * cores_per_eval
    if need <= cpus:
        return None
    return (f"WARNING: {workers} worker{'s' if workers != 1 else ''} × {cores_per_eval} cores per evaluation = {need} "
            f"cores, more than this machine's {cpus} CPUs: the evaluations share the cores (slower; the same results)")


def single_core_note(jobs: Sequence[EvalJob], cores_per_eval: int, workers: int,
                     cpus: int | None = None) -> str | None:
    """The one-line warning when an executor gives each evaluation ``cores_per_eval`` > 1 cores but no job's
    protocol uses more than one (:data:`~autorobotist.evaluation.protocols.MULTI_CORE`); None otherwise."""
    if cores_per_eval <= 1 or not jobs:
        return None
    from autorobotist.evaluation.protocols import MULTI_CORE

    names = sorted({j.protocol for j in jobs})
    if any(n in MULTI_CORE for n in names):
        return None
    cpus = cpus or os.cpu_count() or 1
    return (f"WARNING: protocol {', '.join(repr(n) for n in names)} evaluates on one core: with {cores_per_eval} cores "
            f"per evaluation, {cores_per_eval - 1} of each evaluation's cores stay idle ({workers} at once on {cpus} "
            f"CPUs, where 1 core per evaluation runs up to {cpus})")


def _warn(msg: str | None) -> None:
    if msg:
        print(msg, file=sys.stderr, flush=True)


class InlineExecutor(Executor):
    """Evaluate jobs one after another in this process."""

    name = "inline"
    _noted = False  # the single-core note is printed once (a subclass need not call __init__)

    def __init__(self, cores_per_eval: int = 1) -> None:
        self.cores_per_eval = check_cores(cores_per_eval)
        self._noted = False

    def run(self, jobs: Sequence[EvalJob]) -> Iterator[tuple[int, EvalResult]]:
        if not self._noted and jobs:
            self._noted = True
            _warn(single_core_note(jobs, self.cores_per_eval, 1))
        for i, job in enumerate(jobs):
            job = with_cores(job, self.cores_per_eval)
            attempts = 1
            result = run_job(job)
            while result.infrastructure:  # a failure of the machinery: again, under the crash policy
                if attempts >= CRASH_ATTEMPTS:
                    result = gave_up(result, attempts)
                    break
                attempts += 1
                result = run_job(job)
            yield i, result


def gave_up(result: EvalResult, attempts: int) -> EvalResult:
    """The body's error result for a job whose machinery failed on all ``attempts`` runs (``result``: the last)."""
    return EvalResult(result.job, None, f"{result.error} (on all {attempts} attempts)", result.wall_s,
                      details={**result.details, "attempts": attempts})


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


@dataclass
class _Worker:
    proc: mp.process.BaseProcess
    conn: object
    job_index: int | None = None
    started: float = 0.0
    ready: bool = False
    """Set up (EvoGym and torch imported): a job's time limit counts from then, not from the spawn."""


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker now, if it is not running: the first spawned process starts
    it, and its start *unblocks* SIGINT in the starting thread on the way out
    (``resource_tracker.ensure_running``), so inside :func:`_child_without_ctrl_c` the first worker would be
    spawned with SIGINT deliverable (a Ctrl-C then is a traceback in a worker still importing)."""
    with contextlib.suppress(Exception):  # no resource tracker on this platform: nothing to start
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()


@contextlib.contextmanager
def _child_without_ctrl_c() -> Iterator[None]:
    """Start a worker inside this block: a Ctrl-C reaching the whole process group during its start
    prints no traceback in it (the parent stops the pool), does not cut the start in half, and is not
    lost here.

    * This thread blocks SIGINT for the duration, and the child inherits the signal mask: SIGINT stays
      blocked in it until its first line ignores it (``worker._tie_to_parent``).
    * This process records a SIGINT that arrives meanwhile (any thread may receive it) instead of
      raising mid-start, and re-raises it once the start is over, to the handler it had before
      (KeyboardInterrupt, as usual).
    (Ignoring SIGINT here instead, which the child would inherit too, loses a Ctrl-C that lands in
    the window: the kernel hands it to one of this process's threads, which drops it.)"""
    caught: list[int] = []
    previous = None
    with contextlib.suppress(ValueError):  # not the main thread: the main thread gets it as usual
        previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if hasattr(signal, "pthread_sigmask") else None
    try:
        yield
    finally:
        if old_mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if caught:
        signal.raise_signal(signal.SIGINT)


class PoolExecutor(Executor):
    """A local pool of ``workers`` processes with per-job ``timeout_s`` (None = no limit).

    Workers are started with the ``spawn`` method (no inherited simulator or torch state) and reused
    across calls to :meth:`run`; each evaluation may use ``cores_per_eval`` cores (PPO steps its
    training envs on them), and the default number of workers is the machine's cores divided by
    that.  Sizes count cores: ``workers × cores_per_eval`` over the machine's CPUs (with
    ``cores_per_eval`` > 1) is a one-line warning on stderr (:func:`oversubscription_note`), and so is a
    first batch whose protocol uses one core while each evaluation holds several (:func:`single_core_note`).
    A dead or timed-out worker is replaced.  ``timeout_s`` counts from when
    the worker is set up (it reports ``ready``), so a slow start on a loaded machine is not a timeout.
    """

    name = "pool"

    def __init__(self, workers: int | None = None, timeout_s: float | None = None, cores_per_eval: int = 1):
        self.cores_per_eval = check_cores(cores_per_eval)
        # slots packed so that workers × cores per evaluation fits the machine
        n = workers if workers is not None else max(1, (os.cpu_count() or 1) // self.cores_per_eval)
        if n < 1:
            raise ValueError(f"a pool needs at least 1 worker, got {n}")
        self.workers = n
        self.timeout_s = timeout_s
        self._ctx = mp.get_context("spawn")
        self._pool: list[_Worker] = []
        self._noted = False
        """Whether :meth:`run` has checked its jobs' protocols against the cores per evaluation."""
        if self.cores_per_eval > 1:  # one core per evaluation: the command line's --workers warning says it
            _warn(oversubscription_note(n, self.cores_per_eval))

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=worker_main, args=(child,), daemon=True)
        _start_resource_tracker()  # before SIGINT is blocked: its own start would unblock it
        try:
            with _child_without_ctrl_c():
                proc.start()
        except BaseException:  # a Ctrl-C delivered as the start ends: no half-owned worker is left
            if proc.pid is not None:
                proc.kill()
                proc.join(timeout=5)
            parent.close()
            raise
        finally:
            child.close()
        return _Worker(proc, parent)

    def _kill(self, w: _Worker) -> None:
        if w.proc.is_alive():
            w.proc.kill()
        w.proc.join(timeout=5)
        with contextlib.suppress(OSError):
            w.conn.close()  # type: ignore[attr-defined]

    def run(self, jobs: Sequence[EvalJob]) -> Iterator[tuple[int, EvalResult]]:
        from multiprocessing.connection import wait

        if not self._noted and jobs:
            self._noted = True
            _warn(single_core_note(jobs, self.cores_per_eval, self.workers))
        while len(self._pool) < min(self.workers, max(1, len(jobs))):
            self._pool.append(self._spawn())
        pending: deque[int] = deque(range(len(jobs)))
        remaining = len(jobs)
        deaths: dict[int, int] = {}
        try:
            while remaining:
                for w in self._pool:
                    if w.job_index is None and pending:
                        i = pending.popleft()
                        w.job_index, w.started = i, time.perf_counter()
                        w.conn.send((i, with_cores(jobs[i], self.cores_per_eval)))  # type: ignore[attr-defined]
                busy = [w for w in self._pool if w.job_index is not None]
                ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.5)
                now = time.perf_counter()
                for k, w in enumerate(list(self._pool)):
                    if w.job_index is None:
                        continue
                    i = w.job_index
                    result: EvalResult | None = None
                    replace = False
                    if w.conn in ready:
                        try:
                            tag, result = w.conn.recv()  # type: ignore[attr-defined]
                        except (EOFError, OSError):
                            tag, result = None, None
                        if tag == "ready":  # set up: the job's clock starts now
                            w.ready, w.started, result = True, now, None
                            continue
                        if result is not None and result.infrastructure:  # the machinery's failure: a death
                            deaths[i] = deaths.get(i, 0) + 1
                            w.job_index = None  # the worker itself is fine (its failed helpers are gone)
                            if deaths[i] < CRASH_ATTEMPTS:
                                pending.appendleft(i)
                                continue
                            result = gave_up(result, deaths[i])
                    if result is None and (w.proc.sentinel in ready or not w.proc.is_alive()):
                        w.proc.join(timeout=1)
                        code = w.proc.exitcode
                        why = _signal_name(code) if code is not None and code < 0 else f"exit code {code}"
                        deaths[i] = deaths.get(i, 0) + 1
                        if deaths[i] < CRASH_ATTEMPTS:  # again, in a fresh worker (CRASH_ATTEMPTS policy)
                            self._kill(w)
                            self._pool[k] = self._spawn()
                            pending.appendleft(i)
                            continue
                        result = EvalResult(jobs[i], None, f"worker process died ({why}) on all {deaths[i]} attempts",
                                            now - w.started, details={"attempts": deaths[i]})
                        replace = True
                    elif (result is None and self.timeout_s is not None and w.ready
                          and now - w.started > self.timeout_s):
                        result = EvalResult(
                            jobs[i], None, f"timeout: evaluation exceeded {self.timeout_s:g} s", now - w.started
                        )
                        replace = True
                    if result is None:
                        continue
                    if replace:
                        self._kill(w)
                        self._pool[k] = self._spawn()
                    else:
                        w.job_index = None
                    remaining -= 1
                    yield i, result
        except BaseException:
            # The caller stopped early (or was interrupted): in-flight jobs are abandoned.
            self.close()
            raise

    def close(self) -> None:
        for w in self._pool:
            try:
                if w.job_index is None and w.proc.is_alive():
                    w.conn.send(None)  # type: ignore[attr-defined]
            except OSError:
                pass
        for w in self._pool:
            w.proc.join(timeout=2)
            self._kill(w)
        self._pool = []


def evaluate_iter(
    jobs: Iterable[EvalJob],
    executor: Executor | None = None,
    cache: EvalCache | None = None,
) -> Iterator[tuple[int, EvalResult]]:
    """Yield ``(job_index, result)`` in completion order; cache hits first, marked ``cached``.

    Successful results are written to ``cache`` as they arrive; failures are never cached.
    """
    jobs = list(jobs)
    executor = executor or InlineExecutor()
    todo: list[int] = []
    for i, job in enumerate(jobs):
        hit = cache.get(job) if cache is not None else None
        if hit is not None:
            yield i, hit
        else:
            todo.append(i)
    if not todo:
        return
    for k, result in executor.run([jobs[i] for i in todo]):
        if cache is not None and result.ok:
            cache.put(result)
        yield todo[k], result


def evaluate(
    jobs: Iterable[EvalJob],
    executor: Executor | None = None,
    cache: EvalCache | None = None,
) -> list[EvalResult]:
    """Evaluate every job and return results in job order (see :func:`evaluate_iter`)."""
    jobs = list(jobs)
    out: list[EvalResult | None] = [None] * len(jobs)
    for i, r in evaluate_iter(jobs, executor, cache):
        out[i] = r
    return [r for r in out if r is not None]
