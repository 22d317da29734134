"""``autorobotist confirm``: a finished run's best bodies evaluated again on fresh seeds."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from autorobotist.cli.common import CLIError, command, print_json

if TYPE_CHECKING:  # pragma: no cover
    from autorobotist.store.confirm import ConfirmRecord


def _configure_confirm(p: argparse.ArgumentParser) -> None:
    from autorobotist.cli.commands_run import _add_exec_args
    from autorobotist.run.confirm import DEFAULT_SEEDS, DEFAULT_TOP

    p.add_argument("run", metavar="runs/NAME", help="the finished run folder to confirm")
    p.add_argument("--top", type=int, default=DEFAULT_TOP, metavar="K",
                   help=f"distinct bodies to re-evaluate, best first by stored fitness (default {DEFAULT_TOP}: a "
                        "second PPO seed ranks bodies with Spearman rho 0.51; of 25 bodies, the 5 best by one "
                        "seed hold the best by another in 59%% of cases, studies/RESULTS.md)")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="S",
                   help=f"fresh seeds per body (default {DEFAULT_SEEDS}: two PPO seeds differ by a median 22%% of "
                        "the fitness; the mean of 2 halves that variance); derived from the run seed, never one "
                        "the search used")
    p.add_argument("--json", action="store_true", help="print the run's confirmation as JSON")
    _add_exec_args(p)


def _progress_line(row: ConfirmRecord) -> None:
    """One stderr line per finished confirm evaluation (``--quiet`` turns them off)."""
    got = f"fitness {row.fitness:.4f}" if row.fitness is not None else f"failed: {row.error}"
    print(f"  body #{row.rank} {row.body_hash[:12]} seed {row.seed}: {got} (search {row.search_fitness:.4f})",
          file=sys.stderr, flush=True)


@command("confirm", "Re-evaluate a finished run's top distinct bodies on fresh seeds (confirmed fitness).",
         _configure_confirm)
def cmd_confirm(args: argparse.Namespace) -> int:
    from pathlib import Path

    from autorobotist.cli.commands_eval import open_cache
    from autorobotist.cli.commands_run import _executor
    from autorobotist.run.confirm import confirm_run
    from autorobotist.run.summary import read_summary

    if args.top < 1:
        raise CLIError(f"--top must be >= 1, got {args.top}")
    if args.seeds < 1:
        raise CLIError(f"--seeds must be >= 1, got {args.seeds}")
    if not (Path(args.run) / "run.sqlite").is_file():
        raise CLIError(f"{args.run} is not a run folder (no run.sqlite)")
    executor = _executor(args)
    with executor:
        outcome = confirm_run(args.run, args.top, args.seeds, executor=executor, cache=open_cache(args),
                              on_result=None if args.quiet else _progress_line)
    summary = read_summary(args.run)
    if args.json:
        print_json(summary.confirmed.to_dict() if summary.confirmed is not None else None)
    else:
        print(outcome.summary())
        best = summary.best_fitness
        print(f"max fitness {best:.4f} (one evaluation on the run's seed {summary.seed}, {summary.protocol})"
              if best is not None else "max fitness: none")
        print(summary.confirmed_line())
    return 0 if outcome.failed == 0 else 1
