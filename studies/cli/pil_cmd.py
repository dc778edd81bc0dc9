"""``rled pil``: processor-in-the-loop run of a cross-compiled law."""

from __future__ import annotations

import argparse

from ...codegen.capi import CONTROL_PERIOD
from ...controllers import law_names
from ...controllers.modes import Mode
from ...controllers.reference import DEFAULT_HORIZON
from .common import add_gains_option, add_robot_options, echo, gains_of, load_cli_robot


def _cmd_pil(args: argparse.Namespace) -> int:
    from ... import robot_models
    from ...codegen.mcu import get_target
    from ..jobs.bounds import check_pil_size
    from ..jobs.pil import pil, write_pil_outputs
    from ..results.owned_output import check_target, owned_output
    from ..scenario.model import default_scenario
    from ..simulate.run import run_scenario

    target = get_target(args.target)
    check_pil_size(args.horizon, args.sampled, args.max_steps)  # before anything is built or emulated
    out = check_target(args.out, args.force)  # refused before the emulation, not after it
    robot = load_cli_robot(args)  # the robot, resolved once
    scenario = default_scenario(robot)
    scenario = scenario.replace(
        mode=Mode.SAMPLED,
        sample_dt=args.sampled,
        horizon=args.horizon,
        laws=(args.law,),
        gains=gains_of(args, scenario.gains),
    )
    dyn = robot_models.derive(robot)
    command = f"rled pil --robot {args.robot} --law {args.law} --target {args.target} --sampled {args.sampled:g}"
    with owned_output(out, command, force=args.force) as staging:
        runs = pil(
            robot.name, args.law, args.target, scenario, staging / "firmware", dynamics=dyn, max_steps=args.max_steps
        )
        double = run_scenario(scenario, dynamics=dyn, progress=False).runs[args.law]
        metrics = write_pil_outputs(staging, scenario, runs, double, dyn, target)
    ins = metrics["instructions_per_step"]
    echo(
        f"instructions/step min {ins['min']} median {ins['median']:g} max {ins['max']}; "
        f"CPU load {100 * metrics['cpu_load']['median']:.2f} % at {target.clock_hz / 1e6:g} MHz"
    )
    for k, v in metrics["window_metric_differences_deg"].items():
        echo(f"window metrics {k}: {v:.2e} deg")
    echo(f"wrote {args.out}")
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the pil subcommand."""
    from ..jobs.bounds import DEFAULT_MAX_STEPS

    p = sub.add_parser("pil", help="processor-in-the-loop: the emulated firmware against the host plant")
    add_robot_options(p, required=True)
    add_gains_option(p)
    p.add_argument("--law", choices=law_names(), required=True)
    p.add_argument("--target", choices=["cortex-m4f", "cortex-m7"], default="cortex-m4f")
    p.add_argument(
        "--sampled",
        type=float,
        default=CONTROL_PERIOD,
        metavar="TS",
        help="controller period [s] (default: %(default)s)",
    )
    p.add_argument("--horizon", type=float, default=DEFAULT_HORIZON, help="simulated time [s] (default: %(default)s)")
    p.add_argument(
        "--max-steps",
        type=int,
        default=DEFAULT_MAX_STEPS,
        metavar="N",
        help=f"refuse a run of more emulated controller steps (default {DEFAULT_MAX_STEPS:,})",
    )
    p.add_argument("--out", default="rled-pil", help="output directory")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing directory rled did not create (its other files are kept)",
    )
    handlers["pil"] = _cmd_pil
