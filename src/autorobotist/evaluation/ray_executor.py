"""``RayExecutor``: evaluations as Ray tasks, on this machine or on a Ray cluster.

Ray is an optional dependency (``pip install 'autorobotist[ray]'``); importing this module does not
import Ray, constructing a :class:`RayExecutor` does.  It is listed as ``"ray"`` in
:data:`autorobotist.evaluation.EXECUTORS`, so ``make_executor("ray", workers=..., timeout_s=..., address=...)``
just works.

Semantics (the same contract as :class:`~autorobotist.evaluation.engine.PoolExecutor`):

- Each job runs as one Ray task (``num_cpus=cpus_per_task``) calling
  :func:`~autorobotist.evaluation.worker.run_job`; its result is returned to the driver (results are
  small, so Ray keeps them inline in the driver's memory rather than in a node's object store) and
  yielded in completion order.  At most :attr:`RayExecutor.workers` tasks of one :meth:`run` call
  are in flight.  The task is a Ray *streaming generator*: it first yields a "started" mark, so the
  timeout counts from the moment the evaluation really runs on a worker, not from submission
  (queueing, worker start-up and the worker's one-time imports are not charged to the job).  Ray's
  own retries of one submission (``max_retries``) share that submission's clock; each resubmission
  by this executor gets a new one.
- A Python exception inside the job is already an error result (``run_job`` catches it).
- A *lost* evaluation — the worker process died (segfault, ``os._exit``, OOM kill) or its node
  died — is retried: first by Ray itself (``max_retries`` system-failure retries), then by this
  executor, which resubmits the job up to ``resubmits`` more times.  When every attempt is lost the
  job gets an error result naming the failure and the attempts; it is never dropped, and a job is
  yielded exactly once (results of abandoned attempts are discarded).
- A job running longer than ``timeout_s`` is cancelled with ``ray.cancel(force=True)`` (which
  kills its worker process; Ray starts a new one) and gets a ``timeout: ...`` error result.
- Ray-level failures that are not lost workers (e.g. an argument that cannot be deserialised on the
  worker) become error results for that job only.

``address=None`` uses the Ray runtime already initialised in this process, or starts a local one
with ``ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)`` (shut down again
by :meth:`close`), its workers at normal priority (``RAY_worker_niceness=0`` unless set: Ray's
default, nice 15, starves evaluations on a machine with other work).  ``address="auto"`` or
``"ray://host:10001"`` / ``"host:6379"`` joins an existing cluster, whose nodes must have
autorobotist (with EvoGym) installed in the same environment; see ``docs/experiments.md``.

The executor is safe to use from several threads at once (each :meth:`run` call keeps its own
in-flight set; Ray's task API is thread-safe), which :mod:`autorobotist.evaluation.shared` relies on.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from autorobotist.evaluation.engine import Executor, check_cores, with_cores
from autorobotist.evaluation.types import EvalJob, EvalResult

DEFAULT_MAX_RETRIES = 2
"""Ray's own retries of a task whose worker died (Ray's ``max_retries``)."""
DEFAULT_RESUBMITS = 1
"""Our resubmissions after Ray gave up on a task whose worker or node died."""
POLL_S = 0.25
"""Longest wait for a result before in-flight tasks are checked against the timeout."""


class RayUnavailableError(ValueError):
    """Ray is not installed, or the cluster cannot be reached."""


def evaluate_in_worker(job: EvalJob) -> EvalResult:
    """The body of every Ray task: one thread per evaluation, then :func:`run_job`."""
    from autorobotist.evaluation.worker import limit_threads, run_job

    limit_threads()
    return run_job(job)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise RayUnavailableError(
            "the ray executor needs Ray: pip install 'autorobotist[ray]' (or `pip install \"ray>=2.9\"`)"
        ) from exc
    return ray


def _lost_errors(ray: Any) -> tuple[type[BaseException], ...]:
    """Ray exceptions meaning 'the evaluation was lost with its worker or node', worth a retry."""
    names = ("WorkerCrashedError", "NodeDiedError", "ObjectLostError", "OwnerDiedError",
             "ObjectReconstructionFailedError", "LocalRayletDiedError", "ObjectFetchTimedOutError",
             "OutOfMemoryError")
    return tuple(getattr(ray.exceptions, n) for n in names if hasattr(ray.exceptions, n))


STARTED = "autorobotist:evaluation-started"
"""First item every task yields: the driver starts the job's timeout clock when it arrives."""


