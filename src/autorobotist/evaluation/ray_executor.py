"""``RayExecutor``: evaluations as Ray tasks, on this machine or on a Ray cluster.

Ray is an optional dependency (``pip install 'autorobotist[ray]'``); importing this module does not
import Ray, constructing a :class:`RayExecutor` does.  It is listed as ``"ray"`` in
:data:`autorobotist.evaluation.EXECUTORS`, so ``make_executor("ray", workers=..., timeout_s=..., address=...)``
just works.

Semantics (the same contract as :class:`~autorobotist.evaluation.engine.PoolExecutor`):

- **Nodes are checked, then trusted** (:mod:`autorobotist.evaluation.ray_nodes`): every node is
  checked before it takes work (imports, versions, simulator build and code hash equal to the
  driver's, one tiny real evaluation); a node that fails is excluded and named on the log.  Each
  job runs as one Ray task (``num_cpus=cpus_per_task``) pinned to a fit node with a free slot, so
  the executor follows the cluster: a node that joins adds its slots once checked, one that leaves
  loses them, a node without CPUs (a 0-CPU head) has none.  ``tasks_per_slot`` tasks may be queued
  per slot (default 2: the next evaluation starts on the node without a round trip to the driver).
- Each task is a Ray *streaming generator*: it first yields a "started" mark with its process's
  node, code hash and simulator build (checked against the driver's), so the timeout counts from
  the moment the evaluation really runs, not from submission.
- **Failures** (the retry policy is :data:`~autorobotist.evaluation.engine.CRASH_ATTEMPTS`, the same
  as the pool's):

  - a Python exception inside the job is an error result (``run_job`` catches it): the body's;
  - the worker process dies (segfault, ``os._exit``, OOM kill) while its node lives on: the job is
    run again in a fresh worker, up to ``CRASH_ATTEMPTS`` runs in all, then an error result;
  - an evaluation whose own machinery failed (a result marked ``infrastructure``: a PPO env helper
    that died, hung or went out of step) is not the body's result and is never charged: it counts as an
    infrastructure failure (its node stays in) and runs again, up to ``CRASH_ATTEMPTS`` runs in all as on
    the pool (a body whose simulation kills its helper every time must not stop the cluster's runs);
  - an *infrastructure* failure (the node died or left, a Ray system error, the package or a
    dependency cannot be imported on the worker, another code hash in the worker): not the body's
    and never charged to the budget: the node is excluded when the failure is its own, and the job
    is resubmitted elsewhere (Ray's own retries are off); after :data:`INFRA_RETRIES` infrastructure
    failures of one job, or when no node could take work for ``lost_grace_s``, :meth:`run` raises
    :class:`RayClusterError` (the shared executor then stops the runs resumably);
  - a job running longer than ``timeout_s`` is cancelled with ``ray.cancel(force=True)`` (which kills
    its worker process; Ray starts a new one) and gets a ``timeout: ...`` error result (not retried,
    as on the pool).

``address=None`` joins ``$RAY_ADDRESS`` when that is set (as ``ray job submit`` does), else starts a
local runtime with ``ray.init(num_cpus=workers × cores per evaluation, include_dashboard=False,
log_to_driver=False)`` (shut down again by :meth:`close`; more CPUs than the machine's is a one-line
warning), its workers at normal priority (``RAY_worker_niceness=0`` unless set).
``address="local"`` always starts a local runtime.  ``"auto"`` or ``"host:6379"``
joins an existing cluster after checking that its address answers (:data:`CONNECT_TIMEOUT_S`), so an
unreachable cluster is a :class:`RayUnavailableError` in seconds, not a hang.  On a joined cluster
``workers`` caps the evaluations running at once.  A driver that joins a cluster raises Ray's GCS
reconnect timeout before it imports Ray (:data:`DRIVER_GCS_RECONNECT_S`), so a lost cluster ends in the
executor's :class:`RayClusterError` and the runs' summary, never in Ray ending the process.  Ray's own
messages in the driver go to one file (:class:`RayLog`), named by one ``log`` line, not to the
terminal.  See ``docs/cluster.md``.

The executor is safe to use from several threads at once (each :meth:`run` call keeps its own
in-flight set; slots are shared under a lock), which :mod:`autorobotist.evaluation.shared` relies on.
:meth:`interrupt` makes every :meth:`run` leave within one poll (an interrupted experiment calls it,
then joins its slots, then :meth:`close`).  Importing Ray through this module turns off Ray's
implicit ``ray.init()`` for the process: the executor connects explicitly, and a Ray call that comes
after the runtime was shut down must fail, not start a new local Ray instance (code embedding the
executor calls ``ray.init`` itself).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autorobotist.evaluation.engine import (
    CRASH_ATTEMPTS,
    Executor,
    check_cores,
    gave_up,
    oversubscription_note,
    single_core_note,
    with_cores,
)
from autorobotist.evaluation.ray_connect import (
    RayLog,
    RayUnavailableError,
    check_reachable,
    default_ray_log,
    driver_outlives_its_cluster,
    single_local_instance,
)
from autorobotist.evaluation.types import EvalJob, EvalResult

INFRA_RETRIES = 5
"""Infrastructure failures of one job (lost node, system error) after which :meth:`RayExecutor.run` gives up."""
CONNECT_TIMEOUT_S = 15.0
"""How long the address of a cluster to join may refuse connections before :class:`RayUnavailableError`."""
WAIT_FOR_NODES_S = 60.0
"""How long a new executor waits for a first fit node (nodes still joining or being checked)."""
LOST_GRACE_S = 60.0
"""How long :meth:`RayExecutor.run` waits with no fit node before :class:`RayClusterError`."""
CLUSTER_LOST_S = 20.0
"""How long the cluster may be gone (no node alive, or no answer) before :class:`RayClusterError`: well
within :data:`DRIVER_GCS_RECONNECT_S`, after which Ray would end the driver itself, so the runs stop with
a summary."""
NODE_GONE_S = 5.0
"""An evaluation whose node left this long ago and gave no error yet is taken as lost (resubmitted)."""
POLL_S = 0.25
"""Longest wait for a result before in-flight tasks are checked against the timeout."""


class RayClusterError(RuntimeError):
    """The cluster can no longer run evaluations (every node lost or excluded, repeated system failures)."""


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
    _no_auto_init(ray)
    return ray


def _no_auto_init(ray: Any) -> None:
    """Turn off Ray's implicit ``ray.init()`` in this driver: the executor always connects explicitly,
    and a call that comes after ``close()`` (a generator finalised by a slot thread during shutdown)
    must fail quietly, not start a fresh local Ray instance on the way out."""
    with contextlib.suppress(Exception):  # private switch; without it, the is_initialized guards hold
        ray._private.auto_init_hook.enable_auto_connect = False


def _cancel(ray: Any, ref: Any) -> None:
    """Best-effort ``ray.cancel(ref, force=True)``; nothing once the runtime is shut down."""
    if not ray.is_initialized():
        return
    with contextlib.suppress(Exception):
        ray.cancel(ref, force=True)


_INFRA_NAMES = ("NodeDiedError", "LocalRayletDiedError", "ObjectLostError", "RaySystemError", "RpcError",
                "TaskUnschedulableError", "RuntimeEnvSetupError", "ObjectStoreFullError", "OutOfDiskError",
                "TaskPlacementGroupRemoved", "ActorDiedError")
_CRASH_NAMES = ("WorkerCrashedError", "OutOfMemoryError")


def _ray_errors(ray: Any, names: Sequence[str]) -> tuple[type[BaseException], ...]:
    return tuple(getattr(ray.exceptions, n) for n in names if hasattr(ray.exceptions, n))


STARTED = "autorobotist:evaluation-started"
"""First item every task yields (with node id, code hash, simulator build): the job's clock starts."""


