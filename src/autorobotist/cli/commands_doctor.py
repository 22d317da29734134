"""``autorobotist doctor``: is this machine (and every node of a Ray cluster) fit to evaluate?"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from autorobotist.cli.common import CLIError, command, seconds


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ray-address", default=None, metavar="auto|ADDR",
                   help="also check every node of this Ray cluster (default: $RAY_ADDRESS when set, else only "
                        "this machine)")
    p.add_argument("--cpus-per-task", type=float, default=1.0, metavar="N",
                   help="CPUs of one evaluation task (a node's slots = its CPUs // N; default 1)")
    p.add_argument("--wait", type=seconds, default=180.0, metavar="S",
                   help="longest wait for the nodes' checks (seconds, default 180)")
    p.add_argument("--llm", nargs="?", const="", default=None, metavar="SPEC",
                   help="check the LLM endpoint instead (OPENAI_BASE_URL / OPENAI_API_KEY): the model it serves, its "
                        "context, one test completion, as run does before it starts; SPEC as run --llm (default: "
                        "the backend a run would use)")
    p.add_argument("--llm-context", type=int, default=None, metavar="TOKENS",
                   help="with --llm: the server's context length, where the server does not state it")


def _node_line(n: Any) -> str:
    """``node NAME: C CPUs (CPU model), fit, N slots`` / ``EXCLUDED: why`` / ``no CPUs``."""
    what = {"fit": f"fit, {n.slots} slots", "no-cpus": "no CPUs: runs no evaluation"}.get(n.state)
    what = what or f"{n.state.upper()}: {n.reason}"
    cpu = (n.report or {}).get("cpu") if isinstance(n.report, dict) else None
    return f"node {n.name}: {n.cpus:g} CPUs" + (f" ({cpu})" if cpu else "") + f", {what}"


def _check_llm(spec: str, context: int | None) -> int:
    """``doctor --llm``: probe the endpoint a run would use; 0 when it can run the agent, 1 when not."""
    from autorobotist.llm import OFFLINE_LABEL, default_backend_spec
    from autorobotist.llm.preflight import LLMPreflightError
    from autorobotist.run.services import preflight_llm

    spec = spec or default_backend_spec()
    if not spec.startswith("openai"):
        print(f"LLM backend {spec}: nothing to probe"
              + (f" ({OFFLINE_LABEL}; set OPENAI_BASE_URL for a local server, or OPENAI_API_KEY)"
                 if spec == "offline" else ""))
        return 0
    try:
        result = preflight_llm(spec, {"context_tokens": context} if context else None)
    except LLMPreflightError as exc:
        print(f"LLM endpoint FAILED: {exc}")
        return 1
    assert result is not None
    print(result.line())
    for warning in result.warnings:
        print(f"WARNING: {warning}")
    return 0


def _describe(rep: dict[str, Any]) -> str:
    keys = ("python", "autorobotist", "code_hash", "simulator", "evogym", "torch", "numpy", "ray", "cpu")
    return ", ".join(f"{k} {rep[k]}" for k in keys if k in rep)


@command("doctor", "Check that this machine and every node of a Ray cluster evaluate exactly as this one does.",
         _configure)
def cmd_doctor(args: argparse.Namespace) -> int:
    import math
    import os

    from autorobotist.evaluation.node_check import environment_report, mixed_cpu_note

    if not math.isfinite(args.cpus_per_task) or args.cpus_per_task <= 0:
        raise CLIError(f"--cpus-per-task must be a finite number > 0, got {args.cpus_per_task:g}")
    if args.llm is not None:
        return _check_llm(args.llm, args.llm_context)
    rep = environment_report(evaluate=True)
    probe = rep.get("probe_fitness")
    ok_here = isinstance(probe, float)
    print(f"this machine ({rep['host']}): {_describe(rep)}; "
          f"check evaluation {'ok' if ok_here else 'FAILED: ' + str(probe)}")
    address = args.ray_address or os.environ.get("RAY_ADDRESS") or None
    if address is None:
        if not ok_here:
            return 1
        print("no Ray cluster given (--ray-address): only this machine was checked")
        return 0
    from autorobotist.evaluation.ray_executor import RayExecutor, RayUnavailableError

    try:
        ex = RayExecutor(address=address, cpus_per_task=args.cpus_per_task, log=lambda msg: None,
                         wait_for_nodes_s=args.wait)
    except RayUnavailableError as exc:  # every node checked and none fit: the table, then exit 1
        nodes = getattr(exc, "nodes", None)
        if nodes is None:  # the cluster cannot be reached: one line, exit 2
            raise
        for n in sorted(nodes, key=lambda n: (n.ip, n.node_id)):
            print(_node_line(n))
        print(f"0 of {len(nodes)} nodes fit: no evaluation slots (fix the excluded nodes, or they take no work)")
        return 1
    try:
        pool = ex.nodes
        import time

        deadline = time.monotonic() + args.wait
        while pool.pending_checks() and time.monotonic() < deadline:  # every node's check, not just the first
            time.sleep(0.5)
            pool.refresh(force=True)
        nodes = sorted(pool.nodes.values(), key=lambda n: (n.ip, n.node_id))
        for n in nodes:
            print(_node_line(n))
        note = mixed_cpu_note([n.report or {} for n in nodes if n.state == "fit"])
        if note:
            print(note)
        bad = [n for n in nodes if n.state in ("excluded", "checking")]
        print(f"{sum(n.state == 'fit' for n in nodes)} of {len(nodes)} nodes fit: {pool.capacity()} evaluation slots"
              + (f"; {len(bad)} excluded (fix them, or they take no work)" if bad else ""))
    finally:
        ex.close()
    sys.stdout.flush()
    return 1 if bad or not ok_here else 0
