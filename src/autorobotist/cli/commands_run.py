"""``autorobotist run | resume | show | compare | curve | export``."""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import sys
from pathlib import Path

from autorobotist.cli.commands_eval import add_cache_args, add_protocol_args, open_cache
from autorobotist.cli.common import CLIError, command, parse_params, print_json, refuse_run_files, seconds


def _add_exec_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="evaluation worker processes (default: all cores)")
    p.add_argument("--executor", default="pool", help="executor: pool (default), inline, ray")
    p.add_argument("--ray-address", default=None, metavar="auto|ADDRESS",
                   help="with --executor ray: join this cluster (default: start a local runtime)")
    p.add_argument("--cores-per-eval", type=int, default=1, metavar="N",
                   help="cores one evaluation may use (PPO steps its 4 training envs on them; same fitness); "
                        "the pool's default workers become all cores / N, Ray asks N CPUs per task")
    p.add_argument("--timeout", type=seconds, default=None,
                   help="per-evaluation limit in seconds: an evaluation over it is killed and recorded as failed "
                        "(default: none)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress output on stderr (the progress bar, per-evaluation lines)")
    add_cache_args(p)


def _executor(args: argparse.Namespace):
    from autorobotist.evaluation import make_executor
    from autorobotist.evaluation.engine import check_cores

    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers must be >= 1, got {args.workers}")
    cores = os.cpu_count() or 1
    if args.workers is not None and args.workers > cores:
        print(f"WARNING: --workers {args.workers} is more than this machine's {cores} CPU cores: the extra worker "
              "processes only share the cores (each holds its own simulator and memory)", file=sys.stderr)
    if args.ray_address and args.executor != "ray":
        raise CLIError("--ray-address goes with --executor ray")
    try:
        cores = check_cores(getattr(args, "cores_per_eval", 1))
    except ValueError as exc:
        raise CLIError(f"--cores-per-eval: {exc}") from None
    options: dict[str, object] = {"address": args.ray_address} if args.executor == "ray" else {}
    options["cores_per_eval"] = cores
    return make_executor(args.executor, workers=args.workers, timeout_s=args.timeout, **options)


def _add_llm_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("LLM endpoint (openai backends)")
    g.add_argument("--llm-timeout", type=seconds, default=None, metavar="S",
                   help="per-attempt timeout in seconds: connecting, and each silence of a streamed answer "
                        "(default 60)")
    g.add_argument("--llm-first-token", type=seconds, default=None, metavar="S",
                   help="longest wait for an answer's first token: the server's queue and prompt reading "
                        "(default 300)")
    g.add_argument("--llm-retries", type=int, default=None, metavar="N",
                   help="retries of a failed attempt (429/5xx/timeouts; default 4)")
    g.add_argument("--llm-deadline", type=seconds, default=None, metavar="S",
                   help="limit on the waits of one call (first tokens, retries and their delays; default 600); "
                        "then GA fallback")
    g.add_argument("--llm-cooldown", type=int, default=None, metavar="N",
                   help="calls refused while the circuit is open before a trial call (default 5); a working "
                        "trial closes the circuit")
    g.add_argument("--llm-context", type=int, default=None, metavar="TOKENS",
                   help="the server's context length, where the server does not state it (vLLM, llama.cpp "
                        "and Ollama do; the preflight reads it): answers and prompts are fitted to it")
    g.add_argument("--llm-max-tokens", type=int, default=None, metavar="N",
                   help="cap on the tokens of one answer (default 16384, lowered per call to what the "
                        "context leaves)")


_LLM_FLAGS = (("llm_timeout", "timeout_s", "--llm-timeout"), ("llm_first_token", "first_token_timeout_s",
              "--llm-first-token"), ("llm_retries", "max_retries", "--llm-retries"),
              ("llm_deadline", "call_deadline_s", "--llm-deadline"), ("llm_cooldown", "cooldown_calls",
              "--llm-cooldown"), ("llm_context", "context_tokens", "--llm-context"),
              ("llm_max_tokens", "max_tokens", "--llm-max-tokens"))


def _llm_options(args: argparse.Namespace, base: dict | None = None) -> dict:
    """``--llm-*`` flags merged over ``base``, checked (exit 2 for NaN, negative or zero values)."""
    from autorobotist.llm.openai_backend import check_options

    opts = dict(base or {})
    for flag, name, _ in _LLM_FLAGS:
        value = getattr(args, flag, None)
        if value is not None:
            opts[name] = value
    try:
        return check_options(opts)
    except ValueError as exc:
        message = str(exc)
        for _, name, shown in _LLM_FLAGS:
            message = message.replace(f"openai backend option {name} ", f"{shown} ")
        raise CLIError(message) from exc


