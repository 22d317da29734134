"""Is this process fit to evaluate bodies exactly as the driver would?  (No Ray here.)

:func:`environment_report` describes the evaluation environment of the calling process: Python,
the library versions that affect fitness, the simulator build, a hash of the installed
``autorobotist`` package's files (:func:`code_hash`) and the fitness of one tiny real evaluation
(:func:`probe_job`: a 20-step open-loop episode of a fixed body, through the simulator), and whether a
PPO env helper starts and steps that body's env as this process does (:func:`probe_helper`: what an
evaluation on several cores needs).
:func:`compare_reports` lists how a worker's report differs from the driver's.  The Ray executor
runs the report on every node before the node takes work and excludes a node that differs
(:mod:`autorobotist.evaluation.ray_nodes`); ``autorobotist doctor`` prints it.

A stale copy of the code, another simulator build or an EvoGym that cannot simulate would give
other fitness values than the driver's: such a node must never evaluate.  Keys compared:
:data:`MUST_MATCH`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import platform
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from autorobotist.evaluation.protocols.base import cpu_model
from autorobotist.evaluation.types import EvalJob

MUST_MATCH = ("python", "autorobotist", "code_hash", "numpy", "gymnasium", "evogym", "torch", "simulator",
              "probe_fitness", "probe_helper")
"""Report keys a worker must share with the driver (``ray`` is compared too when both have it).  ``cpu`` is
reported, not compared: a PPO fitness repeats bit for bit only on the same kind of CPU, and every result
records the CPU that computed it (``details["cpu"]``), but a driver need not run on its workers' kind."""


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """sha256 (16 hex) over the relative paths and bytes of the installed package's ``*.py`` and ``*.json``
    files (the code and the task layouts: what can change a fitness).

    Only files a wheel ships are read, so an editable install and a wheel of the same commit hash alike.
    """
    import autorobotist

    root = Path(autorobotist.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".json")):
        rel = f.relative_to(root)
        if "__pycache__" in rel.parts:
            continue
        h.update(rel.as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def probe_job() -> EvalJob:
    """The tiny real evaluation of the check: one structured gait, a 20-step episode, 5×5 Walker."""
    import numpy as np

    from autorobotist.design.body import Body
    from autorobotist.evaluation.protocols import make_protocol

    grid = np.array([[3, 3, 3, 3, 3], [3, 1, 1, 1, 3], [3, 1, 0, 1, 3], [3, 0, 0, 0, 3], [4, 0, 0, 0, 4]],
                    dtype=np.int8)
    params = make_protocol("open-loop", {"n_structured": 1, "n_random": 0, "cem_iterations": 0,
                                         "screen_steps": None, "episode_steps": 20}).params()
    return EvalJob(Body(grid), "Walker-v0", 5, "open-loop", params, 0, tag="node-check")


def probe_helper() -> str:
    """Start one PPO env helper (as an evaluation on several cores does), reset and step the probe body's
    env there and here: ``"ok"`` when it starts and gives this process's bits, else one line saying what
    went wrong (``"error: ..."``)."""
    import numpy as np

    from autorobotist.evaluation.protocols.ppo_envs import EnvGroup, _RemoteGroup

    job = probe_job()
    helper: _RemoteGroup | None = None
    local: EnvGroup | None = None
    try:
        helper = _RemoteGroup()
        helper.init(job.task, job.size, job.body, 1.0, 1)
        local = EnvGroup(job.task, job.size, job.body, 1.0, 1)
        helper.wait_ready()
        helper.send(("reset", [0]))
        theirs = helper.recv("obs")[1]
        helper.obs_dim = theirs.shape[1]
        mine = local.reset([0])
        actions = np.full((1, local.envs[0].low.shape[0]), 0.5)
        helper.send_step(actions)
        same = theirs.tobytes() == mine.tobytes() and all(
            a.dtype == b.dtype and a.tobytes() == b.tobytes()
            for a, b in zip(helper.recv_step(), local.step(actions), strict=True))
        return "ok" if same else "error: the helper's env step gives other bits than this process's"
    except Exception as exc:
        return f"error: {type(exc).__name__}: {exc}"
    finally:
        if helper is not None:
            helper.close(report=False)
        if local is not None:
            local.close()


def _version(name: str) -> str:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:
        return "missing"


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """File descriptor 1 to /dev/null (EvoGym's C++ core prints a banner there on the first simulation)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no stdout at all
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def environment_report(evaluate: bool = True) -> dict[str, Any]:
    """What this process would evaluate with; ``evaluate`` also runs :func:`probe_job` (≈ 0.1 s) and
    :func:`probe_helper` (about a second: a helper process's start)."""
    import autorobotist

    rep: dict[str, Any] = {
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "executable": sys.executable,
        "autorobotist": autorobotist.__version__,
        "package_path": str(Path(autorobotist.__file__).resolve().parent),
        "code_hash": code_hash(),
        "numpy": _version("numpy"),
        "gymnasium": _version("gymnasium"),
        "evogym": _version("evogym"),
        "torch": _version("torch"),
        "cpu": cpu_model(),
    }
    ray_version = _version("ray")
    if ray_version != "missing":
        rep["ray"] = ray_version
    try:
        from autorobotist.evaluation.simulator import simulator_build

        rep["simulator"] = simulator_build()
    except Exception as exc:
        rep["simulator"] = f"error: {type(exc).__name__}: {exc}"
    if evaluate:
        from autorobotist.evaluation.worker import run_job

        with _quiet_stdout():
            result = run_job(probe_job())
        rep["probe_fitness"] = result.fitness if result.ok else f"error: {result.error}"
        rep["probe_helper"] = probe_helper()
    return rep


def compare_reports(driver: dict[str, Any], worker: dict[str, Any]) -> list[str]:
    """How ``worker`` differs from ``driver`` in :data:`MUST_MATCH` (and ``ray``): ``"key: worker != driver"``."""
    keys = list(MUST_MATCH) + (["ray"] if "ray" in driver and "ray" in worker else [])
    out = []
    for k in keys:
        if k in driver and worker.get(k) != driver[k]:
            out.append(f"{k} {worker.get(k, 'missing')!s} != driver's {driver[k]!s}")
    return out


def mixed_cpu_note(reports: list[dict[str, Any]]) -> str | None:
    """A one-line warning when the nodes of ``reports`` (fit nodes' reports) have several kinds of CPU, else None."""
    kinds = sorted({str(rep.get("cpu", "unknown CPU")) for rep in reports})
    if len(kinds) < 2:
        return None
    return (f"note: the fit nodes have {len(kinds)} kinds of CPU ({'; '.join(kinds)}): a PPO fitness computed on one "
            "kind can differ in its last bits from one computed on another, so a rerun need not repeat a run's "
            "numbers bit for bit; every result records its CPU (details 'cpu')")