def prepare_worker() -> None:
    """Per-process set-up of a Ray worker (thread limits, torch and the protocols imported).

    Runs before the task reports that it started, so a fresh worker's imports (seconds for torch)
    are not charged to the first evaluation's timeout; later calls cost nothing.
    """
    from autorobotist.evaluation.worker import limit_threads

    limit_threads()
    import autorobotist.evaluation.protocols  # noqa: F401  (registers the protocols)


def worker_fingerprint() -> tuple[str, str, str]:
    """``(node id, code hash, simulator build)`` of this Ray worker process."""
    import ray

    from autorobotist.evaluation.node_check import code_hash
    from autorobotist.evaluation.simulator import simulator_build

    return ray.get_runtime_context().get_node_id(), code_hash(), simulator_build()


def _streaming(fn: Callable[[EvalJob], EvalResult]) -> Callable[[EvalJob], Iterator[Any]]:
    """Wrap ``fn`` into the Ray generator task: set-up, then yields the started mark, then ``fn(job)``."""

    def evaluate_streaming(job: EvalJob) -> Iterator[Any]:
        prepare_worker()
        yield (STARTED, *worker_fingerprint())
        yield fn(job)

    return evaluate_streaming


@dataclass
class _Attempt:
    index: int
    submitted: float
    node: Any
    started: float | None = None
    """``time.perf_counter()`` when the task reported that it runs (None: still queued / starting)."""
    released: bool = False