def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", required=True,
                   help="task name, e.g. Walker-v0 or walker (`autorobotist tasks` lists them)")
    p.add_argument("--size", type=int, default=5, help="grid side n of the n×n bodies: 5 or 10 (default 5)")
    p.add_argument("--method", default="ga", help="ga (EvoGym baseline) or auto (Auto-Robotist agent)")
    p.add_argument("--budget", type=int, default=None, help="unique evaluations (default: the paper's budget)")
    add_protocol_args(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the searcher and of every evaluation (default 0)")
    p.add_argument("--pop-size", type=int, default=25, help="bodies per generation (default 25, the paper's)")
    p.add_argument("--out", required=True, metavar="runs/NAME",
                   help="the run folder to create (run.sqlite, library, policies)")
    p.add_argument("--rung-screen", default=None, metavar="R:K",
                   help="train every body to R env steps (ppo-short) and only the best K of each generation to the "
                        "full budget (paper / ppo-short with a budget-free lr_schedule; default: off; "
                        "docs/noise.md 'Rung screen')")
    p.add_argument("--keep-policies", default="none", metavar="none|all|top-K",
                   help="keep the trained PPO controllers of the best K bodies (or all) in runs/NAME/policies/, "
                        "so `rollout` shows the controller that earned the fitness (default: none)")
    _add_exec_args(p)
    _add_llm_args(p)
    # agent options (ignored by the GA); the agent module documents them
    p.add_argument("--llm", default=None, help="LLM backend: offline, openai:MODEL, replay:runs/NAME")
    p.add_argument("--llm-concurrency", type=int, default=None, metavar="N",
                   help="LLM calls of one generation that may be in flight at once (the Propose calls of the "
                        "elite parents; 1..64; default 5 for a language model, 1 for the offline heuristic); "
                        "1 sends them one after the other; part of the run's configuration")
    p.add_argument("--profile", choices=("paper", "auto+"), default=None,
                   help="agent profile: paper (the paper's agent and Appendix A prompts; the default) or auto+ "
                        "(this project's improvements, docs/agent.md); a replay defaults to the replayed run's")
    p.add_argument("--no-diagnose", action="store_true", help="ablation A1: no Diagnose step")
    p.add_argument("--no-merge", action="store_true", help="ablation A2: no Merge step")
    p.add_argument("--pure-llm", action="store_true",
                   help="ablation A3: every slot of a generation is an LLM edit (Path A), no GA mutations")
    p.add_argument("--no-l2l3", action="store_true",
                   help="ablation A4: propose prompts without L2 rules and without the exact-parent history")
    p.add_argument("--import-library", metavar="runs/SRC", default=None,
                   help="transfer: start from the skill library of that run (L1 and L2 kept, L3 dropped)")
    ref = p.add_mutually_exclusive_group()
    ref.add_argument("--reference", dest="reference", action="store_true", default=None,
                     help="with --import-library: show the source run's 5 best bodies in every propose prompt "
                          "(default when importing)")
    ref.add_argument("--no-reference", dest="reference", action="store_false",
                     help="with --import-library: neither show nor inject the source run's bodies")
    p.add_argument("--prompts", metavar="DIR", default=None,
                   help="folder of your own prompt templates (<name>.txt, e.g. the paper's Appendix A text)")
    p.add_argument("--add-evidence", choices=("pool", "generation"), default=None,
                   help="what Add reads: the generation's unassigned-pool observations (default, §3.5) or all")
    p.add_argument("--on-llm-failure", choices=("degrade", "stop"), default=None,
                   help="backend unavailable: degrade to GA mutations and mark the run (default), or stop it")


def _agent_options(args: argparse.Namespace) -> dict:
    opts = {}
    llm_opts = _llm_options(args)
    if llm_opts:
        opts["llm_options"] = llm_opts
    for flag in ("no_diagnose", "no_merge", "pure_llm", "no_l2l3"):
        if getattr(args, flag, False):
            opts[flag] = True
    if args.llm:
        opts["llm"] = args.llm
    if args.llm_concurrency is not None:
        from autorobotist.llm.base import check_concurrency

        try:
            opts["llm_concurrency"] = check_concurrency(args.llm_concurrency, "--llm-concurrency")
        except ValueError as exc:
            raise CLIError(str(exc)) from exc
    if args.import_library:
        opts["import_library"] = args.import_library
    if args.reference is not None:
        opts["reference"] = args.reference
    for flag in ("prompts", "add_evidence", "on_llm_failure"):
        if getattr(args, flag, None) is not None:
            opts[flag] = getattr(args, flag)
    if "prompts" in opts:
        opts["prompts"] = str(Path(opts["prompts"]).resolve())
    if args.method == "auto":
        from autorobotist.run.searchers import profile_options

        opts.update(profile_options(args.profile, args.llm))
    elif args.profile is not None:
        opts["profile"] = args.profile  # refused by cmd_run: an agent option
    return opts


@command("run", "Run a morphology search (GA baseline or Auto-Robotist) into a run folder.", _configure_run)
def cmd_run(args: argparse.Namespace) -> int:
    from autorobotist.evaluation.protocols import make_protocol
    from autorobotist.run.config import RunConfig
    from autorobotist.run.observers import parse_keep_policies
    from autorobotist.run.rung import parse_rung_flag
    from autorobotist.run.runner import start_run
    from autorobotist.tasks import get_task

    spec = get_task(args.task)
    spec.env_id(args.size)
    budget = args.budget if args.budget is not None else spec.budget(args.size)
    if budget < 1:
        raise CLIError(f"--budget must be >= 1, got {budget}")
    if args.pop_size < 2:
        raise CLIError(f"--pop-size must be >= 2, got {args.pop_size}")
    if not 0 <= args.seed < 2**63:
        raise CLIError(f"--seed must be in 0..2^63-1, got {args.seed}")
    protocol = make_protocol(args.protocol, parse_params(args.param))
    parse_keep_policies(args.keep_policies)
    opts = _agent_options(args)
    if args.method != "auto" and opts:
        raise CLIError(f"options {sorted(opts)} apply to --method auto only")
    rung = parse_rung_flag(args.rung_screen) if args.rung_screen is not None else None
    cfg = RunConfig(spec.name, args.size, args.method, budget, protocol.name, protocol.params(), args.seed,
                    args.pop_size, opts, rung)
    executor = _executor(args)
    with executor:
        outcome = start_run(cfg, args.out, executor=executor, cache=open_cache(args), progress=not args.quiet,
                            keep_policies=args.keep_policies, announce=not args.quiet)
    return _exit_code(outcome, ("finished",))


#: Exit code of an agent run that asked a language model for designs and evaluated none of its designs.
EXIT_NO_MODEL_DESIGNS = 3


def no_model_designs(path: str | Path) -> str | None:
    """Why an ``auto`` run with a language-model backend (``openai:…``) got none of its designs from the
    model, in one line; None when some came from it (or the run is not such a run, or evaluated nothing)."""
    from autorobotist.report.fallback import run_fallback_share
    from autorobotist.store import RunStore

    with RunStore.open(path, readonly=True) as store:
        cfg = store.config
        spec = str((cfg.get("options") or {}).get("llm") or "")
        if cfg.get("method") != "auto" or not spec.startswith("openai"):
            return None
        records = store.evaluations()
        errors = [str(r["error"]) for r in store.llm_records() if r.get("error")]
    reason = f"last LLM error: {errors[-1][:300]}" if errors else ""
    if not records or any(r.origin in ("llm", "llm_init") for r in records):
        return None
    share = run_fallback_share(path)
    why = f" ({share.line()})" if share.path_a else ""
    return (f"no design of this run came from the language model {spec}: all {len(records)} evaluations were "
            f"GA or random bodies{why}{'; ' + reason if reason else ''}; check the endpoint with "
            "`autorobotist doctor --llm`, then `autorobotist resume` continues the run")


def _exit_code(outcome, ok_reasons: tuple[str, ...]) -> int:
    """0 for a run that ended as asked with at least one successful evaluation, else 1 (with a line why);
    :data:`EXIT_NO_MODEL_DESIGNS` for an agent run whose language model gave none of its designs."""
    print(outcome.summary())
    if outcome.evaluations and outcome.best_fitness is None:
        print(f"autorobotist: error: every one of the {outcome.evaluations} evaluations failed (see "
              f"`autorobotist export {outcome.path}` for the errors)", file=sys.stderr)
        return 1
    if outcome.evaluations:
        why = no_model_designs(outcome.path)
        if why is not None:
            print(f"autorobotist: error: {why}", file=sys.stderr)
            return EXIT_NO_MODEL_DESIGNS
    return 0 if outcome.reason in ok_reasons else 1


def _configure_resume(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="runs/NAME", help="the run folder to continue")
    p.add_argument("--retry-failed", action="store_true",
                   help="evaluate the latest generation's failed evaluations again (after fixing a too-small "
                        "--timeout or a broken install), redoing that generation's library updates")
    _add_exec_args(p)
    _add_llm_args(p)


@command("resume", "Continue a stopped or killed run exactly where it stopped.", _configure_resume)
def cmd_resume(args: argparse.Namespace) -> int:
    from autorobotist.run.config import RunConfig
    from autorobotist.run.runner import resume_run
    from autorobotist.store import RunStore

    with RunStore.open(args.run, readonly=True) as store:
        cfg = RunConfig.from_dict(store.config)
    # this resume's endpoint settings (the stored config keeps the run's own)
    llm_opts = _llm_options(args, cfg.options.get("llm_options"))
    executor = _executor(args)
    with executor:
        outcome = resume_run(args.run, executor=executor, cache=open_cache(args), progress=not args.quiet,
                             retry_failed=args.retry_failed, llm_options=llm_opts or None,
                             announce=not args.quiet)
    return _exit_code(outcome, ("finished", "already finished"))


def _add_flag_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fallback-flag", type=float, default=None, metavar="SHARE",
                   help="flag an agent run whose Path A GA-fallback share or failed share of library-upkeep "
                        "calls is above SHARE (default 0.1)")


