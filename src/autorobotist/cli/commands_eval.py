"""``autorobotist evaluate`` and ``autorobotist tasks``."""

from __future__ import annotations

import argparse
import sys

from autorobotist.cli.common import CLIError, command, parse_params, print_json, seconds


def add_protocol_args(p: argparse.ArgumentParser, default: str = "open-loop") -> None:
    p.add_argument("--protocol", default=default, help=f"fitness protocol (default {default}); "
                   "see `autorobotist tasks --protocols`")
    p.add_argument("--param", action="append", metavar="KEY=VALUE",
                   help="protocol parameter override, repeatable (values parsed as JSON)")


def add_cache_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cache", metavar="PATH", help="evaluation cache (default $AUTOROBOTIST_CACHE or "
                   "~/.cache/autorobotist/evaluations.sqlite)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")


def open_cache(args: argparse.Namespace):
    from autorobotist.evaluation import EvalCache, default_cache_path
    from autorobotist.evaluation.cache import CacheError

    if getattr(args, "no_cache", False):
        return None
    try:
        return EvalCache(args.cache or default_cache_path())
    except CacheError as exc:  # the cache only saves time: run without it, loudly
        print(f"WARNING: {exc}; running without a cache", file=sys.stderr)
        return None


def _configure_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", required=True, help="task name, e.g. Walker-v0")
    p.add_argument("--size", type=int, default=5, help="grid side n (5 or 10)")
    p.add_argument("--body", required=True, metavar="FILE", help="body file: .json, .npz or a text grid")
    add_protocol_args(p)
    p.add_argument("--seed", type=int, default=0,
                   help="the protocol's seed (PPO: its training envs get seed + i, its evaluation episodes seed + 1000 "
                        "+ i; default 0)")
    p.add_argument("--timeout", type=seconds, default=None, help="seconds before the evaluation is abandoned")
    p.add_argument("--inline", action="store_true", help="evaluate in this process (no worker)")
    p.add_argument("--cores-per-eval", type=int, default=1, metavar="N",
                   help="cores the evaluation may use (PPO steps its 4 training envs on them; same fitness)")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    add_cache_args(p)


@command("evaluate", "Evaluate one body on one task and print its fitness.", _configure_evaluate)
def cmd_evaluate(args: argparse.Namespace) -> int:
    from autorobotist.design import Body, check
    from autorobotist.evaluation import EvalJob, InlineExecutor, PoolExecutor, evaluate
    from autorobotist.evaluation.engine import check_cores
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.tasks import get_task

    try:
        cores = check_cores(args.cores_per_eval)
    except ValueError as exc:
        raise CLIError(f"--cores-per-eval: {exc}") from None
    spec = get_task(args.task)
    spec.env_id(args.size)
    body = Body.load(args.body)
    violations = check(body, args.size)
    if violations:
        raise CLIError(f"invalid body in {args.body}: " + "; ".join(map(str, violations)))
    protocol = make_protocol(args.protocol, parse_params(args.param))
    job = EvalJob(body, spec.name, args.size, protocol.name, protocol.params(), args.seed)
    cache = open_cache(args)
    if args.inline and protocol.name != "debug":  # the simulator's banner would precede the JSON on stdout
        from autorobotist.evaluation.worker import silence_simulator_banner

        silence_simulator_banner()
    executor = (InlineExecutor(cores_per_eval=cores) if args.inline
                else PoolExecutor(1, timeout_s=args.timeout, cores_per_eval=cores))
    with executor:
        (result,) = evaluate([job], executor, cache)
    out = {
        "task": spec.name, "size": args.size, "body_hash": body.hash, "protocol": protocol.name,
        "params": protocol.params(), "seed": args.seed, "fitness": result.fitness,
        "error": result.error, "cached": result.cached, "wall_s": round(result.wall_s, 3),
    }
    if args.json:
        print_json(out)
    elif result.ok:
        tag = " (cached)" if result.cached else ""
        print(f"{spec.env_id(args.size)} {protocol.name} seed={args.seed}: fitness {result.fitness:.4f}{tag}")
    else:
        print(f"evaluation failed: {result.error}")
    return 0 if result.ok else 1


def _configure_tasks(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the task table as JSON")
    p.add_argument("--protocols", action="store_true", help="list the fitness protocols instead")


@command("tasks", "List the task registry (or the fitness protocols).", _configure_tasks)
def cmd_tasks(args: argparse.Namespace) -> int:
    from autorobotist.tasks import SIZES, TASKS

    if args.protocols:
        from autorobotist.evaluation.protocols import PROTOCOLS, make_protocol

        protos = {name: make_protocol(name) for name in PROTOCOLS}
        if args.json:
            print_json({name: {"summary": p.summary, "version": p.version, "params": p.params()}
                        for name, p in protos.items()})
        else:
            for name, p in protos.items():
                print(f"{name:10s} {p.summary}\n{'':10s} {p.params()}")
        return 0
    try:
        from autorobotist.tasks.large import LAYOUT_NOTES
    except ImportError:  # pragma: no cover
        LAYOUT_NOTES = {}
    rows = [
        {
            "name": t.name, "family": t.family, "objective": t.objective,
            "env_ids": {s: t.env_id(s) for s in SIZES}, "episode_steps": t.episode_steps,
            "budget": {s: t.budget(s) for s in SIZES}, "layout_10x10": LAYOUT_NOTES.get(t.name, ""),
        }
        for t in TASKS.values()
    ]
    if args.json:
        print_json(rows)
        return 0
    print(f"{'task':16s} {'objective':24s} {'steps':>5s} {'budget 5x5':>10s}  10x10 id")
    for r in rows:
        print(f"{r['name']:16s} {r['objective']:24s} {r['episode_steps']:5d} {r['budget'][5]:10d}  "
              f"{r['env_ids'][10]}")
    return 0
