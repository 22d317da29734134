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
import itertools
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
ABORT_JOIN_S = 5.0
"""On an aborting close, how long the slots get to leave a shared executor's ``run()`` before its runtime
is shut down (a Ray slot leaves within one 0.25 s poll)."""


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
        self._fixed_slots = int(slots)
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
        self.elastic = shared is not None and callable(getattr(shared, "dispatch_slots", None))
        """The workers follow the executor's capacity (a Ray cluster's nodes joining and leaving)."""
        if warm_up and shared is not None:
            # one instant evaluation per slot, so every worker has started and imported the evaluation code
            # before real jobs arrive (their timeouts then measure the evaluation, and utilisation too)
            for _, r in shared.run([_warm_up_job()] * self._fixed_slots):
                _check_warm_up(r, name)
        self._threads: dict[int, threading.Thread] = {}
        self._stopped = threading.Event()
        self._capacity_steps: list[tuple[float, int]] = [(time.perf_counter(), self._fixed_slots)]
        """Elastic mode: ``(time, capacity)`` whenever the capacity changed (a step function)."""
        self._adjust_threads()
        self._supervisor: threading.Thread | None = None
        if self.elastic:
            self._supervisor = threading.Thread(target=self._supervise, name=f"{name}-supervisor", daemon=True)
            self._supervisor.start()

    # ----- slots: fixed, or following the executor's capacity -------------------------------------
    @property
    def slots(self) -> int:
        """Evaluations that can run at once now (an elastic executor's capacity, at least 1)."""
        if self.elastic:
            return max(1, int(self._shared.capacity()))  # type: ignore[union-attr]
        return self._fixed_slots

    def _target_threads(self) -> int:
        if self.elastic:
            return max(1, int(self._shared.dispatch_slots()))  # type: ignore[union-attr]
        return self._fixed_slots

    def _adjust_threads(self) -> None:
        """Start slot threads up to the target (surplus threads retire by themselves after their job)."""
        target = self._target_threads()
        with self._lock:
            if self._closed:
                return
            for k in range(target):
                if k not in self._threads:
                    t = threading.Thread(target=self._slot_main, args=(k,), name=f"{self.name}-slot-{k}",
                                         daemon=True)
                    self._threads[k] = t
                    t.start()

    def _supervise(self, period_s: float = 1.0) -> None:
        """Elastic mode: follow the capacity, and record its changes over time for :meth:`utilisation`."""
        while not self._stopped.wait(period_s):
            try:
                cap = int(self._shared.capacity())  # type: ignore[union-attr]
                self._adjust_threads()
            except Exception:  # the cluster is failing: the slots' run() calls report it
                cap = 0
            with self._lock:
                if self._capacity_steps[-1][1] != cap:
                    self._capacity_steps.append((time.perf_counter(), cap))

    def _capacity_seconds(self, t0: float, t1: float) -> float:
        """The capacity (slots) integrated over ``[t0, t1]`` from its recorded steps."""
        steps = [*self._capacity_steps, (float("inf"), 0)]
        total = 0.0
        for (a, cap), (b, _) in itertools.pairwise(steps):
            lo, hi = max(a, t0), min(b, t1)
            if hi > lo:
                total += cap * (hi - lo)
        return total

    @classmethod
    def create(cls, kind: str = "pool", workers: int | None = None, timeout_s: float | None = None,
               warm_up: bool = True, cores_per_eval: int = 1, **options: Any) -> SharedExecutor:
        """Shared workers of an executor kind: ``pool`` (default: all cores), ``inline`` or ``ray``.

        ``warm_up`` runs one instant ``debug`` evaluation per worker first (worker start-up and imports
        then count neither against the first jobs' timeouts nor in :meth:`utilisation`).
        ``cores_per_eval``: cores each evaluation may use (the pool's default slots are all cores / it;
        Ray asks that many CPUs per task).  ``options`` go to the ray executor (``address``,
        ``tasks_per_slot``, ``log``, ...).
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
    def _retire(self, k: int) -> bool:
        """Elastic mode: whether slot thread ``k`` is surplus (the capacity shrank); it then leaves."""
        if not self.elastic or k < self._target_threads():
            return False
        with self._lock:
            if self._threads.get(k) is threading.current_thread():
                del self._threads[k]
        return True

    def _slot_main(self, k: int = 0) -> None:
        own = self._shared is None
        ex: Executor | None = self._shared
        try:
            while True:
                if self.elastic:
                    if self._retire(k):
                        return
                    try:
                        item = self._queue.get(timeout=1.0)
                    except queue.Empty:
                        continue
                else:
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
                        if self._warm_up:  # a worker that cannot evaluate must not burn the runs' budgets
                            for _, r in ex.run([_warm_up_job()]):
                                _check_warm_up(r, self.name)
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
        self._stopped.set()
        with self._lock:
            threads = list(self._threads.values())
        if not already:
            for _ in range(len(threads) + 1):
                self._queue.put(_STOP)
        me = threading.current_thread()  # close() may run in a slot (a lost cluster): never join oneself
        threads = [t for t in threads if t is not me]
        if not abort:
            for t in threads:
                t.join(join_timeout_s)
        if self._shared is not None and not already:
            if abort:
                # the slots are inside the shared executor's run(): make them leave it (their cleanup
                # cancels the tasks in flight) before the runtime shuts down, or a slot's Ray call
                # would meet a shut-down runtime (Ray then ends the process with status 1)
                interrupt = getattr(self._shared, "interrupt", None)
                if interrupt is None:
                    return
                interrupt()
                deadline = time.monotonic() + ABORT_JOIN_S
                for t in threads:
                    t.join(max(0.0, deadline - time.monotonic()))
                if any(t.is_alive() for t in threads):
                    return  # a slot is stuck in a call: leave the runtime to end with the process
            self._shared.close()

    def __enter__(self) -> SharedExecutor:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(abort=exc_type is not None)

    def utilisation(self) -> dict[str, float]:
        """Fractions over the wall time from the first job to the latest result.

        ``eval_fraction`` is the real utilisation: time inside evaluations / (slots × wall time), with
        slots integrated over time in elastic mode (``slots`` is then the time average).
        ``busy_fraction`` counts a slot busy from taking a job to its result (dispatch and queueing
        included; with several tasks in flight per slot it can pass 1).  ``peak_slots``: the most slots
        there were at once (a cluster that was lost ends with none).  ``eval_fraction`` is at most 1 (a
        cluster lost with evaluations in flight would count them beyond the capacity it still had).
        """
        with self._lock:
            st = self.stats
            t0, t1 = st.first_job or 0.0, st.last_result or 0.0
            span = t1 - t0
            jobs, busy, ev = st.jobs, st.busy_s, st.eval_s
            cap_s = self._capacity_seconds(t0, t1) if self.elastic else 0.0
            peak = max((cap for _, cap in self._capacity_steps), default=0) if self.elastic else self.slots
        span = max(span, 1e-9)
        slots = cap_s / span if self.elastic and cap_s > 0 else float(self.slots)
        slots = max(slots, 1e-9)
        return {"slots": slots, "peak_slots": float(max(peak, 0)), "jobs": float(jobs), "wall_s": span,
                "busy_fraction": busy / (slots * span), "eval_fraction": min(1.0, ev / (slots * span))}


class WarmUpError(RuntimeError):
    """A worker's warm-up evaluation failed: its environment cannot evaluate (a broken install)."""


def _check_warm_up(result: EvalResult, name: str) -> None:
    if not result.ok:
        raise WarmUpError(f"a {name} worker failed its warm-up evaluation ({result.error}); "
                          "check the installation (`autorobotist doctor`)")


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
