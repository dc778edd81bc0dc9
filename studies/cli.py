"""The ``rled`` command line."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Callable, Sequence

log = logging.getLogger("rled")

Command = Callable[[argparse.Namespace], int]


def echo(text: str = "") -> None:
    """Write one line of command output to stdout (all subcommands print through here)."""
    sys.stdout.write(f"{text}\n")


def _cmd_robots(args: argparse.Namespace) -> int:
    import robot_models

    for name in robot_models.list_robots():
        robot = robot_models.load_robot(name)
        echo(f"{name:20s} n={robot.n}  {robot.description}")
    echo("(or a path to a .urdf file, with motor data given in Python)")
    return 0


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Command]]:
    """The argument parser and the handler of each subcommand."""
    parser = argparse.ArgumentParser(
        prog="rled", description="Hybrid adaptive/robust control of robots driven by DC motors"
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)
    handlers: dict[str, Command] = {}
    sub.add_parser("robots", help="list the built-in robots")
    handlers["robots"] = _cmd_robots
    for register in _EXTRA_COMMANDS:
        register(sub, handlers)
    return parser, handlers


# Subcommands defined in other modules register themselves here (name, parser setup, handler).
_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction, dict[str, Command]], None]] = []


def _load_extra_commands() -> None:
    import importlib

    for module in ("studies.cli_codegen", "studies.cli_reproduce", "studies.cli_verify", "studies.cli_sweep"):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue
        if mod.register not in _EXTRA_COMMANDS:
            _EXTRA_COMMANDS.append(mod.register)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rled`` console script."""
    _load_extra_commands()
    parser, handlers = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return handlers[args.command](args)
    except BrokenPipeError:  # the reader went away (e.g. `rled verify --json | head`)
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keeps the interpreter's final flush quiet
        return 0
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        sys.stderr.write(f"rled {args.command}: error: {exc}\n")
        return 2


if __name__ == "__main__":
    sys.exit(main())
