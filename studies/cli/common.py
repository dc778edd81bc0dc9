"""What every ``rled`` subcommand shares: output lines, the robot options, the robot they name."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ...controllers.gains import Gains

Command = Callable[[argparse.Namespace], int]
"""A subcommand's handler: the parsed arguments in, the exit code out."""


def echo(text: str = "") -> None:
    """Write one line of command output to stdout (all subcommands print through here)."""
    sys.stdout.write(f"{text}\n")


def add_robot_options(p: argparse.ArgumentParser, required: bool = False, default: str | None = None) -> None:
    """``--robot NAME|x.urdf`` and ``--actuators FILE`` (the motor data a URDF lacks)."""
    p.add_argument(
        "--robot",
        required=required,
        default=default,
        metavar="NAME|URDF",
        help="catalogue robot (rled robots lists them) or a .urdf file with --actuators"
        + (f" (default: {default})" if default else ""),
    )
    p.add_argument(
        "--actuators",
        metavar="FILE",
        help="JSON or TOML motor data: L, R, Ke, KN, J (one value per joint) and an optional "
        "'nominal' table; required with a .urdf robot, replaces a catalogue robot's motors",
    )


def robot_overrides(args: argparse.Namespace) -> dict[str, object]:
    """``load_robot`` overrides from ``--actuators``; a URDF without it is refused here."""
    from ..scenario.inputs import load_actuators

    if getattr(args, "actuators", None) is None:
        if str(args.robot).lower().endswith(".urdf"):
            raise ValueError(
                f"--robot {args.robot} is a URDF, which holds no motor data: add --actuators FILE "
                "(JSON/TOML with L, R, Ke, KN, J per joint)"
            )
        return {}
    true, nominal = load_actuators(args.actuators)
    overrides: dict[str, object] = {"actuators": true}
    if nominal is not None:
        overrides["nominal_actuators"] = nominal
    return overrides


def load_cli_robot(args: argparse.Namespace):
    """The robot of ``--robot`` with the motors of ``--actuators``."""
    from ... import robot_models

    return robot_models.load_robot(args.robot, **robot_overrides(args))


def add_gains_option(p: argparse.ArgumentParser) -> None:
    """``--gains FILE``: a gains file (JSON or TOML; keys left out keep the defaults)."""
    p.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="gains file (JSON/TOML, e.g. rled tune's tuned-gains/<law>.toml or rled verify --design's); "
        "keys left out keep the robot's default gains",
    )


def gains_of(args: argparse.Namespace, base: Gains) -> Gains:
    """``base`` with the values of ``--gains FILE`` (validated; an error names the file and the key)."""
    if getattr(args, "gains", None) is None:
        return base
    from ..jobs.verify import load_gains

    return load_gains(args.gains, base=base)


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """``--workers N``, ``--scheduler ADDRESS`` and ``--scheduler-timeout S``: where a study's tasks run."""
    from ..sweep.scheduler import DEFAULT_SCHEDULER_TIMEOUT

    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: one per core; 0: serial in this process)",
    )
    p.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="use the Dask cluster at ADDRESS (tcp://host:port)"
    )
    p.add_argument(
        "--scheduler-timeout",
        type=float,
        default=DEFAULT_SCHEDULER_TIMEOUT,
        metavar="S",
        help=f"seconds the --scheduler has to answer (default {DEFAULT_SCHEDULER_TIMEOUT:g})",
    )


def check_certify_options(gap: float, budget: int, gap_flag: str = "--gap", budget_flag: str = "--budget") -> None:
    """Refuse a certified verification's relative gap that is not positive and finite, or a box budget below 1."""
    import math

    if not (gap > 0 and math.isfinite(gap)):
        raise ValueError(f"{gap_flag} must be a positive relative gap such as 0.01, got {gap}")
    if budget < 1:
        raise ValueError(f"{budget_flag} must be a positive number of boxes, got {budget}")
