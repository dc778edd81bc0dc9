"""``rled tune``: tune every law's gains for the same drive and uncertainty, then compare them held out."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping

from .common import add_cluster_options, echo


def verify_check(spec) -> Callable[[str, Mapping[str, float]], dict[str, object]]:
    """A check of a law's tuned gains by ``rled verify`` (P, Q and the paper's conditions), for the report."""
    from ... import robot_models
    from ..jobs.verify import verify
    from ..scenario.model import default_scenario
    from ..tune.gain_sets import tuned_gains

    robot = robot_models.load_robot(str(spec.sweep.base.get("robot", "two_link_benchmark")))
    dynamics = robot_models.derive(robot)
    scenario = default_scenario(robot, horizon=spec.sweep.horizon)

    def check(law: str, values: Mapping[str, float]) -> dict[str, object]:
        report = verify(dynamics, gains=tuned_gains(spec, law, values), scenario=scenario)
        facts: dict[str, object] = {
            "P positive definite": bool(report.positivity.P_positive_definite),
            "Q positive definite": bool(report.positivity.Q_positive_definite),
            f"gamma >= max(1, kappa) = {report.assumption_bound:.4g}": bool(report.assumption_holds),
        }
        for c in report.conditions:
            facts[f"({c.equation})"] = "holds" if c.holds else "fails"
        facts["bounds"] = "sampled over the workspace (rled verify), not certified"
        return facts

    return check


def _cmd_tune(args: argparse.Namespace) -> int:
    from ..tune import load_tune_spec, run_tune

    spec = load_tune_spec(args.spec).replace(budget=args.budget, samples=args.samples, horizon=args.horizon)
    if args.scheduler is not None:  # a peer that is no Dask scheduler: refused in time, not waited on
        from ..sweep.scheduler import check_scheduler

        check_scheduler(args.scheduler, args.scheduler_timeout)
    command = f"rled tune {args.spec}"
    try:
        outcome = run_tune(
            spec,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            progress=False if args.no_progress else None,
            check=None if args.no_verify else verify_check(spec),
            command=command,
        )
    except KeyboardInterrupt:
        sys.stderr.write(
            f"rled tune: interrupted; finished generations are kept in {args.out}/state, "
            "rerun with --resume to complete the tuning\n"
        )
        return 130
    echo(
        f"{len(spec.laws)} laws x {spec.budget} candidates on {spec.samples} samples: evaluated "
        f"{outcome.generations_run} of {outcome.generations_total} generations ({outcome.candidates_run} candidates) "
        f"in {outcome.tune_s:.1f} s, held-out comparison on {spec.held_out_samples} samples in {outcome.holdout_s:.1f} s"
    )
    for law, best in outcome.best.items():
        if best is None:
            echo(f"{law:14s} no feasible candidate")
        else:
            gains = ", ".join(f"{g.name}={float(best[g.name]):.4g}" for g in spec.gains[law])
            echo(f"{law:14s} objective {float(best['objective']):.4g} deg at {gains}")
    echo(
        f"wrote {len(outcome.files)} files to {outcome.out_dir} (tuned-gains/, history.parquet, comparison.parquet, report.md)"
    )
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the tune subcommand."""
    from ..tune import PRESETS

    p = sub.add_parser(
        "tune",
        help="tune each law's gains with CMA-ES for the same drive and uncertainty, then compare held out",
        description=f"SPEC is a TOML file or a preset: {', '.join(PRESETS)}",
    )
    p.add_argument("spec", metavar="SPEC", help="tuning spec (.toml) or preset name")
    p.add_argument("--out", required=True, help="output directory (created; must not exist unless --resume)")
    p.add_argument("--budget", type=int, default=None, help="candidates per law")
    p.add_argument("--samples", type=int, default=None, help="uncertainty samples every candidate runs on")
    p.add_argument("--horizon", type=float, default=None, help="simulated time per sample [s]")
    add_cluster_options(p)
    p.add_argument("--resume", action="store_true", help="complete an interrupted tuning in --out")
    p.add_argument("--no-verify", action="store_true", help="skip rled verify on the tuned gains in the report")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    handlers["tune"] = _cmd_tune
