"""The Ray cluster's nodes as the Ray executor sees them: checked, fit or excluded, and their slots.

:class:`NodePool` follows the cluster (its node table, read every ``refresh_s``: :func:`_node_table`):

- A node that appears (at start or later) is *checked* first: one task pinned to it runs
  :func:`~autorobotist.evaluation.node_check.environment_report` (imports, versions, simulator build,
  code hash, one tiny real evaluation) and the report is compared with the driver's.  Only a node
  whose report matches becomes *fit* and gets ``int(CPUs // cpus_per_task)`` slots.  A node whose
  check fails (it cannot import the package: the task fails to deserialise; another code hash; a
  stock simulator; the check times out) is *excluded*, named once on the log, and never gets work.
- A node that leaves (dead in the node table) loses its slots; its evaluations come back as
  infrastructure failures and are resubmitted elsewhere by the executor.
- A node without CPUs (a 0-CPU head) gets no slots and no check.
- Evaluations are pinned to a fit node with a free slot (:meth:`acquire`): the executor, not Ray,
  places them, so an excluded node never takes a task.  ``tasks_per_slot`` > 1 keeps that many
  tasks queued per slot on the node (the next one starts without a round trip to the driver).

Thread-safe: the executor's :meth:`~autorobotist.evaluation.ray_executor.RayExecutor.run` calls run
in several threads at once.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

Log = Callable[[str], None]


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def node_report_task() -> dict[str, Any]:
    """The check run on a node (as a Ray task): its environment report, with its Ray node id."""
    import ray

    from autorobotist.evaluation.node_check import environment_report

    # no torch import here (its version comes from the package metadata): a check worker that
    # imported torch made every later evaluation task on its node ~20 ms slower (bench_dispatch.py)
    rep = environment_report(evaluate=True)
    rep["node_id"] = ray.get_runtime_context().get_node_id()
    return rep


@dataclass
class Node:
    """One Ray node: ``state`` is ``checking``, ``fit``, ``excluded``, ``gone`` or ``no-cpus``."""

    node_id: str
    ip: str
    cpus: float
    slots: int
    state: str = "checking"
    reason: str = ""
    inflight: int = 0
    probe: Any = None
    probe_started: float = 0.0
    report: dict[str, Any] = field(default_factory=dict)
    gone_at: float | None = None
    """``time.monotonic()`` when the node was seen leaving."""

    @property
    def name(self) -> str:
        return f"{self.ip} ({self.node_id[:8]})"


class NodePool:
    """Membership, checks and slot accounting of the cluster's nodes (see the module docstring)."""

    def __init__(self, ray: Any, cpus_per_task: float, driver_report: dict[str, Any] | None,
                 tasks_per_slot: int = 1, max_slots: int | None = None, probe_timeout_s: float = 180.0,
                 refresh_s: float = 2.0, log: Log | None = _stderr):
        self._ray = ray
        self.cpus_per_task = float(cpus_per_task)
        self.driver_report = driver_report
        """The driver's report; None = no check (every node with CPUs is fit at once)."""
        self.tasks_per_slot = max(1, int(tasks_per_slot))
        self.max_slots = max_slots
        """Cap on the slots of all nodes together (``--workers``); None = the cluster's."""
        self.probe_timeout_s = probe_timeout_s
        self.refresh_s = refresh_s
        self.log: Log = log or (lambda msg: None)
        self.nodes: dict[str, Node] = {}
        self._lock = threading.RLock()
        self._last_refresh = -1e9
        self.inflight = 0
        self.refresh_error: str | None = None
        """Why the last reading of the node table failed (None: it worked)."""
        self._lost_since: float | None = None
        self.call_timeout_s = 5.0
        """Longest wait for one reading of the node table."""
        self._call: tuple[threading.Event, dict[str, Any]] | None = None

    # ----- membership -----------------------------------------------------------------------------
    def _list_nodes(self) -> list[dict[str, Any]] | None:
        """The cluster's nodes (:func:`_node_table`) in a helper thread, waited for at most
        ``call_timeout_s``; None when it failed or gave no answer (``refresh_error`` says which)."""
        with self._lock:
            call = self._call
            if call is None or call[0].is_set():
                done, box = threading.Event(), {}

                def list_nodes() -> None:
                    try:
                        box["value"] = _node_table(self._ray, self.call_timeout_s)
                    except Exception as exc:
                        box["error"] = exc
                    done.set()

                threading.Thread(target=list_nodes, name="ray-nodes", daemon=True).start()
                call = self._call = (done, box)
        done, box = call
        if not done.wait(self.call_timeout_s):
            self.refresh_error = f"the cluster's GCS gave no answer within {self.call_timeout_s:g} s"
            return None
        if "error" in box:
            exc = box["error"]
            self.refresh_error = f"{type(exc).__name__}: {exc}"
            return None
        return list(box["value"])

    def refresh(self, force: bool = False) -> None:
        """Re-read the cluster's nodes (at most every ``refresh_s`` unless ``force``) and collect checks."""
        with self._lock:
            now = time.monotonic()
            if not force and now - self._last_refresh < self.refresh_s:
                return
            self._last_refresh = now
        listing = self._list_nodes()  # without the lock: other threads go on placing work meanwhile
        with self._lock:
            now = time.monotonic()
            if listing is None:  # the GCS is gone or hangs: no node is reachable
                for n in self.nodes.values():
                    if n.state == "fit":
                        n.state, n.reason, n.gone_at = "gone", "cluster unreachable", now
                self._track_lost(now)
                return
            self.refresh_error = None
            seen = set()
            for info in listing:
                nid = str(info.get("NodeID"))
                seen.add(nid)
                alive = bool(info.get("Alive"))
                node = self.nodes.get(nid)
                if not alive:
                    if node is not None and node.state not in ("gone", "excluded"):
                        if node.state == "fit":
                            self.log(f"ray: node {node.name} left the cluster ({node.slots} slots fewer)")
                        node.state, node.reason, node.gone_at = "gone", "left the cluster", now
                    continue
                if node is not None:
                    if node.state == "gone":  # back (after a GCS hiccup, or restarted): checked again
                        node.gone_at = None
                        self.log(f"ray: node {node.name} is back")
                        self._admit(node)
                    continue
                cpus = float((info.get("Resources") or {}).get("CPU", 0.0))
                node = Node(nid, str(info.get("NodeManagerAddress", "?")), cpus, int(cpus // self.cpus_per_task))
                self.nodes[nid] = node
                self._admit(node)
            for nid, node in self.nodes.items():
                if nid not in seen and node.state not in ("gone", "excluded"):
                    node.state, node.reason, node.gone_at = "gone", "no longer listed", now
            self._collect_checks()
            self._track_lost(now)

    def _admit(self, node: Node) -> None:
        """A node seen alive: no slots without CPUs, else fit at once (no check) or checked first."""
        if node.slots < 1:
            node.state, node.reason = "no-cpus", f"{node.cpus:g} CPUs (< {self.cpus_per_task:g} per task)"
        elif self.driver_report is None:
            node.state, node.reason = "fit", ""
        else:
            node.reason = ""
            self._start_check(node)

    def _track_lost(self, now: float) -> None:
        alive = self.refresh_error is None and any(n.state != "gone" for n in self.nodes.values())
        if alive:
            self._lost_since = None
        elif self._lost_since is None:
            self._lost_since = now

    def lost_for(self) -> float:
        """Seconds since the last node left or the cluster stopped answering (0: it is there)."""
        with self._lock:
            return 0.0 if self._lost_since is None else time.monotonic() - self._lost_since

    def _start_check(self, node: Node) -> None:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        ray = self._ray
        task = ray.remote(num_cpus=self.cpus_per_task, max_retries=0,
                          scheduling_strategy=NodeAffinitySchedulingStrategy(node.node_id, soft=False)
                          )(node_report_task)
        node.probe, node.probe_started, node.state = task.remote(), time.monotonic(), "checking"

    def _collect_checks(self) -> None:
        from autorobotist.evaluation.node_check import compare_reports

        ray = self._ray
        checking = [n for n in self.nodes.values() if n.state == "checking" and n.probe is not None]
        if not checking:
            return
        ready, _ = ray.wait([n.probe for n in checking], num_returns=len(checking), timeout=0)
        ready_set = set(ready)
        for node in checking:
            if node.probe in ready_set:
                try:
                    rep = ray.get(node.probe)
                except Exception as exc:
                    self.exclude(node, f"the check failed: {_first_line(exc)}")
                    continue
                node.report = dict(rep)
                diffs = compare_reports(self.driver_report or {}, node.report)
                if diffs:
                    self.exclude(node, "differs from the driver: " + "; ".join(diffs))
                else:
                    node.state, node.probe = "fit", None
                    self.log(f"ray: node {node.name} is fit: {node.slots} slots")
            elif time.monotonic() - node.probe_started > self.probe_timeout_s:
                self.exclude(node, f"the check did not finish within {self.probe_timeout_s:g} s")
                with contextlib.suppress(Exception):
                    ray.cancel(node.probe, force=True)

    def exclude(self, node: Node | str, reason: str) -> None:
        """Take ``node`` out of the cluster for this executor (named once on the log)."""
        with self._lock:
            if isinstance(node, str):
                found = self.nodes.get(node)
                if found is None:
                    return
                node = found
            if node.state == "excluded":
                return
            node.state, node.reason, node.probe = "excluded", reason, None
            self.log(f"ray: node {node.name} excluded: {reason}")

    # ----- slots ----------------------------------------------------------------------------------
    def fit_nodes(self) -> list[Node]:
        with self._lock:
            return [n for n in self.nodes.values() if n.state == "fit"]

    def capacity(self) -> int:
        """Evaluations that can run at once: the slots of the fit nodes (capped by ``max_slots``)."""
        slots = sum(n.slots for n in self.fit_nodes())
        return min(slots, self.max_slots) if self.max_slots is not None else slots

    def dispatch_limit(self) -> int:
        """Evaluations that may be in flight at once (running or queued on a node)."""
        if self.max_slots is not None:
            return self.capacity()
        return self.capacity() * self.tasks_per_slot

    def pending_checks(self) -> int:
        with self._lock:
            return sum(n.state == "checking" for n in self.nodes.values())

    def acquire(self) -> Node | None:
        """A fit node with a free slot (the least loaded), its in-flight count raised; None = none free."""
        with self._lock:
            if self.inflight >= self.dispatch_limit():
                return None
            best: Node | None = None
            for n in self.nodes.values():
                if n.state != "fit" or n.inflight >= n.slots * self.tasks_per_slot:
                    continue
                if best is None or n.inflight / n.slots < best.inflight / best.slots:
                    best = n
            if best is not None:
                best.inflight += 1
                self.inflight += 1
            return best

    def release(self, node: Node) -> None:
        with self._lock:
            node.inflight = max(0, node.inflight - 1)
            self.inflight = max(0, self.inflight - 1)

    def is_alive(self, node: Node) -> bool:
        """Whether ``node`` is still in the cluster (forces a refresh)."""
        self.refresh(force=True)
        return node.state in ("fit", "excluded", "checking")

    def describe(self) -> str:
        """One line per node: name, CPUs, state and reason."""
        with self._lock:
            rows = [f"{n.name}: {n.cpus:g} CPUs, {n.state}" + (f" ({n.reason})" if n.reason else "")
                    for n in self.nodes.values()]
        if self.refresh_error:
            rows.append(f"cluster unreachable: {self.refresh_error}")
        return "; ".join(rows) or "no nodes"


def _node_table(ray: Any, timeout_s: float) -> list[dict[str, Any]]:
    """The cluster's nodes as ``ray.nodes()`` lists them (``NodeID``, ``Alive``, ``NodeManagerAddress``,
    ``Resources``), read through the driver's GCS client with a deadline of ``timeout_s``.

    Not ``ray.nodes()`` itself: its C++ side (``GlobalStateAccessor::GetAllNodeInfo``) waits without a
    deadline and *aborts the process* (a failed ``RAY_CHECK``, a native stack dump) when the GCS call
    fails, which is what a lost cluster makes it do.  The GCS client's call raises a Python exception
    instead.  Falls back to ``ray.nodes()`` on a Ray without that client call."""
    try:
        client = ray._private.worker.global_worker.gcs_client
        get_all = client.get_all_node_info
    except AttributeError:
        return list(ray.nodes())
    rows = []
    for node_id, info in get_all(timeout=timeout_s).items():
        rows.append({"NodeID": node_id.hex() if hasattr(node_id, "hex") else str(node_id),
                     "Alive": info.state == 0,  # GcsNodeInfo.ALIVE
                     "NodeManagerAddress": info.node_manager_address,
                     "Resources": dict(info.resources_total)})
    return rows


def _first_line(exc: BaseException) -> str:
    cause = getattr(exc, "cause", None)
    text = str(cause if cause is not None else exc).strip()
    # a RayTaskError / RaySystemError renders a traceback: keep its last line (the exception itself)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    last = lines[-1].strip() if lines else ""
    return f"{type(exc).__name__}: {last}"[:400]