def prepare_worker() -> None:
    """Per-process set-up of a Ray worker (thread limits, torch and the protocols imported).

    Runs before the task reports that it started, so a fresh worker's imports (seconds for torch)
    are not charged to the first evaluation's timeout; later calls cost nothing.
    """
    from autorobotist.evaluation.worker import limit_threads

    limit_threads()
    import autorobotist.evaluation.protocols  # noqa: F401  (registers the protocols)


def _streaming(fn: Callable[[EvalJob], EvalResult]) -> Callable[[EvalJob], Iterator[Any]]:
    """Wrap ``fn`` into the Ray generator task: set-up, then yields :data:`STARTED`, then ``fn(job)``."""

    def evaluate_streaming(job: EvalJob) -> Iterator[Any]:
        prepare_worker()
        yield STARTED
        yield fn(job)

    return evaluate_streaming


@dataclass
class _Attempt:
    index: int
    submitted: float
    started: float | None = None
    """``time.perf_counter()`` when the task reported that it runs (None: still queued / starting)."""
    attempt: int = 1
    """1-based count of our submissions of this job (Ray's internal retries are not counted)."""


class RayExecutor(Executor):
    """Run evaluations as Ray tasks; yields ``(index, result)`` in completion order.

    Parameters
    - ``workers``: tasks in flight per :meth:`run` call, and the CPUs of a local runtime this
      executor starts; None = the cluster's CPUs divided by ``cpus_per_task``.
    - ``timeout_s``: per-evaluation limit in seconds (None = no limit).
    - ``address``: None (local runtime), ``"auto"`` or a cluster address.
    - ``cpus_per_task``: Ray ``num_cpus`` of each evaluation task; each evaluation may use that many
      cores (rounded down: PPO steps its training envs on them).
    - ``cores_per_eval``: the same as an integer (the executors' common name); overrides ``cpus_per_task``.
    - ``max_retries``: Ray's retries of a task whose worker died.
    - ``resubmits``: further resubmissions by this executor once Ray gave up.
    - ``runtime_env``: passed to ``ray.init`` (e.g. ``{"env_vars": {...}}``); None = none.
    - ``task_fn``: the function run in the workers (default :func:`evaluate_in_worker`); it must be
      importable there (or pickled by value) and map an ``EvalJob`` to an ``EvalResult``.
    """

    name = "ray"
    thread_safe = True

    def __init__(self, workers: int | None = None, timeout_s: float | None = None, address: str | None = None,
                 cpus_per_task: float = 1.0, cores_per_eval: int | None = None,
                 max_retries: int = DEFAULT_MAX_RETRIES,
                 resubmits: int = DEFAULT_RESUBMITS, runtime_env: dict[str, Any] | None = None,
                 task_fn: Callable[[EvalJob], EvalResult] | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"the ray executor needs at least 1 worker, got {workers}")
        if cores_per_eval is not None:  # cores per evaluation: each task asks Ray for that many CPUs
            cpus_per_task = float(check_cores(cores_per_eval))
        if cpus_per_task <= 0:
            raise ValueError(f"cpus_per_task must be positive, got {cpus_per_task}")
        if max_retries < 0 or resubmits < 0:
            raise ValueError(f"max_retries and resubmits must be >= 0, got {max_retries} and {resubmits}")
        ray = _import_ray()
        self._ray = ray
        self.timeout_s = timeout_s
        self.address = address
        self.cpus_per_task = float(cpus_per_task)
        self.max_retries = int(max_retries)
        self.resubmits = int(resubmits)
        self._owns_runtime = False
        self._lock = threading.Lock()
        self._closed = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if runtime_env:
                kwargs["runtime_env"] = runtime_env
            try:
                if address is None:
                    # Ray runs its workers at nice 15 by default; evaluations are the main work, so a local
                    # runtime runs them at normal priority, like the pool (a set RAY_worker_niceness wins)
                    os.environ.setdefault("RAY_worker_niceness", "0")
                    ray.init(num_cpus=workers, **kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError) as exc:
                where = "a local Ray runtime" if address is None else f"the Ray cluster at {address!r}"
                raise RayUnavailableError(f"cannot start or reach {where}: {exc}") from exc
            self._owns_runtime = True
        cluster_cpus = float(ray.cluster_resources().get("CPU", 0.0))
        if cluster_cpus < self.cpus_per_task:
            raise RayUnavailableError(
                f"the Ray cluster has {cluster_cpus:g} CPUs, fewer than cpus_per_task={self.cpus_per_task:g}"
            )
        capacity = max(1, int(cluster_cpus // self.cpus_per_task))
        self.workers = int(workers) if workers is not None else capacity
        self.cluster_cpus = cluster_cpus
        self._lost = _lost_errors(ray)
        self._remote = ray.remote(num_cpus=self.cpus_per_task, max_retries=self.max_retries,
                                  retry_exceptions=False, num_returns="streaming",
                                  )(_streaming(task_fn or evaluate_in_worker))
        self.resubmitted = 0
        """Jobs resubmitted by this executor after a lost worker (all calls so far)."""

    # ------------------------------------------------------------------------------------------
    def _submit(self, job: EvalJob) -> Any:
        return self._remote.remote(with_cores(job, max(1, int(self.cpus_per_task))))

    def _lost_result(self, job: EvalJob, exc: BaseException, attempts: int, elapsed: float) -> EvalResult:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        tries = attempts * (1 + self.max_retries)
        return EvalResult(job, None, f"ray worker lost ({type(exc).__name__}: {first}) after {tries} attempts "
                                     f"({attempts} submissions × {1 + self.max_retries} Ray tries)", elapsed,
                          details={"ray_submissions": attempts})

    def run(self, jobs: Sequence[EvalJob]) -> Iterator[tuple[int, EvalResult]]:
        ray = self._ray
        if self._closed:
            raise RuntimeError("the ray executor is closed")
        pending: deque[int] = deque(range(len(jobs)))
        inflight: dict[Any, _Attempt] = {}
        try:
            while pending or inflight:
                while pending and len(inflight) < self.workers:
                    i = pending.popleft()
                    inflight[self._submit(jobs[i])] = _Attempt(i, time.perf_counter())
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=POLL_S)
                if ready:  # take everything that is ready now, not just the first
                    more, _ = ray.wait(list(inflight), num_returns=len(inflight), timeout=0)
                    ready = list(dict.fromkeys([*ready, *more]))
                for gen in ready:
                    att = inflight[gen]
                    job = jobs[att.index]
                    now = time.perf_counter()
                    elapsed = now - (att.started if att.started is not None else att.submitted)
                    try:
                        value = ray.get(next(gen))
                    except StopIteration:
                        result = EvalResult(job, None, "ray task ended without a result", elapsed)
                    except self._lost as exc:
                        del inflight[gen]
                        if att.attempt <= self.resubmits:
                            with self._lock:
                                self.resubmitted += 1
                            inflight[self._submit(job)] = _Attempt(att.index, time.perf_counter(),
                                                                   attempt=att.attempt + 1)
                            continue
                        yield att.index, self._lost_result(job, exc, att.attempt, elapsed)
                        continue
                    except ray.exceptions.TaskCancelledError:
                        result = EvalResult(job, None, "ray task was cancelled", elapsed)
                    except ray.exceptions.RayTaskError as exc:  # an exception escaped task_fn
                        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                        result = EvalResult(job, None, f"{type(cause).__name__}: {cause}", elapsed)
                    except ray.exceptions.RayError as exc:
                        result = EvalResult(job, None, f"ray error ({type(exc).__name__}: {exc})", elapsed)
                    else:
                        if isinstance(value, str) and value == STARTED:
                            if att.started is None:
                                att.started = now
                            continue
                        if not isinstance(value, EvalResult):
                            result = EvalResult(job, None, f"ray task returned {type(value).__name__}, "
                                                           "expected an EvalResult", elapsed)
                        else:
                            result = value
                            if att.attempt > 1:
                                result.details = {**result.details, "ray_submissions": att.attempt}
                    del inflight[gen]
                    yield att.index, result
                if self.timeout_s is not None:
                    now = time.perf_counter()
                    for gen, att in list(inflight.items()):
                        if att.started is not None and now - att.started > self.timeout_s:
                            del inflight[gen]
                            with contextlib.suppress(Exception):
                                ray.cancel(gen, force=True)
                            yield att.index, EvalResult(
                                jobs[att.index], None, f"timeout: evaluation exceeded {self.timeout_s:g} s",
                                now - att.started)
        finally:
            # the caller stopped early, was interrupted, or we are done: nothing may keep running
            for gen in inflight:
                with contextlib.suppress(Exception):  # best effort on shutdown
                    ray.cancel(gen, force=True)

    def close(self) -> None:
        """Shut down the local runtime this executor started (a joined cluster is left running)."""
        if self._closed:
            return
        self._closed = True
        if self._owns_runtime and self._ray.is_initialized():
            self._ray.shutdown()

