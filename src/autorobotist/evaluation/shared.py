"""Several runs in flight at once, sharing one set of evaluation workers.

Why: a run evaluates one generation (25 bodies) at a time and waits for the slowest before it
proposes the next, so a single run leaves workers idle at every generation boundary and can never
use more than 25 of a cluster's 64 cores.  Running K runs concurrently against one shared set of
workers keeps every worker busy as long as some run has a body waiting.

Design
- :class:`SharedExecutor` owns the workers and a FIFO queue of ``(ticket, index, job)`` entries.
  It runs one *slot thread* per worker.  A slot thread takes the next queued job, evaluates it on
  *its* executor with the ordinary batch interface (``executor.run([job])``) and hands the result to
  the job's ticket.  A slot is busy exactly while one job is evaluated, so all ``slots`` workers are
  kept busy whenever at least ``slots`` jobs are queued, across all runs.
- Which executor a slot drives:
  - ``pool``: every slot owns a private one-process :class:`~autorobotist.evaluation.engine.PoolExecutor`,
    created and driven only by that slot's thread.  ``PoolExecutor`` is not thread-safe; here each
    instance has exactly one driving thread, and a crash, segfault or timeout replaces only that
    slot's worker process (the pool's crash isolation is unchanged).
  - ``ray``: one :class:`~autorobotist.evaluation.ray_executor.RayExecutor` shared by all slots
    (it is thread-safe: every ``run`` call keeps its own in-flight set); ``slots`` = the cluster's
    CPUs / ``cpus_per_task`` unless ``workers`` says otherwise.
  - ``inline``: every slot owns an ``InlineExecutor`` (threads in this process; for tests).
  - any other executor: pass ``make_slot`` (a factory, one executor per slot) or a ``shared``
    executor whose ``thread_safe`` attribute is true.
- Before taking jobs every slot runs one instant ``debug`` evaluation (``warm_up``), so worker
  processes have started and imported the evaluation code before the first real job: start-up then
  counts neither against a job's timeout nor in :meth:`SharedExecutor.utilisation`.
- Each run gets a proxy from :meth:`SharedExecutor.executor`: an ordinary
  :class:`~autorobotist.evaluation.engine.Executor` whose ``run(jobs)`` enqueues the jobs under a new
  ticket and yields that ticket's results, ``(index, result)`` in completion order, as they arrive.
  The run's loop thread (``start_run`` / ``resume_run`` with ``executor=proxy``) is unchanged: it
  sees an executor like any other and persists each result as it comes.  If the loop stops early,
  the ticket is cancelled and its queued jobs are skipped.
- :func:`autorobotist.experiment.scheduler.run_tasks` runs one thread per run against it.
- A failure of an executor itself (an exception out of ``run``, e.g. the Ray cluster became
  unreachable, as opposed to a failed evaluation, which is an error result) aborts the shared
  executor too, with the reason in :attr:`SharedExecutor.failure`: recording every queued job as a
  failed evaluation would spend the runs' budgets on nothing.
- Interrupting (Ctrl-C) aborts the shared executor: queued jobs are dropped, every waiting proxy
  raises :class:`ExecutorClosedError` in its run thread, the runs stop between two store
  transactions (resumable, like after ``kill -9``) and the interrupt is re-raised.

Results never cross runs: a ticket belongs to one proxy call, and each queued entry carries its
ticket.  Cache hits are served by the run's own ``evaluate_iter`` before anything is queued.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from autorobotist.evaluation.engine import Executor, InlineExecutor, PoolExecutor, check_cores
from autorobotist.evaluation.types import EvalJob, EvalResult

_STOP = object()


class ExecutorClosedError(RuntimeError):
    """The shared executor was closed or aborted while a run was waiting for results."""


class _Ticket:
    """One proxy ``run`` call: its results queue and whether its caller still wants them."""

    def __init__(self, n: int, label: str):
        self.n = n
        self.label = label
        self.results: queue.Queue[Any] = queue.Queue()
        self.cancelled = False


@dataclass
class SlotStats:
    """What the slot threads measured (seconds are wall-clock in the driver)."""

    jobs: int = 0
    """Jobs evaluated."""
    busy_s: float = 0.0
    """Time slots spent inside ``executor.run([job])`` (evaluation + transfer overhead)."""
    eval_s: float = 0.0
    """Sum of the results' ``wall_s`` (time inside the evaluation itself)."""
    first_job: float | None = None
    """``time.perf_counter()`` when the first job started."""
    last_result: float | None = None
    """``time.perf_counter()`` when the latest result arrived."""
    per_label: dict[str, int] = field(default_factory=dict)
    """Jobs evaluated per proxy label (run)."""