def _first_line(exc: BaseException) -> str:
    from autorobotist.evaluation.ray_nodes import _first_line as first

    return first(exc)


def _log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class RayExecutor(Executor):
    """Run evaluations as Ray tasks on checked nodes; yields ``(index, result)`` in completion order.

    Parameters
    - ``workers``: the evaluations at once of a local runtime this executor starts (it has
      ``workers × cpus_per_task`` CPUs); on a joined cluster a cap on the evaluations running at once
      (None = every fit node's slots).
    - ``timeout_s``: per-evaluation limit in seconds (None = no limit).
    - ``address``: None (``$RAY_ADDRESS``, else a local runtime), ``"local"``, ``"auto"`` or ``HOST:PORT``.
    - ``cpus_per_task``: Ray ``num_cpus`` of each evaluation task (one slot = this many CPUs); each
      evaluation may use that many cores (rounded down: PPO steps its training envs on them).
    - ``cores_per_eval``: the same as an integer (the executors' common name); overrides ``cpus_per_task``.
    - ``tasks_per_slot``: tasks in flight per slot (queued on the node); 1 = none queued.
    - ``crash_attempts``: runs of a job whose worker process dies (default: the pool's policy).
    - ``check_nodes``: check every node before it takes work (default); False trusts every node.
    - ``runtime_env``: passed to ``ray.init`` (e.g. ``{"env_vars": {...}}``); None = none.
    - ``task_fn``: the function run in the workers (default :func:`evaluate_in_worker`); it must be
      importable there (or pickled by value) and map an ``EvalJob`` to an ``EvalResult``.
    - ``log``: where node events go (joined, excluded, left; default stderr).
    - ``lost_grace_s`` / ``wait_for_nodes_s``: see :data:`LOST_GRACE_S`, :data:`WAIT_FOR_NODES_S`.
    - ``ray_log``: the file Ray's own messages go to (:class:`RayLog`; one ``log`` line names it); None =
      ``autorobotist-driver-<pid>.log`` in Ray's log folder of the session.  Only when this executor
      connects (``ray.init``); a runtime its caller started keeps its caller's logging.
    """

    name = "ray"
    thread_safe = True

    def __init__(self, workers: int | None = None, timeout_s: float | None = None, address: str | None = None,
                 cpus_per_task: float = 1.0, cores_per_eval: int | None = None,
                 tasks_per_slot: int = 2, crash_attempts: int = CRASH_ATTEMPTS,
                 check_nodes: bool = True, runtime_env: dict[str, Any] | None = None,
                 task_fn: Callable[[EvalJob], EvalResult] | None = None, log: Callable[[str], None] | None = None,
                 lost_grace_s: float = LOST_GRACE_S, wait_for_nodes_s: float = WAIT_FOR_NODES_S,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S, ray_log: str | os.PathLike[str] | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"the ray executor needs at least 1 worker, got {workers}")
        if cores_per_eval is not None:  # cores per evaluation: each task asks Ray for that many CPUs
            cpus_per_task = float(check_cores(cores_per_eval))
        if cpus_per_task <= 0:
            raise ValueError(f"cpus_per_task must be positive, got {cpus_per_task}")
        if tasks_per_slot < 1 or crash_attempts < 1:
            raise ValueError(f"tasks_per_slot and crash_attempts must be >= 1, got {tasks_per_slot} and "
                             f"{crash_attempts}")
        self.log = log or _log_stderr
        if address is None and os.environ.get("RAY_ADDRESS"):
            address = os.environ["RAY_ADDRESS"]
            self.log(f"ray: joining the cluster at {address} ($RAY_ADDRESS)"
                     + (f"; --workers {workers} caps the evaluations running at once" if workers else ""))
        if address not in (None, "local"):
            # before Ray's first import: its core reads the setting then, for the GCS clients ray.init makes
            driver_outlives_its_cluster()
        ray = _import_ray()
        from autorobotist.evaluation.ray_nodes import NodePool

        self._ray = ray
        self.timeout_s = timeout_s
        self.address = address
        self.cpus_per_task = float(cpus_per_task)
        self.cores_per_eval = max(1, int(self.cpus_per_task))
        self.crash_attempts = int(crash_attempts)
        self.lost_grace_s = float(lost_grace_s)
        self._owns_runtime = False
        self._lock = threading.Lock()
        self._closed = False
        self._stopping = threading.Event()
        self._noted = False
        """Whether :meth:`run` has checked its jobs' protocols against the cores per evaluation."""
        local = address in (None, "local")
        self.ray_log: RayLog | None = None
        if not ray.is_initialized():
            self.ray_log = RayLog()
            self.ray_log.install(ray)  # before ray.init: its own lines ("Connecting to ...") go there too
            try:
                self._init(ray, address, workers, runtime_env, connect_timeout_s)
                self.ray_log.open(Path(ray_log) if ray_log is not None else default_ray_log(ray))
            except BaseException:
                self.ray_log.uninstall(ray)
                raise
            self.log(f"ray: Ray's own messages go to {self.ray_log.path}")
        self.local = local
        driver = None
        if check_nodes:
            from autorobotist.evaluation.node_check import environment_report

            driver = environment_report(evaluate=True)
        self.driver_report = driver
        # a runtime this executor started has exactly `workers` CPUs: no separate cap
        cap = None if (self._owns_runtime and local) else workers
        self.nodes = NodePool(ray, self.cpus_per_task, driver, tasks_per_slot=tasks_per_slot, max_slots=cap,
                              log=self.log)
        try:
            self._wait_for_first_node(wait_for_nodes_s)
        except BaseException:
            self.close()
            raise
        self.cluster_cpus = sum(n.cpus for n in self.nodes.nodes.values() if n.state == "fit")
        self._crash = _ray_errors(ray, _CRASH_NAMES)
        self._infra = _ray_errors(ray, _INFRA_NAMES)
        self._fn = _streaming(task_fn or evaluate_in_worker)
        self._remote = ray.remote(num_cpus=self.cpus_per_task, max_retries=0, retry_exceptions=False,
                                  num_returns="streaming")(self._fn)
        self._pinned: dict[str, Any] = {}
        self.resubmitted = 0
        """Jobs resubmitted after a worker crash or an infrastructure failure (all calls so far)."""
        self.infra_failures = 0
        """Infrastructure failures seen (never charged to a job)."""

    # ----- start-up -------------------------------------------------------------------------------
    def _init(self, ray: Any, address: str | None, workers: int | None, runtime_env: dict[str, Any] | None,
              connect_timeout_s: float) -> None:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if runtime_env:
            kwargs["runtime_env"] = runtime_env
        where = "a local Ray runtime" if address in (None, "local") else f"the Ray cluster at {address!r}"
        if address not in (None, "local"):
            target = address
            if address == "auto":
                single_local_instance()
                try:
                    from ray._private.services import canonicalize_bootstrap_address

                    target = canonicalize_bootstrap_address(address) or address
                except Exception as exc:
                    raise RayUnavailableError(f"cannot find a Ray cluster for --ray-address auto: {exc}") from exc
            check_reachable(target, connect_timeout_s)
        # ray.init installs a SIGTERM handler that exits with status 15 and a C++ stack dump: keep ours
        # (the CLI's: stop like Ctrl-C, exit 143), as with the pool
        main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.getsignal(signal.SIGTERM) if main_thread else None
        try:
            if address in (None, "local"):
                # Ray runs its workers at nice 15 by default; evaluations are the main work, so a local
                # runtime runs them at normal priority, like the pool (a set RAY_worker_niceness wins)
                os.environ.setdefault("RAY_worker_niceness", "0")
                num_cpus = None  # every CPU of this machine
                if workers is not None:  # `workers` evaluations at once, each of cpus_per_task CPUs
                    num_cpus = max(1, math.ceil(workers * self.cpus_per_task - 1e-9))
                    note = oversubscription_note(workers, self.cores_per_eval) if self.cores_per_eval > 1 else None
                    if note:
                        self.log(note)
                ray.init(address="local", num_cpus=num_cpus, **kwargs)
            else:
                ray.init(address=address, **kwargs)
        except Exception as exc:  # ray.init raises a bare Exception when a local node times out starting
            raise RayUnavailableError(f"cannot start or reach {where}: {type(exc).__name__}: {exc}") from exc
        finally:
            if main_thread and previous is not None:
                signal.signal(signal.SIGTERM, previous)
        self._owns_runtime = True

    def _wait_for_first_node(self, wait_s: float) -> None:
        deadline = time.monotonic() + max(wait_s, 0.0)
        while True:
            self.nodes.refresh(force=True)
            if self.nodes.capacity() > 0 and self.nodes.pending_checks() == 0:
                return
            if self.nodes.capacity() > 0 and time.monotonic() > deadline:
                return  # some fit, others still being checked: they join when their check ends
            settled = self.nodes.pending_checks() == 0 and (
                (self._owns_runtime and self.local)
                or any(n.state == "excluded" for n in self.nodes.nodes.values()))
            if time.monotonic() > deadline or settled:  # every node checked and none fit: no use waiting
                exc = RayUnavailableError(f"no node of the Ray cluster can evaluate: {self.nodes.describe()}")
                exc.nodes = list(self.nodes.nodes.values())  # type: ignore[attr-defined]  # for doctor's table
                raise exc
            time.sleep(0.2)

    # ----- capacity (followed by the shared executor) ---------------------------------------------
    @property
    def workers(self) -> int:  # type: ignore[override]
        """Evaluations that can run at once now (at least 1, for callers that size by it)."""
        self.nodes.refresh()
        return max(1, self.nodes.capacity())

    def capacity(self) -> int:
        """Slots of the fit nodes now (0 when none)."""
        self.nodes.refresh()
        return self.nodes.capacity()

    def dispatch_slots(self) -> int:
        """How many :meth:`run` calls of one job each can usefully be in flight (slots × tasks per slot)."""
        self.nodes.refresh()
        return self.nodes.dispatch_limit()

    # ----- running --------------------------------------------------------------------------------
    def _submit(self, job: EvalJob, node: Any) -> Any:
        remote = self._pinned.get(node.node_id)
        if remote is None:  # one handle per node, built once (options() costs a few hundred µs)
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            remote = self._remote.options(scheduling_strategy=NodeAffinitySchedulingStrategy(node.node_id, soft=False))
            with self._lock:
                self._pinned[node.node_id] = remote
        return remote.remote(with_cores(job, self.cores_per_eval))

    def _release(self, att: _Attempt) -> None:
        if not att.released:
            att.released = True
            self.nodes.release(att.node)

    def _infra_failure(self, att: _Attempt, why: str, own_fault: bool) -> None:
        """Count an infrastructure failure of ``att``'s job; exclude its node when the failure is the node's."""
        with self._lock:
            self.infra_failures += 1
        if own_fault:
            self.nodes.exclude(att.node, why)
        else:
            self.nodes.refresh(force=True)

    def run(self, jobs: Sequence[EvalJob]) -> Iterator[tuple[int, EvalResult]]:
        ray = self._ray
        if self._closed:
            raise RuntimeError("the ray executor is closed")
        if not self._noted and jobs:
            self._noted = True
            note = single_core_note(jobs, self.cores_per_eval, self.workers, self.cluster_cpus)
            if note:
                self.log(note)
        pending: deque[int] = deque(range(len(jobs)))
        inflight: dict[Any, _Attempt] = {}
        crashes: dict[int, int] = {}
        infra: dict[int, int] = {}
        idle_since: float | None = None

        def retry(att: _Attempt, kind: str, why: str) -> EvalResult | None:
            """Put the job back (None) or give the error result / raise when its attempts are used up."""
            i = att.index
            if kind == "infra":
                infra[i] = infra.get(i, 0) + 1
                if infra[i] >= INFRA_RETRIES:
                    raise RayClusterError(f"evaluation {jobs[i].tag or i} failed {infra[i]} times for reasons of "
                                          f"the cluster, not the body (last: {why}); nodes: {self.nodes.describe()}")
            else:
                crashes[i] = crashes.get(i, 0) + 1
                if crashes[i] >= self.crash_attempts:
                    return EvalResult(jobs[i], None, f"ray worker died ({why}) on all {crashes[i]} attempts",
                                      time.perf_counter() - (att.started or att.submitted),
                                      details={"attempts": crashes[i]})
            with self._lock:
                self.resubmitted += 1
            pending.appendleft(i)
            return None

        try:
            while (pending or inflight) and not self._stopping.is_set():
                self.nodes.refresh()
                if self.nodes.lost_for() > CLUSTER_LOST_S:
                    raise RayClusterError(f"the Ray cluster is gone (no node alive or no answer for "
                                          f"{CLUSTER_LOST_S:g} s): {self.nodes.describe()}")
                for gen, att in list(inflight.items()):  # on a node that left: lost, even before Ray says so
                    gone = att.node.gone_at
                    if att.node.state == "gone" and gone is not None and time.monotonic() - gone > NODE_GONE_S:
                        del inflight[gen]
                        self._release(att)
                        _cancel(ray, gen)
                        self._infra_failure(att, f"node {att.node.name} left", False)
                        retry(att, "infra", f"node {att.node.name} left the cluster")
                while pending:
                    node = self.nodes.acquire()
                    if node is None:
                        break
                    i = pending.popleft()
                    try:
                        ref = self._submit(jobs[i], node)
                    except BaseException:
                        self.nodes.release(node)
                        pending.appendleft(i)
                        raise
                    inflight[ref] = _Attempt(i, time.perf_counter(), node)
                if not inflight:
                    now = time.perf_counter()
                    if self.nodes.capacity() == 0 and self.nodes.pending_checks() == 0:
                        idle_since = idle_since if idle_since is not None else now
                        if now - idle_since > self.lost_grace_s:
                            raise RayClusterError(f"no Ray node could take an evaluation for {self.lost_grace_s:g} s: "
                                                  f"{self.nodes.describe()}")
                    else:
                        idle_since = None
                    time.sleep(POLL_S)
                    continue
                idle_since = None
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=POLL_S)
                if ready:  # take everything that is ready now, not just the first
                    more, _ = ray.wait(list(inflight), num_returns=len(inflight), timeout=0)
                    ready = list(dict.fromkeys([*ready, *more]))
                for gen in ready:
                    att = inflight[gen]
                    job = jobs[att.index]
                    now = time.perf_counter()
                    elapsed = now - (att.started if att.started is not None else att.submitted)
                    result: EvalResult | None = None
                    try:
                        value = ray.get(next(gen))
                    except StopIteration:
                        result = EvalResult(job, None, "ray task ended without a result", elapsed)
                    except ray.exceptions.TaskCancelledError:
                        result = EvalResult(job, None, "ray task was cancelled", elapsed)
                    except ray.exceptions.RayTaskError as exc:  # an exception escaped task_fn (or its imports)
                        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                        # run_job turns the body's exceptions into error results: what escapes is the
                        # worker's environment (the task function or its imports cannot be loaded)
                        if isinstance(cause, ImportError) or "ModuleNotFoundError" in str(exc) \
                                or "ImportError" in str(exc):
                            del inflight[gen]
                            self._release(att)
                            self._infra_failure(att, f"cannot import in the worker: {_first_line(exc)}", True)
                            retry(att, "infra", _first_line(exc))
                            continue
                        result = EvalResult(job, None, f"{type(cause).__name__}: {cause}", elapsed)
                    except self._crash as exc:
                        del inflight[gen]
                        self._release(att)
                        if not self.nodes.is_alive(att.node):  # the node died, not the body's worker
                            self._infra_failure(att, _first_line(exc), False)
                            retry(att, "infra", f"node {att.node.name} lost: {_first_line(exc)}")
                            continue
                        result = retry(att, "crash", _first_line(exc))
                        if result is None:
                            continue
                        yield att.index, result
                        continue
                    except (*self._infra, ray.exceptions.RayError) as exc:
                        del inflight[gen]
                        self._release(att)
                        own = isinstance(exc, ray.exceptions.RaySystemError)
                        self._infra_failure(att, f"ray system error: {_first_line(exc)}", own)
                        retry(att, "infra", _first_line(exc))
                        continue
                    else:
                        if isinstance(value, tuple) and value and value[0] == STARTED:
                            if att.started is None:
                                att.started = now
                            problem = self._fingerprint_problem(value)
                            if problem:
                                del inflight[gen]
                                self._release(att)
                                _cancel(ray, gen)
                                self._infra_failure(att, problem, True)
                                retry(att, "infra", problem)
                            continue
                        if not isinstance(value, EvalResult):
                            result = EvalResult(job, None, f"ray task returned {type(value).__name__}, "
                                                           "expected an EvalResult", elapsed)
                        elif value.infrastructure:  # its machinery failed (a PPO env helper): not the body's
                            with self._lock:
                                self.infra_failures += 1
                            crashes[att.index] = crashes.get(att.index, 0) + 1
                            result = gave_up(value, crashes[att.index])
                            if crashes[att.index] < self.crash_attempts:  # again, never charged
                                del inflight[gen]
                                self._release(att)
                                with self._lock:
                                    self.resubmitted += 1
                                pending.appendleft(att.index)
                                continue
                        else:
                            result = value
                            n = crashes.get(att.index, 0) + infra.get(att.index, 0)
                            if n:
                                result.details = {**result.details, "ray_submissions": n + 1}
                    del inflight[gen]
                    self._release(att)
                    assert result is not None
                    yield att.index, result
                if self.timeout_s is not None:
                    now = time.perf_counter()
                    for gen, att in list(inflight.items()):
                        if att.started is not None and now - att.started > self.timeout_s:
                            del inflight[gen]
                            self._release(att)
                            _cancel(ray, gen)
                            yield att.index, EvalResult(
                                jobs[att.index], None, f"timeout: evaluation exceeded {self.timeout_s:g} s",
                                now - att.started)
        finally:
            # the caller stopped early, was interrupted, or we are done: nothing may keep running
            for gen, att in inflight.items():
                self._release(att)
                _cancel(ray, gen)  # best effort; nothing after close()

    def _fingerprint_problem(self, mark: tuple[Any, ...]) -> str | None:
        """Why a worker's started mark shows it must not evaluate (another code hash or simulator), or None."""
        if self.driver_report is None or len(mark) < 4:
            return None
        _, _node, code, sim = mark[:4]
        if code != self.driver_report.get("code_hash"):
            return f"the worker runs other code (code hash {code} != driver's {self.driver_report.get('code_hash')})"
        if sim != self.driver_report.get("simulator"):
            return f"the worker runs another simulator build ({sim} != driver's {self.driver_report.get('simulator')})"
        return None

    def interrupt(self) -> None:
        """Make every ``run()`` in progress stop within one poll (``POLL_S``), cancelling its tasks in
        flight; called before :meth:`close` when the experiment is interrupted, so no thread is inside
        a Ray call when the runtime shuts down."""
        self._stopping.set()

    def close(self) -> None:
        """Shut down the local runtime this executor started (a joined cluster is left running)."""
        if self._closed:
            return
        self._closed = True
        if self._owns_runtime and self._ray.is_initialized():
            self._ray.shutdown()
        if self.ray_log is not None:
            self.ray_log.uninstall(self._ray)