def _flag_share(args: argparse.Namespace) -> float:
    from autorobotist.report.fallback import FLAG_SHARE, check_flag_share

    if args.fallback_flag is None:
        return FLAG_SHARE
    try:
        return check_flag_share(args.fallback_flag)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc


def _configure_show(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="runs/NAME", help="the run folder to show")
    p.add_argument("--json", action="store_true", help="print the status as JSON")
    _add_flag_arg(p)


def run_summary(path: str | Path, flag_share: float | None = None) -> dict:
    """The facts ``show`` prints, as JSON (:meth:`~autorobotist.run.summary.RunSummary.to_dict`)."""
    from autorobotist.run.summary import read_summary

    return read_summary(path, flag_share).to_dict()


@command("show", "Show a run's status, budget used, best body and its confirmed fitness.", _configure_show)
def cmd_show(args: argparse.Namespace) -> int:
    from autorobotist.design import Body
    from autorobotist.run.summary import read_summary

    flag = _flag_share(args)
    summary = read_summary(args.run, flag)
    s = summary.to_dict()
    if args.json:
        print_json(s)
        return 0
    print(f"run {s['run']}: {s['method']} on {s['task']} {s['size']}x{s['size']} ({s['protocol']}, seed {s['seed']})")
    print(f"status {s['status']}, {s['evaluations']}/{s['budget']} evaluations"
          f" ({s['failed']} failed), {s['generations']} generations")
    if s["profile"]:
        print(f"agent profile: {s['profile']}")
    rung = summary.rung_line()
    if rung is not None:
        print(rung)
    fb = summary.fallback
    if fb is not None:
        print(("WARNING: " if fb.flagged else "") + fb.line())
        hit = [g for g in fb.generations if g.fallback]
        if hit:
            print("  per generation (fell back / Path A slots): "
                  + ", ".join(f"g{g.generation} {g.fallback}/{g.path_a}" for g in hit))
    if summary.tokens is not None and summary.tokens.calls:
        print(summary.tokens.line())
    if s["prompts_shortened"]:
        def fitted(v: dict) -> str:
            parts = [f"{v['prompts']} shortened" if v.get("prompts") else "",
                     f"{v['split_calls']} calls over split design lists" if v.get("split_calls") else "",
                     f"{v['still_too_long']} still too long" if v.get("still_too_long") else ""]
            return ", ".join(p for p in parts if p)

        print("prompts fitted to the model's context: " + "; ".join(
            f"{op} {fitted(v)}" for op, v in s["prompts_shortened"].items()))
    if s["prompt_templates"]:
        pt = s["prompt_templates"]
        own = f" (own: {', '.join(pt['overridden'])})" if pt["overridden"] else ""
        print(f"prompt templates: {pt['source']}{own}")
    if s["best_body"] is not None:
        print(f"best fitness {s['best_fitness']:.4f} at evaluation #{s['best_eval_index']} "
              f"(max fitness: one evaluation on seed {s['seed']}):")
        print(Body.from_list(s["best_body"]).to_text())
        print(summary.confirmed_line())
    return 0