class SharedExecutor:
    """Workers shared by several runs; see the module docstring.

    Build with :meth:`create` (``pool`` / ``ray`` / ``inline``) or directly with ``make_slot`` (one
    executor per slot, each driven by one thread) or ``shared`` (one thread-safe executor).
    """

    def __init__(self, slots: int, make_slot: Callable[[], Executor] | None = None,
                 shared: Executor | None = None, name: str = "shared", warm_up: bool = True):
        if slots < 1:
            raise ValueError(f"a shared executor needs at least 1 slot, got {slots}")
        if (make_slot is None) == (shared is None):
            raise ValueError("pass exactly one of make_slot (one executor per slot) or shared")
        if shared is not None and not getattr(shared, "thread_safe", False):
            raise ValueError(f"executor {shared.name!r} is not thread-safe: pass a make_slot factory instead")
        self.slots = int(slots)
        self.name = name
        self._make_slot = make_slot
        self._shared = shared
        self._queue: queue.Queue[Any] = queue.Queue()
        self._lock = threading.Lock()
        self._tickets: set[_Ticket] = set()
        self._closed = False
        self.failure: str | None = None
        """Why the executor failed and aborted (None while it works)."""
        self.stats = SlotStats()
        self._warm_up = warm_up
        if warm_up and shared is not None:
            # one instant evaluation per slot, so every worker has started and imported the evaluation code
            # before real jobs arrive (their timeouts then measure the evaluation, and utilisation too)
            for _ in shared.run([_warm_up_job()] * self.slots):
                pass
        self._threads = [threading.Thread(target=self._slot_main, name=f"{name}-slot-{k}", daemon=True)
                         for k in range(self.slots)]
        for t in self._threads:
            t.start()

    @classmethod
    def create(cls, kind: str = "pool", workers: int | None = None, timeout_s: float | None = None,
               warm_up: bool = True, cores_per_eval: int = 1, **options: Any) -> SharedExecutor:
        """Shared workers of an executor kind: ``pool`` (default: all cores), ``inline`` or ``ray``.

        ``warm_up`` runs one instant ``debug`` evaluation per worker first (worker start-up and imports
        then count neither against the first jobs' timeouts nor in :meth:`utilisation`).
        ``cores_per_eval``: cores each evaluation may use (the pool's default slots are all cores / it;
        Ray asks that many CPUs per task).  ``options`` go to the ray executor (``address``,
        ``max_retries``, ...).
        """
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        cores = check_cores(cores_per_eval)
        if kind == "pool":
            n = workers or max(1, (os.cpu_count() or 1) // cores)
            return cls(n, make_slot=lambda: PoolExecutor(1, timeout_s=timeout_s, cores_per_eval=cores), name="pool",
                       warm_up=warm_up)
        if kind == "inline":
            return cls(workers or 1, make_slot=lambda: InlineExecutor(cores), name="inline", warm_up=warm_up)
        if kind == "ray":
            from autorobotist.evaluation import make_executor

            ray_ex = make_executor("ray", workers=workers, timeout_s=timeout_s, cores_per_eval=cores, **options)
            try:
                return cls(ray_ex.workers, shared=ray_ex, name="ray", warm_up=warm_up)
            except BaseException:
                ray_ex.close()
                raise
        raise ValueError(f"unknown executor {kind!r}; known: inline, pool, ray")

    # ----- the run side -------------------------------------------------------------------------
    def executor(self, label: str = "") -> Executor:
        """An :class:`Executor` for one run whose jobs go to the shared workers."""
        return _Proxy(self, label)

    def _submit(self, jobs: Sequence[EvalJob], label: str) -> _Ticket:
        ticket = _Ticket(len(jobs), label)
        with self._lock:
            if self._closed:
                raise ExecutorClosedError(f"the {self.name} executor is closed")
            self._tickets.add(ticket)
            for i, job in enumerate(jobs):
                self._queue.put((ticket, i, job))
        return ticket

    def _release(self, ticket: _Ticket) -> None:
        ticket.cancelled = True
        with self._lock:
            self._tickets.discard(ticket)

    # ----- the worker side ----------------------------------------------------------------------
    def _slot_main(self) -> None:
        own = self._shared is None
        ex: Executor | None = self._shared
        try:
            while True:
                item = self._queue.get()
                if item is _STOP:
                    return
                ticket, i, job = item
                if ticket.cancelled:
                    continue
                try:
                    if ex is None:
                        assert self._make_slot is not None
                        ex = self._make_slot()
                        if self._warm_up:
                            for _ in ex.run([_warm_up_job()]):
                                pass
                    t0 = time.perf_counter()
                    with self._lock:
                        if self.stats.first_job is None:
                            self.stats.first_job = t0
                    result: EvalResult | None = None
                    for _, r in ex.run([job]):
                        result = r
                except Exception as exc:
                    # the executor itself failed (not the evaluation, which would be an error result):
                    # recording every queued job as failed would burn the runs' budgets, so stop everything
                    # instead; the runs stop resumably and these evaluations are redone on resume
                    self.failure = f"{self.name} executor failed: {type(exc).__name__}: {exc}"
                    if own and ex is not None:
                        with contextlib.suppress(Exception):
                            ex.close()
                    ex = None
                    self.close(abort=True)
                    return
                if result is None:
                    result = EvalResult(job, None, "executor returned no result", time.perf_counter() - t0)
                t1 = time.perf_counter()
                with self._lock:
                    st = self.stats
                    st.jobs += 1
                    st.busy_s += t1 - t0
                    st.eval_s += result.wall_s
                    st.last_result = t1
                    st.per_label[ticket.label] = st.per_label.get(ticket.label, 0) + 1
                if not ticket.cancelled:
                    ticket.results.put((i, result))
        finally:
            if own and ex is not None:
                ex.close()

    # ----- lifecycle ----------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self, abort: bool = False, join_timeout_s: float | None = None) -> None:
        """Stop the slots: ``abort=False`` lets queued jobs finish first; ``abort=True`` drops them,
        makes every waiting run raise :class:`ExecutorClosedError`, and does not wait for jobs in
        flight (their worker processes end with this process).  Safe to call twice."""
        with self._lock:
            already = self._closed
            self._closed = True
            tickets = list(self._tickets)
        if abort:
            for t in tickets:
                t.cancelled = True
                t.results.put(_STOP)
            # drain what is queued so slots see the stop marks at once
            try:
                while True:
                    self._queue.get_nowait()
            except queue.Empty:
                pass
        if not already:
            for _ in self._threads:
                self._queue.put(_STOP)
        if not abort:
            for t in self._threads:
                t.join(join_timeout_s)
        if self._shared is not None and not already:
            if abort:
                # the shared executor's in-flight tasks are cancelled by the slots' own run() cleanup
                # when they return; closing the runtime now would race with them
                return
            self._shared.close()

    def __enter__(self) -> SharedExecutor:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(abort=exc_type is not None)

    def utilisation(self) -> dict[str, float]:
        """Busy fractions over the wall time from the first job to the latest result."""
        with self._lock:
            st = self.stats
            span = (st.last_result or 0.0) - (st.first_job or 0.0)
            jobs, busy, ev = st.jobs, st.busy_s, st.eval_s
        span = max(span, 1e-9)
        return {"slots": float(self.slots), "jobs": float(jobs), "wall_s": span,
                "busy_fraction": busy / (self.slots * span), "eval_fraction": ev / (self.slots * span)}


def _warm_up_job() -> EvalJob:
    """An instant ``debug`` evaluation of a one-actuator body (imports the protocols in the worker)."""
    import numpy as np

    from autorobotist.design.body import Body
    from autorobotist.evaluation.protocols import make_protocol

    grid = np.zeros((5, 5), dtype=np.int8)
    grid[2, 2] = 3
    return EvalJob(Body(grid), "Walker-v0", 5, "debug", make_protocol("debug").params(), 0, tag="warm-up")


class _Proxy(Executor):
    """One run's view of a :class:`SharedExecutor`."""

    name = "shared"

    def __init__(self, shared: SharedExecutor, label: str):
        self._shared = shared
        self.label = label
        self.workers = shared.slots

    def run(self, jobs: Sequence[EvalJob]) -> Iterator[tuple[int, EvalResult]]:
        if not jobs:
            return
        ticket = self._shared._submit(jobs, self.label)
        got: set[int] = set()
        try:
            while len(got) < ticket.n:
                item = ticket.results.get()
                if item is _STOP:
                    why = f": {self._shared.failure}" if self._shared.failure else ""
                    raise ExecutorClosedError(f"the {self._shared.name} executor was aborted with "
                                              f"{ticket.n - len(got)} evaluations of {self.label!r} pending{why}")
                i, result = item
                if i in got:  # pragma: no cover - a slot delivers each entry once
                    continue
                got.add(i)
                yield i, result
        finally:
            self._shared._release(ticket)
