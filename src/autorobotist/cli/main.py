"""``autorobotist`` command line: the table of sub-commands (:data:`COMMANDS`), one module per group.

User errors (bad files, invalid bodies, unknown names) exit with code 2 and one line on stderr,
never a traceback.  Set ``AUTOROBOTIST_DEBUG=1`` to see tracebacks.
"""

from __future__ import annotations

import argparse
import os
import sys

from autorobotist.cli import (
    commands_demo,
    commands_eval,
    commands_experiment,
    commands_library,
    commands_report,
    commands_run,
)
from autorobotist.cli.common import CLIError, Configure, Handler

__all__ = ["COMMANDS", "CLIError", "build_parser", "main"]

_HANDLERS: tuple[Handler, ...] = (
    commands_eval.cmd_evaluate,
    commands_eval.cmd_tasks,
    commands_run.cmd_run,
    commands_run.cmd_resume,
    commands_run.cmd_show,
    commands_run.cmd_compare,
    commands_run.cmd_curve,
    commands_run.cmd_export,
    commands_run.cmd_upsample,
    commands_demo.cmd_demo,
    commands_library.cmd_library,
    commands_report.cmd_report,
    commands_report.cmd_rollout,
    commands_experiment.cmd_experiment,
)

COMMANDS: dict[str, tuple[str, Configure, Handler]] = {
    h.cli_command[0]: (h.cli_command[1], h.cli_command[2], h) for h in _HANDLERS  # type: ignore[attr-defined]
}
"""Sub-command name -> (help, configure(parser), handler(args) -> exit code), in ``--help`` order."""


def build_parser() -> argparse.ArgumentParser:
    from autorobotist import __version__

    parser = argparse.ArgumentParser(
        prog="autorobotist",
        description="Robot-morphology search in EvoGym with an inspectable skill library.",
    )
    parser.add_argument("--version", action="version", version=f"autorobotist {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, configure, handler) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        configure(p)
        p.set_defaults(_handler=handler)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_handler", None):
        parser.print_help()
        return 2
    try:
        return int(args._handler(args) or 0)
    except KeyboardInterrupt:
        print("autorobotist: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except Exception as exc:
        if os.environ.get("AUTOROBOTIST_DEBUG"):
            raise
        if isinstance(exc, (CLIError, ValueError, KeyError, FileNotFoundError, FileExistsError)):
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            print(f"autorobotist: error: {msg}", file=sys.stderr)
            return 2
        print(f"autorobotist: internal error: {type(exc).__name__}: {exc} "
              "(set AUTOROBOTIST_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