def _configure_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_a", metavar="runs/A", help="the run under test (e.g. Auto-Robotist)")
    p.add_argument("baseline", metavar="runs/BASELINE", help="the baseline run (e.g. the GA)")
    p.add_argument("--budget", type=int, default=None, help="compare the first B evaluations of both")
    p.add_argument("--truncate", action="store_true", help="different budgets: compare the common prefix")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    _add_flag_arg(p)


def compare_runs(a: str | Path, g: str | Path, budget: int | None = None, truncate: bool = False):
    from autorobotist.report.metrics import compare
    from autorobotist.store import RunStore

    with RunStore.open(a, readonly=True) as sa, RunStore.open(g, readonly=True) as sg:
        fa, fg = sa.fitness_curve_input(), sg.fitness_curve_input()
        ca, cg = sa.config, sg.config
    for key, what in (("task", "task"), ("size", "size"), ("protocol", "protocol"),
                      ("protocol_params", "protocol parameters")):
        if ca.get(key) != cg.get(key):
            raise CLIError(f"cannot compare: {a} and {g} differ in {what} ({_short(ca.get(key))} vs "
                           f"{_short(cg.get(key))}); fitness under different settings is a different quantity")
    if not fa or not fg:
        raise CLIError(f"cannot compare: {a if not fa else g} has no evaluations yet")
    return compare(fa, fg, budget=budget, mode="truncate" if truncate else "refuse")


