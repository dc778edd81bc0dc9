"""``rled pil``: processor-in-the-loop run of a cross-compiled law."""

from __future__ import annotations

import argparse

from controllers import LAW_NAMES

from .cli import echo


def _cmd_pil(args: argparse.Namespace) -> int:
    import robot_models
    from codegen.target import get_target

    from .pil import pil, write_pil_outputs
    from .run import run_scenario
    from .scenario import arm_scenario, paper_scenario

    target = get_target(args.target)
    base = paper_scenario() if args.robot == "two_link_benchmark" else arm_scenario(args.robot)
    scenario = base.replace(mode="sampled", sample_dt=args.sampled, horizon=args.horizon, laws=(args.law,))
    dyn = robot_models.derive(robot_models.load_robot(args.robot))
    runs = pil(args.robot, args.law, args.target, scenario, f"{args.out}/firmware", dynamics=dyn)
    double = run_scenario(scenario, dynamics=dyn, progress=False).runs[args.law]
    metrics = write_pil_outputs(args.out, scenario, runs, double, dyn, target)
    ins = metrics["instructions_per_step"]
    echo(f"instructions/step min {ins['min']} median {ins['median']:g} max {ins['max']}; "
         f"CPU load {100 * metrics['cpu_load']['median']:.2f} % at {target.clock_hz / 1e6:g} MHz")
    for k, v in metrics["window_metric_differences_deg"].items():
        echo(f"window metrics {k}: {v:.2e} deg")
    echo(f"wrote {args.out}")
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the pil subcommand."""
    p = sub.add_parser("pil", help="processor-in-the-loop: the emulated firmware against the host plant")
    p.add_argument("--robot", required=True, help="robot name (rled robots lists them)")
    p.add_argument("--law", choices=list(LAW_NAMES), required=True)
    p.add_argument("--target", choices=["cortex-m4f", "cortex-m7"], default="cortex-m4f")
    p.add_argument("--sampled", type=float, default=1e-3, metavar="TS", help="controller period [s]")
    p.add_argument("--horizon", type=float, default=10.0, help="simulated time [s]")
    p.add_argument("--out", default="rled-pil", help="output directory")
    handlers["pil"] = _cmd_pil
