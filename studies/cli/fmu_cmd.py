"""``rled fmu``: a law as an FMI 3.0/2.0 co-simulation unit (controller or closed loop)."""

from __future__ import annotations

import argparse

from .common import add_gains_option, add_robot_options, echo, load_cli_robot


def _cmd_fmu(args: argparse.Namespace) -> int:
    from ..jobs.fmu import build_fmu, check_request

    if not args.robot or not args.law or not args.out:
        raise ValueError("rled fmu needs --robot NAME --law LAW --out DIR")
    check_request(args.law, args.fmi, args.unit, args.real, args.sampled, args.reference)  # before the robot is loaded
    robot = load_cli_robot(args)
    r = build_fmu(
        robot.name,
        args.law,
        args.out,
        fmi=args.fmi,
        unit=args.unit,
        real=args.real,
        sampled=args.sampled,
        epsilon=args.epsilon,
        horizon=args.horizon,
        force=args.force,
        robot=robot,
        reference=args.reference,
        gains_file=args.gains,
    )
    echo(
        f"wrote {r.path} (FMI {'3.0' if r.fmu.version == '3' else '2.0'} co-simulation, {r.unit} unit of "
        f"{r.law} on {r.robot}, {r.fmu.variables} variables)"
    )
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the fmu subcommand."""
    p = sub.add_parser("fmu", help="write an FMI co-simulation unit (.fmu) of a law or of its closed loop")
    add_robot_options(p)
    add_gains_option(p)
    p.add_argument("--law", help="which law (rled codegen --help lists them)")
    p.add_argument("--out", help="output directory (owned by rled: created with a manifest)")
    p.add_argument("--fmi", default="3", help="FMI version: 3 (3.0, default) or 2 (2.0)")
    p.add_argument(
        "--unit",
        default="controller",
        help="controller (the sampled law; needs --sampled) or "
        "closed-loop (plant, motors and law integrated inside each step)",
    )
    p.add_argument("--real", default="double", help="casadi_real of the controller unit: double or float")
    p.add_argument(
        "--sampled",
        type=float,
        default=None,
        metavar="TS",
        help="sample period [s]: the controller unit's communication step; the closed-loop unit's "
        "sampled mode (zero-order hold), as rled simulate --sampled",
    )
    p.add_argument(
        "--reference",
        default="inputs",
        help="the controller unit's reference: inputs (qd, dqd, ddqd, dddqd; default) or builtin (the "
        "robot's default study's reference, evaluated in the unit at every sample; qd is then an output)",
    )
    p.add_argument("--epsilon", type=float, default=None, help="boundary-layer width (Remark 4)")
    p.add_argument("--horizon", type=float, default=None, help="the description's default stop time [s]")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing directory rled did not create (its other files are kept)",
    )
    handlers["fmu"] = _cmd_fmu
