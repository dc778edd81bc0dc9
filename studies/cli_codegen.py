"""``rled codegen``: embedded C for a law, or the whole committed ``generated/`` tree."""

from __future__ import annotations

import argparse

from controllers import LAW_NAMES

from .cli import echo


def _cmd_codegen(args: argparse.Namespace) -> int:
    args.real = args.real_explicit or "double"
    from .generate import GENERATED_DIR, generate_all, generate_law

    if args.all:
        out = args.out or GENERATED_DIR
        results = generate_all(out)
        for r in results:
            echo(f"{r.unit.out_dir}: {r.law} ({r.real})")
        return 0
    if not args.robot or not args.law or not args.out:
        raise ValueError("rled codegen needs --robot NAME --law LAW --out DIR (or --all)")
    if args.target:
        return _cmd_target(args)
    r = generate_law(args.robot, args.law, args.out, real=args.real)
    echo(f"wrote {r.unit.prefix} ({r.real}) to {r.unit.out_dir}: {r.unit.header.name}, {r.unit.source.name}, "
          f"{r.unit.unit.source.name}, example_main.c, Makefile")
    return 0


def _cmd_target(args: argparse.Namespace) -> int:
    from .scenario import arm_scenario, paper_scenario
    from .target import build_for_target

    scenario = paper_scenario() if args.robot == "two_link_benchmark" else arm_scenario(args.robot)
    if args.horizon is not None:
        scenario = scenario.replace(horizon=args.horizon)
    real = args.real_explicit or "float"
    built = build_for_target(args.robot, args.law, args.target, args.out, scenario, real=real)
    echo(built.table)
    echo(f"wrote {built.out_dir / 'target-report.json'}")
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the codegen subcommand."""
    p = sub.add_parser("codegen", help="generate embedded C for a control law")
    p.add_argument("--robot", help="robot name (rled robots lists them)")
    p.add_argument("--law", choices=list(LAW_NAMES), help="which law")
    p.add_argument("--out", help="output directory (with --all: default generated/)")
    p.add_argument("--real", choices=["double", "float"], default=None, dest="real_explicit",
                   help="casadi_real type (default double; float with --target)")
    p.add_argument("--target", choices=["cortex-m4f", "cortex-m7"], default=None,
                   help="cross-build for a microcontroller and write target-report.json")
    p.add_argument("--horizon", type=float, default=None,
                   help="with --target: seconds of the scenario whose states the step is measured on (default 10)")
    p.add_argument("--all", action="store_true", help="regenerate the committed generated/ tree")
    handlers["codegen"] = _cmd_codegen
