"""Several runs in flight, one thread each, with dependencies, against one shared executor.

:func:`run_tasks` runs one thread per run, at most ``parallel`` at a time, honouring dependencies
between runs (a 10×10 transfer run starts when its 5×5 source finished).  A run that raises is
recorded as failed and its dependants as blocked; the other runs go on.  Each run's thread gets its
own proxy of the :class:`~autorobotist.evaluation.shared.SharedExecutor`
(see that module for how the workers are shared).
"""

from __future__ import annotations

import os
import queue
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from autorobotist.evaluation.engine import Executor
from autorobotist.evaluation.shared import ExecutorClosedError, SharedExecutor


@dataclass
class RunTask:
    """One unit of work for :func:`run_tasks`: ``fn(executor)`` runs (or resumes) one run."""

    key: str
    """Unique name (the run's folder name)."""
    fn: Callable[[Executor], Any]
    """Called in the task's own thread with a proxy of the shared executor; its value is kept."""
    deps: tuple[str, ...] = ()
    """Keys that must have finished successfully first (keys not among the tasks count as done)."""


@dataclass
class TaskOutcome:
    """How one :class:`RunTask` ended: ``done``, ``failed``, ``blocked`` (a dependency did not
    finish) or ``interrupted`` (the shared executor was aborted)."""

    key: str
    status: str
    value: Any = None
    error: str | None = None
    wall_s: float = 0.0


EventHook = Callable[[str, str, "TaskOutcome | None"], None]
"""``hook(event, key, outcome)`` with event ``start`` (outcome None), ``done``, ``failed``, ``blocked``,
``interrupted``, or ``heartbeat`` (key "", outcome None)."""


def run_tasks(tasks: Sequence[RunTask], shared: SharedExecutor, parallel: int,
              on_event: EventHook | None = None, heartbeat_s: float | None = None) -> dict[str, TaskOutcome]:
    """Run ``tasks`` with at most ``parallel`` in flight, in the given order as dependencies allow.

    Returns ``key -> TaskOutcome`` for every task.  On KeyboardInterrupt the shared executor is
    aborted, running tasks get a few seconds to stop between two store writes, and the interrupt
    propagates.
    """
    if parallel < 1:
        raise ValueError(f"parallel must be >= 1, got {parallel}")
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("run_tasks: task keys must be unique")
    known = set(keys)
    hook: EventHook = on_event or (lambda event, key, outcome: None)
    waiting = list(tasks)
    outcomes: dict[str, TaskOutcome] = {}
    done_q: queue.Queue[TaskOutcome] = queue.Queue()
    running: dict[str, threading.Thread] = {}

    def worker(task: RunTask) -> None:
        t0 = time.perf_counter()
        try:
            value = task.fn(shared.executor(task.key))
            out = TaskOutcome(task.key, "done", value, None, time.perf_counter() - t0)
        except ExecutorClosedError as exc:
            out = TaskOutcome(task.key, "interrupted", None, str(exc), time.perf_counter() - t0)
        except Exception as exc:
            out = TaskOutcome(task.key, "failed", None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
            if os.environ.get("AUTOROBOTIST_DEBUG"):
                traceback.print_exc()
        done_q.put(out)

    def schedule() -> None:
        progress = True
        while progress:
            progress = False
            for task in list(waiting):
                deps = [d for d in task.deps if d in known]
                bad = [d for d in deps if d in outcomes and outcomes[d].status != "done"]
                if bad:
                    waiting.remove(task)
                    why = ", ".join(f"{d} {outcomes[d].status}" for d in bad)
                    outcomes[task.key] = TaskOutcome(task.key, "blocked", None, f"dependency not finished: {why}")
                    hook("blocked", task.key, outcomes[task.key])
                    progress = True
                    continue
                if len(running) >= parallel or any(d not in outcomes for d in deps):
                    continue
                waiting.remove(task)
                th = threading.Thread(target=worker, args=(task,), name=f"run-{task.key}", daemon=True)
                running[task.key] = th
                th.start()
                hook("start", task.key, None)

    last_beat = time.monotonic()
    try:
        schedule()
        while running or waiting:
            if not running:  # nothing can start: every waiting task depends on something unscheduled
                for task in waiting:
                    outcomes[task.key] = TaskOutcome(task.key, "blocked", None, "dependency cycle")
                    hook("blocked", task.key, outcomes[task.key])
                waiting.clear()
                break
            try:
                out = done_q.get(timeout=0.5)
            except queue.Empty:
                if heartbeat_s is not None and time.monotonic() - last_beat >= heartbeat_s:
                    last_beat = time.monotonic()
                    hook("heartbeat", "", None)
                continue
            running.pop(out.key).join()
            outcomes[out.key] = out
            hook(out.status, out.key, out)
            schedule()
    except KeyboardInterrupt:
        shared.close(abort=True)
        deadline = time.monotonic() + 10.0
        for key, th in running.items():
            th.join(max(0.0, deadline - time.monotonic()))
            outcomes.setdefault(key, TaskOutcome(key, "interrupted", None, "interrupted"))
        while not done_q.empty():
            out = done_q.get_nowait()
            outcomes[out.key] = out
        raise
    return outcomes
