"""``rled reproduce`` and ``rled simulate``."""

from __future__ import annotations

import argparse
import json

from ...codegen.schemes import SCHEMES, Scheme
from ...controllers import law_names
from ...controllers.imperfections import DEFAULT_NOISE_DT
from ...controllers.modes import Mode
from ...controllers.parameter_schema import Group, Size, names, parameter
from ...controllers.reference import DEFAULT_HORIZON
from ..scenario.model import DEFAULT_LOG_DT, DEFAULT_RTOL
from .common import add_robot_options, echo, load_cli_robot


def _add_run_options(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument("--out", default=default_out, help=f"output directory (default {default_out})")
    p.add_argument("--horizon", type=float, default=None, help=f"simulated time [s] (default {DEFAULT_HORIZON:g})")
    p.add_argument("--dt", type=float, default=None, help="integration step [s]")
    p.add_argument(
        "--log-dt",
        type=float,
        default=None,
        metavar="S",
        help=f"spacing of the logged samples [s] (default {DEFAULT_LOG_DT:g}, or --dt if larger)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing directory rled did not create (its other files are kept)",
    )
    p.add_argument("--laws", "--law", nargs="+", choices=law_names(), default=None, help="laws to compare")
    p.add_argument("--epsilon", type=float, default=None, help="boundary-layer width (Remark 4); default: pure sgn")
    p.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="gains file (JSON/TOML, e.g. rled tune's tuned-gains/<law>.toml; keys left out keep the defaults); "
        "every law runs with them on its parametric library (--set and --epsilon apply on top)",
    )
    p.add_argument(
        "--sampled",
        type=float,
        default=None,
        metavar="TS",
        help="simulate a digital controller with period TS [s] (zero-order hold)",
    )
    p.add_argument(
        "--scheme",
        choices=SCHEMES,
        default=None,
        help="integration scheme: exponential (the currents' R/L exact; the default for sgn laws and "
        "the sampled mode), rk4, or adaptive (Rodas5P, or ROS34PW2 on large arms, with error control; the default when every law "
        "is smooth, e.g. with --epsilon, in the continuous mode)",
    )
    p.add_argument(
        "--rtol",
        type=float,
        default=None,
        metavar="TOL",
        help=f"tolerance (relative and absolute) of the adaptive scheme (default {DEFAULT_RTOL:g})",
    )
    p.add_argument(
        "--load-mass",
        type=float,
        default=None,
        metavar="KG",
        help="true load mass [kg] (robots that have one, e.g. two_link_benchmark), at run time",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE[,VALUE...]",
        dest="parameters",
        help=f"a number at run time: a gain ({', '.join(names(Group.GAIN, settable=True))}), "
        f"a true motor value ({', '.join(names(Group.TRUE))}) or a nominal one ({', '.join(names(Group.NOMINAL))}), "
        "one value per joint where it is a vector; repeatable. With --set or --load-mass every law runs on its parametric "
        "library, which the cache keeps for any numbers (no recompilation)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    g = p.add_argument_group(
        "drive and sensor imperfections (controllers.imperfections; any of them runs the parametric simulator)"
    )
    g.add_argument(
        "--voltage-limit",
        type=float,
        nargs="+",
        default=None,
        metavar="V",
        help="the drive saturates the applied voltage at +-V (one value, or one per joint)",
    )
    g.add_argument(
        "--current-limit",
        type=float,
        nargs="+",
        default=None,
        metavar="A",
        help="the drive clamps the voltage to Ke*dq +- R*A, so |I| does not grow beyond A",
    )
    g.add_argument(
        "--encoder-counts",
        type=int,
        default=None,
        metavar="N",
        help="the controller sees angles quantised to 2*pi/N (counts per revolution)",
    )
    g.add_argument(
        "--current-noise",
        type=float,
        default=None,
        metavar="STD",
        help="Gaussian current-sensor noise of standard deviation STD [A]",
    )
    g.add_argument("--noise-seed", type=int, default=0, help="seed of the current-sensor noise (default 0)")
    g.add_argument(
        "--noise-dt",
        type=float,
        default=None,
        metavar="S",
        help=f"continuous mode: a new noise draw every S seconds (default {DEFAULT_NOISE_DT:g}; sampled: every sample)",
    )
    g.add_argument("--delay", action="store_true", help="one sample of computation delay (needs --sampled)")


def _imperfections(args: argparse.Namespace):
    """The imperfections of the command line (all off when no flag is given)."""
    from ...controllers.imperfections import Imperfections

    def joints(v):
        return None if v is None else (v[0] if len(v) == 1 else tuple(v))

    return Imperfections(
        voltage_limit=joints(args.voltage_limit),
        current_limit=joints(args.current_limit),
        encoder_counts=args.encoder_counts,
        current_noise_std=args.current_noise or 0.0,
        noise_seed=args.noise_seed,
        noise_dt=DEFAULT_NOISE_DT if args.noise_dt is None else args.noise_dt,
        delay=args.delay,
    )


def _steps(m: dict) -> str:
    """A law's step count: the adaptive scheme's substeps, or the fixed steps."""
    if "substeps" in m:
        return f"{m['substeps']} substeps (rtol {m['rtol']:g})"
    return f"{m['steps']} steps"