def _short(value: object, limit: int = 80) -> str:
    text = str(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _protocol_label(run: str | Path) -> str:
    from autorobotist.store import RunStore

    with RunStore.open(run, readonly=True) as s:
        cfg = s.config
    version = (cfg.get("protocol_params") or {}).get("version")
    size = cfg.get("size")
    return f"{cfg.get('protocol')}{f' v{version}' if version else ''}, {cfg.get('task')} {size}x{size}"


@command("compare", "Maximal fitness, delta, convergence speedup S and lead fraction L of A vs a baseline.",
         _configure_compare)
def cmd_compare(args: argparse.Namespace) -> int:
    from autorobotist.run.summary import read_summary

    flag = _flag_share(args)
    c = compare_runs(args.run_a, args.baseline, args.budget, args.truncate)
    d = c.to_dict()
    summaries = {"a": read_summary(args.run_a, flag), "b": read_summary(args.baseline, flag)}
    shares, usage = {}, {}
    for key, s in summaries.items():
        fb = s.fallback
        shares[key] = fb if fb is not None and fb.share is not None else None
        d[f"ga_fallback_{key}"] = fb.to_dict() if shares[key] is not None else None
        used = s.tokens
        usage[key] = used if used is not None and used.calls else None
        d[f"llm_tokens_{key}"] = used.to_dict() if usage[key] is not None else None
        d[f"confirmed_{key}"] = s.confirmed.to_dict() if s.confirmed is not None else None
    if args.json:
        print_json(d)
        return 0

    def f(x):
        return "n/a" if x is None else f"{x:.4f}"

    def confirmed(s) -> str:
        best = s.confirmed.best if s.confirmed is not None else None
        return f(best.mean) if best is not None else "not conf."

    print(f"fitness protocol: {_protocol_label(args.run_a)}")
    print(f"{'':18s} {'A':>10s} {'baseline':>10s}")
    print(f"{'maximal fitness':18s} {f(d['max_fitness_a']):>10s} {f(d['max_fitness_b']):>10s}")
    if any(s.confirmed is not None for s in summaries.values()):
        labels = sorted({s.confirmed.label() for s in summaries.values() if s.confirmed is not None})
        print(f"{'confirmed':18s} {confirmed(summaries['a']):>10s} {confirmed(summaries['b']):>10s}"
              f"   (best body over its whole run, {'; '.join(labels)})")
    print(f"delta {f(d['delta'])}   S {f(d['S'])}   L {f(d['L'])}   (budget {d['budget']})")
    for note in d.get("notes") or []:
        print(f"note: {note}")
    for key, name in (("a", "A"), ("b", "baseline")):
        fb = shares[key]
        if fb is not None:
            print(("WARNING: " if fb.flagged else "") + f"{name}: {fb.line()}")
        if usage[key] is not None:
            print(f"{name}: {usage[key].line()}")
        print(f"{name}: {summaries[key].confirmed_line()}")
    return 0


def _configure_curve(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="runs/NAME", help="run folders, one line each")
    p.add_argument("-o", "--output", required=True, metavar="curve.png", help="the image to write")
    p.add_argument("--title", default=None, help="plot title (default: the first run's task and size)")


@command("curve", "Plot best-fitness-so-far against evaluations, one line per run.", _configure_curve)
def cmd_curve(args: argparse.Namespace) -> int:
    from autorobotist.llm.describe import agent_setup
    from autorobotist.report.metrics import best_so_far
    from autorobotist.report.plots import plot_curves, run_label
    from autorobotist.store import RunStore

    curves = {}
    title = args.title
    for r in args.runs:
        with RunStore.open(r, readonly=True) as s:
            cfg = s.config
            fit = s.fitness_curve_input()
            label = s.meta("llm_label")
        if not fit:
            raise CLIError(f"{r} has no evaluations yet")
        method = str(cfg.get("method"))
        llm = agent_setup(cfg.get("options") or {}, label).text() if method == "auto" else ""
        curves[run_label(Path(r).name, method, llm)] = best_so_far(fit)
        if title is None:  # the first run names the plot
            title = f"{cfg.get('task')} {cfg.get('size')}x{cfg.get('size')}"
    out = plot_curves(curves, refuse_run_files(args.output), title=title)
    print(f"wrote {out}")
    return 0


def _configure_export(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="runs/NAME", help="the run folder to export")
    p.add_argument("--format", choices=("csv", "jsonl", "npz"), default="csv",
                   help="csv or jsonl (one row per evaluation) or npz (EvoGym bodies); default csv")
    p.add_argument("-o", "--output", default=None, help="file (csv/jsonl; default stdout) or folder (npz)")


@command("export", "Export every evaluation (csv / jsonl for pandas, or EvoGym .npz bodies).", _configure_export)
def cmd_export(args: argparse.Namespace) -> int:
    from autorobotist.design import Body
    from autorobotist.store import RunStore

    if args.output:
        refuse_run_files(args.output)
    with RunStore.open(args.run, readonly=True) as s:
        recs = s.evaluations()
    if args.format == "npz":
        out = Path(args.output or Path(args.run) / "exports" / "bodies")
        out.mkdir(parents=True, exist_ok=True)
        for r in recs:
            Body.from_list(r.body).save_npz(out / f"{r.eval_index:05d}_{r.body_hash}.npz")
        print(f"wrote {len(recs)} bodies to {out}")
        return 0
    rows = [r.to_row() for r in recs]
    with contextlib.ExitStack() as stack:
        fh = stack.enter_context(open(args.output, "w", newline="")) if args.output else sys.stdout
        if args.format == "jsonl":
            for row in rows:
                fh.write(json.dumps(row, sort_keys=True) + "\n")
        else:
            fields = ["eval_index", "generation", "body", "body_hash", "fitness", "parent", "origin", "error",
                      "protocol", "seed", "wall_s", "cached", "meta"]
            w = csv.DictWriter(fh, fieldnames=fields)
            w.writeheader()
            for row in rows:
                w.writerow(dict(row, body=json.dumps(row["body"]), meta=json.dumps(row["meta"], sort_keys=True)))
    return 0


def _configure_upsample(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", metavar="runs/SRC", help="the 5×5 run whose elite is upsampled")
    p.add_argument("--size", type=int, default=10, help="target grid side (default 10)")
    p.add_argument("--top", type=int, default=1, help="evaluate the top-k source bodies (default: the elite)")
    p.add_argument("--out", default=None, help="run folder (default: runs/SRC-upsample-SIZE)")
    _add_exec_args(p)


@command("upsample", "Evaluate a run's elite tiled 2x2 at 10x10 (Table 2's upsampling control), as a run.",
         _configure_upsample)
def cmd_upsample(args: argparse.Namespace) -> int:
    from autorobotist.run.upsample import upsample_run

    if args.top < 1:
        raise CLIError(f"--top must be >= 1, got {args.top}")
    out = args.out or f"{str(args.source).rstrip('/')}-upsample-{args.size}"
    executor = _executor(args)
    with executor:
        outcome = upsample_run(args.source, out, size=args.size, top=args.top, executor=executor,
                               cache=open_cache(args), progress=not args.quiet)
    print(outcome.summary())
    return 0 if outcome.reason == "finished" else 1
