"""``autorobotist report PATH`` (static HTML report) and ``autorobotist rollout runs/NAME`` (a GIF)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from autorobotist.cli.common import CLIError, command, refuse_run_files

#: Longest rollout rendered (10x the longest EvoGym episode): memory grows with every frame.
MAX_ROLLOUT_STEPS = 10_000


def _configure_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", metavar="PATH", help="a run folder, or a folder of runs (e.g. experiments/NAME)")
    p.add_argument("-o", "--output", default=None, metavar="DIR", help="report folder (default: PATH/report)")
    p.add_argument("--baseline", default=None, metavar="runs/GA",
                   help="the run to compare every other run with (default: the ga runs among them)")
    p.add_argument("--rollouts", action="store_true", help="also render each run's best body moving (seconds per run)")
    p.add_argument("--rollout-steps", type=int, default=None, metavar="N",
                   help="rollout episode length (default: the fitness episode length)")
    p.add_argument("--fallback-flag", type=float, default=None, metavar="SHARE",
                   help="flag an agent run whose Path A GA-fallback share or failed share of library-upkeep "
                        "calls is above SHARE (default 0.1)")


@command("report", "Write a static HTML report (curves, metrics, elites, skill library, LLM audit) of runs.",
         _configure_report)
def cmd_report(args: argparse.Namespace) -> int:
    from autorobotist.report.html import write_report

    path = Path(args.path)
    if not path.exists():
        raise CLIError(f"{path} does not exist")
    if args.rollout_steps is not None and not 1 <= args.rollout_steps <= MAX_ROLLOUT_STEPS:
        raise CLIError(f"--rollout-steps must be in 1..{MAX_ROLLOUT_STEPS:,}, got {args.rollout_steps}")
    out = Path(args.output) if args.output else path / "report"
    from autorobotist.report.fallback import check_flag_share

    try:
        flag = None if args.fallback_flag is None else check_flag_share(args.fallback_flag)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    index = write_report([path], out, baseline=args.baseline, rollouts=args.rollouts,
                         rollout_steps=args.rollout_steps, progress=args.rollouts, fallback_flag=flag)
    print(index)
    return 0


def _configure_rollout(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="runs/NAME", help="the run folder")
    p.add_argument("--rank", type=int, default=1, help="which body: 1 = the best (default), 2 = the second best ...")
    p.add_argument("-o", "--output", default="rollout.gif", metavar="best.gif",
                   help="the GIF to write (default rollout.gif)")
    p.add_argument("--steps", type=int, default=None, help="episode length (default: the fitness episode length)")
    p.add_argument("--fps", type=float, default=25.0, help="GIF frames per second (default 25)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


@command("rollout", "Render a run's rank-th best body moving in its task as a GIF (headless).", _configure_rollout)
def cmd_rollout(args: argparse.Namespace) -> int:
    from autorobotist.report.rollout import rollout_run

    if args.steps is not None and not 1 <= args.steps <= MAX_ROLLOUT_STEPS:
        raise CLIError(f"--steps must be in 1..{MAX_ROLLOUT_STEPS:,} (every step is a GIF frame kept in memory), "
                       f"got {args.steps}")
    if args.rank < 1:
        raise CLIError(f"--rank must be >= 1, got {args.rank}")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise CLIError(f"--fps must be a finite number > 0, got {args.fps}")
    if not Path(args.run, "run.sqlite").exists():
        raise CLIError(f"{args.run} is not a run folder (no run.sqlite)")
    refuse_run_files(args.output)
    from autorobotist.evaluation.worker import silence_simulator_banner

    silence_simulator_banner()  # EvoGym's banner would be the first line of stdout, before the GIF's path
    res, rec = rollout_run(args.run, args.rank, args.output, steps=args.steps, fps=args.fps, progress=not args.quiet)
    ctrl = res.controller
    print(res.path)
    print(f"body rank {args.rank}: fitness {rec.fitness:.4f} (eval #{rec.eval_index}); {ctrl.label}; "
          f"episode return {res.episode_return:.4f} over {res.steps} steps, {res.frames} frames"
          + ("" if ctrl.exact else "; NOT the controller behind the run's fitness"))
    for note in res.notes:
        print(f"note: {note}")
    return 0