def _scenario(args: argparse.Namespace, base):
    """``base`` with the command-line changes."""
    changes: dict[str, object] = {}
    if args.horizon is not None:
        changes["horizon"] = args.horizon
    if args.dt is not None:
        changes["dt"] = args.dt
        changes["log_dt"] = max(args.dt, DEFAULT_LOG_DT)
    if args.log_dt is not None:
        changes["log_dt"] = args.log_dt
    if args.laws:
        changes["laws"] = tuple(args.laws)
    if args.scheme is not None:
        changes["scheme"] = args.scheme
    if args.rtol is not None:
        changes["rtol"] = args.rtol
    if args.sampled is not None:
        changes["mode"] = Mode.SAMPLED
        changes["sample_dt"] = args.sampled
    gains = base.gains
    if args.gains is not None:
        from ..jobs.verify import load_gains

        gains = load_gains(args.gains, base=base.gains)
    if args.epsilon is not None:
        gains = gains.replace(epsilon=args.epsilon)
    if gains is not base.gains:
        changes["gains"] = gains
    parameters = _parameters(args)
    if args.gains is not None:  # run-time values: a gains file compiles nothing beyond the law's library
        from_file = {k: v for k, v in gains.as_dict().items() if v is not None}
        parameters = {**from_file, **parameters}  # --set on top of the file
    if parameters:
        changes["parameters"] = parameters
    imperfections = _imperfections(args)
    if imperfections.active:
        changes["imperfections"] = imperfections
    scenario = base.replace(**changes) if changes else base
    if args.rtol is not None and scenario.scheme != Scheme.ADAPTIVE:
        raise ValueError(
            f"--rtol {args.rtol:g} sets the adaptive scheme's tolerance, but this run uses the "
            f"{scenario.scheme} scheme with a fixed step; add --scheme adaptive (smooth laws, e.g. "
            "with --epsilon, continuous mode) or drop --rtol"
        )
    return scenario


RUN_TIME_NAMES = names(settable=True)
"""What --set may name (``studies.simulate.parametric_simulator.parameter_set``; epsilon has --epsilon, the load --load-mass)."""


def _parameters(args: argparse.Namespace) -> dict[str, object]:
    """``--load-mass`` and the ``--set NAME=VALUE[,VALUE...]`` items as parameter_set overrides."""
    out: dict[str, object] = {}
    if args.load_mass is not None:
        out["load_mass"] = args.load_mass
    for item in args.parameters:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in RUN_TIME_NAMES:
            raise ValueError(
                f"--set {item!r}: expected NAME=VALUE[,VALUE...] with NAME one of {', '.join(RUN_TIME_NAMES)}"
            )
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise ValueError(f"--set {item!r}: {text!r} is not a number or a comma-separated list of numbers") from None
        if name in out:
            raise ValueError(f"--set {name} is given twice")
        scalar = parameter(name).size == Size.ONE
        if scalar and len(values) != 1:
            raise ValueError(f"--set {item!r}: {name} is one number")
        out[name] = values[0] if scalar else values
    return out


def _summary(reproduction) -> None:
    metrics = reproduction.metrics
    for law, m in metrics["laws"].items():
        label = list(m["rms_error_deg"])[-1]
        drive = (
            f" (applied {m['max_abs_applied_voltage']:.3g} V, drive clamps {100 * m['saturated_fraction']:.1f} % of the time)"
            if "saturated_fraction" in m
            else ""
        )
        echo(
            f"{law:14s} RMS error {label} s: {', '.join(f'{v:.4f}' for v in m['rms_error_deg'][label])} deg"
            f"   max |u| {m['max_abs_voltage']:.3g} V{drive}   {_steps(m)} in {m['wall_s']:.2f} s"
        )
    if "step_halving" in metrics:
        h = metrics["step_halving"]
        echo(
            f"step halving: largest change {h['max_change_deg']:.2e} deg (tolerance {h['tolerance_deg']}): "
            + ("ok" if h["holds"] else "EXCEEDED")
        )
    echo(f"wrote {len(reproduction.files)} files to {reproduction.out_dir} in {reproduction.wall_s:.2f} s")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ... import robot_models
    from ..jobs.reproduce import reproduce
    from ..scenario.model import paper_scenario

    scenario = _scenario(args, paper_scenario())
    dynamics = robot_models.derive(robot_models.load_robot(scenario.robot))  # the robot, resolved once
    result = reproduce(
        args.out,
        scenario,
        halving=args.check_step or not args.no_halving,
        progress=False if args.no_progress else None,
        dynamics=dynamics,
        force=args.force,
        command="rled reproduce",
    )
    _summary(result)
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ... import robot_models
    from ..jobs.reproduce import reproduce
    from ..scenario.model import default_scenario

    robot = load_cli_robot(args)  # the robot, resolved once
    scenario = _scenario(args, default_scenario(robot))
    result = reproduce(
        args.out,
        scenario,
        halving=args.check_step,
        progress=False if args.no_progress else None,
        dynamics=robot_models.derive(robot),
        force=args.force,
        command=f"rled simulate --robot {args.robot}",
    )
    _summary(result)
    if args.json:
        echo(json.dumps(result.metrics["laws"], indent=2))
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the reproduce and simulate subcommands."""
    p = sub.add_parser("reproduce", help="reproduce Section IV of the paper (the main job)")
    _add_run_options(p, "rled-reproduce")
    p.add_argument("--no-halving", action="store_true", help="skip the step-halving convergence check")
    p.add_argument(
        "--check-step",
        action="store_true",
        help="validate the step by halving (the default here; overrides --no-halving)",
    )
    handlers["reproduce"] = _cmd_reproduce
    p = sub.add_parser("simulate", help="simulate a robot under the laws (ur5, panda, ...)")
    add_robot_options(p, required=True)
    _add_run_options(p, "rled-simulate")
    p.add_argument("--json", action="store_true", help="also print the metrics as JSON")
    p.add_argument(
        "--check-step", action="store_true", help="validate the step: run again at dt/2 and report the change per law"
    )
    handlers["simulate"] = _cmd_simulate
