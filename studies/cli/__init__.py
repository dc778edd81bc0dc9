"""The ``rled`` command line."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Sequence

from .common import Command, echo

log = logging.getLogger("rled")


def _cmd_robots(args: argparse.Namespace) -> int:
    from ... import robot_models

    for name in robot_models.list_robots():
        robot = robot_models.load_robot(name)
        echo(f"{name:20s} n={robot.n}  {robot.description}")
    echo("(or a path to a .urdf file, with --actuators FILE giving its motor data)")
    return 0


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Command]]:
    """The argument parser and the handler of each subcommand."""
    parser = argparse.ArgumentParser(
        prog="rled", description="Hybrid adaptive/robust control of robots driven by DC motors"
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details and show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    handlers: dict[str, Command] = {}
    sub.add_parser("robots", help="list the built-in robots")
    handlers["robots"] = _cmd_robots
    for register in _EXTRA_COMMANDS:
        register(sub, handlers)
    for command in sub.choices.values():  # -v after the subcommand too; SUPPRESS keeps the main flag's value
        command.add_argument(
            "-v",
            "--verbose",
            action="store_true",
            default=argparse.SUPPRESS,
            help="log progress details and show tracebacks",
        )
    return parser, handlers


# Subcommands defined in other modules register themselves here (name, parser setup, handler).
_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction, dict[str, Command]], None]] = []


def _load_extra_commands() -> None:
    # Imported when the parser is built, so that `import rled.studies.cli` stays light.
    from . import codegen_cmd as cli_codegen
    from . import fmu_cmd as cli_fmu
    from . import pil_cmd as cli_pil
    from . import reproduce_cmd as cli_reproduce
    from . import sweep_cmd as cli_sweep
    from . import tune_cmd as cli_tune
    from . import verify_cmd as cli_verify

    for register in (
        cli_codegen.register,
        cli_reproduce.register,
        cli_verify.register,
        cli_pil.register,
        cli_sweep.register,
        cli_tune.register,
        cli_fmu.register,
    ):
        if register not in _EXTRA_COMMANDS:
            _EXTRA_COMMANDS.append(register)


EXPECTED_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    TypeError,
    KeyError,
    OSError,
    RuntimeError,
    ArithmeticError,
)
"""Failures the user can fix (bad input, paths, compiler, divergence): one line and exit code 2."""

MAX_MESSAGE = 600


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rled`` console script.

    The error boundary: an expected failure prints one line ``rled CMD: error: ...`` and returns 2,
    Ctrl-C returns 130, anything else is reported as an internal error (exit 1); ``-v`` adds the
    traceback.
    """
    try:
        _load_extra_commands()
        parser, handlers = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:  # Ctrl-C while starting up
        sys.stderr.write("rled: interrupted\n")
        return 130
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    previous = _terminate_like_ctrl_c()
    try:
        return handlers[args.command](args)
    except BrokenPipeError:  # the reader went away (e.g. `rled verify --json | head`)
        sys.stdout = open(os.devnull, "w")
        return 0
    except Terminated:
        _report(args, "terminated; nothing was written to the output directory (any previous result is kept)")
        return 143
    except KeyboardInterrupt:
        _report(args, "interrupted; nothing was written to the output directory (any previous result is kept)")
        return 130
    except EXPECTED_ERRORS as exc:
        _report(args, f"error: {describe(exc)}")
        return 2
    except Exception as exc:
        _report(
            args, f"internal error: {type(exc).__name__}: {describe(exc)} (please report it; -v shows the traceback)"
        )
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every clean-up on the way out runs (working directories
    beside the output are removed, finished sweep batches are kept)."""


def _terminate_like_ctrl_c():
    """Install the SIGTERM handler (main thread only); the previous handler, or None."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise Terminated()

    return signal.signal(signal.SIGTERM, handler)


def describe(exc: BaseException) -> str:
    """One line naming the problem: OSErrors as 'reason: path', others by their message."""
    if isinstance(exc, OSError) and exc.strerror and not isinstance(exc, BrokenPipeError):
        names = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        text = f"{exc.strerror}: {names}" if names else exc.strerror
    else:
        text = str(exc) or type(exc).__name__
        if isinstance(exc, KeyError):
            text = f"missing key {text}"
    text = " ".join(text.split())
    if len(text) > MAX_MESSAGE:
        text = text[:MAX_MESSAGE] + " ... (-v shows all)"
    return text


def _report(args: argparse.Namespace, line: str) -> None:
    if getattr(args, "verbose", False):
        traceback.print_exc(file=sys.stderr)
    sys.stderr.write(f"rled {args.command}: {line}\n")


if __name__ == "__main__":
    sys.exit(main())
