"""``rled codegen``: embedded C for a law, or the whole committed ``generated/`` tree."""

from __future__ import annotations

import argparse

from ...controllers import law_names
from .common import add_gains_option, add_robot_options, echo, gains_of, load_cli_robot


def _cmd_codegen(args: argparse.Namespace) -> int:
    args.real = args.real_explicit or "double"
    from ..jobs.generate import GENERATED_DIR, generate_all, generate_law

    if args.all:
        if args.runtime_gains:
            raise ValueError(
                "--all regenerates the committed constant-folded tree; --runtime-gains needs --robot, --law and --out"
            )
        out = GENERATED_DIR if args.out is None else args.out
        results = generate_all(out, force=args.force)
        for r in results:
            echo(f"{r.unit.out_dir}: {r.law} ({r.real})")
        return 0
    if not args.robot or not args.law or args.out is None:  # --out '' is refused by check_target
        raise ValueError("rled codegen needs --robot NAME --law LAW --out DIR (or --all)")
    if args.target:
        if args.runtime_gains:
            raise ValueError(
                "--runtime-gains is for the host C API; the firmware of --target folds the gains in "
                "(drop one of the two options)"
            )
        return _cmd_target(args)
    from ... import robot_models
    from ..scenario.model import default_gains

    dynamics = robot_models.derive(load_cli_robot(args))  # the robot, resolved once
    r = generate_law(
        dynamics.robot_name,
        args.law,
        args.out,
        real=args.real,
        gains=gains_of(args, default_gains(dynamics.robot)),
        dynamics=dynamics,
        force=args.force,
        runtime_gains=args.runtime_gains,
    )
    gains = " with run-time gains (" + r.unit.prefix + "_params)" if args.runtime_gains else ""
    echo(
        f"wrote {r.unit.prefix} ({r.real}){gains} to {r.unit.out_dir}: {r.unit.header.name}, {r.unit.source.name}, "
        f"{r.unit.unit.source.name}, example_main.c, Makefile"
    )
    return 0


def _cmd_target(args: argparse.Namespace) -> int:
    from ... import robot_models
    from ...codegen.mcu import get_target
    from ..jobs.target_build import build_for_target
    from ..results.owned_output import check_target, owned_output
    from ..scenario.model import default_scenario

    get_target(args.target).check_emulated(args.real_explicit or "float")  # before building, not in the emulator
    target = check_target(args.out, args.force)  # refused before the cross build, not after it
    robot = load_cli_robot(args)  # the robot, resolved once
    scenario = default_scenario(robot)
    scenario = scenario.replace(gains=gains_of(args, scenario.gains))
    if args.horizon is not None:
        scenario = scenario.replace(horizon=args.horizon)
    real = args.real_explicit or "float"
    command = f"rled codegen --robot {args.robot} --law {args.law} --target {args.target} --real {real}"
    with owned_output(target, command, force=args.force) as staging:
        built = build_for_target(
            robot.name, args.law, args.target, staging, scenario, real=real, dynamics=robot_models.derive(robot)
        )
    echo(built.table)
    echo(f"wrote {target / 'target-report.json'}")
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the codegen subcommand."""
    p = sub.add_parser("codegen", help="generate embedded C for a control law")
    add_robot_options(p)
    add_gains_option(p)
    p.add_argument("--law", choices=law_names(), help="which law")
    p.add_argument("--out", help="output directory (with --all: default generated/)")
    p.add_argument(
        "--real",
        choices=["double", "float"],
        default=None,
        dest="real_explicit",
        help="casadi_real type (default double; float with --target)",
    )
    p.add_argument(
        "--target",
        choices=["cortex-m4f", "cortex-m7"],
        default=None,
        help="cross-build for a microcontroller and write target-report.json",
    )
    p.add_argument(
        "--horizon",
        type=float,
        default=None,
        help="with --target: seconds of the scenario whose states the step is measured on (default 10)",
    )
    p.add_argument(
        "--runtime-gains",
        action="store_true",
        help="gains and nominal motor data as run-time inputs (a <prefix>_params struct with the "
        "default values) instead of folded into the code",
    )
    p.add_argument("--all", action="store_true", help="regenerate the committed generated/ tree")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing directory rled did not create (its other files are kept)",
    )
    handlers["codegen"] = _cmd_codegen
