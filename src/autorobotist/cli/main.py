"""``autorobotist`` command line: the table of sub-commands (:data:`COMMANDS`), one module per group.

User errors (bad files, invalid bodies, unknown names) exit with code 2 and one line on stderr,
never a traceback.  Set ``AUTOROBOTIST_DEBUG=1`` to see tracebacks.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import signal
import sys
from typing import TextIO

from autorobotist.cli import (
    commands_confirm,
    commands_demo,
    commands_doctor,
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
    commands_confirm.cmd_confirm,
    commands_demo.cmd_demo,
    commands_library.cmd_library,
    commands_report.cmd_report,
    commands_report.cmd_rollout,
    commands_experiment.cmd_experiment,
    commands_doctor.cmd_doctor,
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
    terminated: list[int] = []

    def _terminate(signum: int, frame: object) -> None:  # SIGTERM: stop like Ctrl-C (workers closed, run "stopped")
        terminated.append(signum)
        raise KeyboardInterrupt

    previous = None
    with contextlib.suppress(ValueError):  # not the main thread (embedded use): leave signals alone
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _dispatch(args, terminated)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _one_line(msg: object, limit: int = 2000) -> str:
    """An error message fit for a terminal: no control characters or secrets, at most ``limit`` characters."""
    from autorobotist.sanitize import clip, scrub, strip_control

    return clip(strip_control(scrub(str(msg))).replace("\n", " "), limit)


class TerminalSafeStdout(io.TextIOBase):
    """stdout while a command runs: control characters (ANSI escapes, ``\\r``, BEL...) and bidi overrides
    stripped, then secrets scrubbed, in everything printed.  Model-written text (skill conditions, leaf
    descriptions, labels) reaches ``library show``, ``show``, ``compare``, experiment tables...: none of it
    may retitle, clear or reorder the user's terminal.  Newlines and tabs pass."""

    def __init__(self, inner: TextIO):
        self.inner = inner

    def write(self, text: str) -> int:
        from autorobotist.sanitize import scrub, strip_control

        self.inner.write(scrub(strip_control(text)))
        return len(text)

    def flush(self) -> None:
        self.inner.flush()

    def isatty(self) -> bool:
        return self.inner.isatty()

    def fileno(self) -> int:
        return self.inner.fileno()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return getattr(self.inner, "encoding", "utf-8")


def _writes_data(args: argparse.Namespace) -> bool:
    """Commands whose stdout is a data file (CSV, JSONL, library JSON): passed through unchanged."""
    return args._handler is commands_run.cmd_export or (
        args._handler is commands_library.cmd_library and getattr(args, "action", "") == "export")


def _dispatch(args: argparse.Namespace, terminated: list[int]) -> int:
    try:
        if _writes_data(args):
            return int(args._handler(args) or 0)
        saved, sys.stdout = sys.stdout, TerminalSafeStdout(sys.stdout)
        try:
            return int(args._handler(args) or 0)
        finally:
            with contextlib.suppress(Exception):
                sys.stdout.flush()
            sys.stdout = saved
    except KeyboardInterrupt:
        print("autorobotist: terminated" if terminated else "autorobotist: interrupted", file=sys.stderr)
        return 143 if terminated else 130
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except Exception as exc:
        if os.environ.get("AUTOROBOTIST_DEBUG"):
            raise
        # OSError: a full disk, a read-only or missing path, no permission: the user's to fix, named in one line
        if isinstance(exc, (CLIError, ValueError, KeyError, OSError)):
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            print(f"autorobotist: error: {_one_line(msg)}", file=sys.stderr)
            return 2
        print(f"autorobotist: internal error: {type(exc).__name__}: {_one_line(exc)} "
              "(set AUTOROBOTIST_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
