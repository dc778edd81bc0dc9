"""``rled tune``: tune every law's gains for the same drive and uncertainty, then compare them held out."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping

from .common import add_cluster_options, check_certify_options, echo


def verify_check(spec, gap: float, budget: int) -> Callable[[str, Mapping[str, float]], dict[str, object]]:
    """A check of a law's tuned gains by ``rled verify --certify`` (the same ``studies.jobs.verify.verify``,
    with the relative ``gap`` and ``budget`` boxes per enclosure): P, Q and (13), (19), (25) certified,
    or the budget ran out (``certified_findings``), beside the sampled verdicts, for the report."""
    from ... import robot_models
    from ..jobs.verify import certified_findings, verify
    from ..scenario.model import default_scenario
    from ..tune.gain_sets import tuned_gains

    robot = robot_models.load_robot(str(spec.sweep.base.get("robot", "two_link_benchmark")))
    dynamics = robot_models.derive(robot)
    scenario = default_scenario(robot, horizon=spec.sweep.horizon)

    def check(law: str, values: Mapping[str, float]) -> dict[str, object]:
        report = verify(
            dynamics, gains=tuned_gains(spec, law, values), scenario=scenario, certify=True, gap=gap, budget=budget
        )
        facts: dict[str, object] = {
            f"gamma >= max(1, kappa) = {report.assumption_bound:.4g}": bool(report.assumption_holds),
            **certified_findings(report),
        }
        sampled = [
            f"P > 0 {'yes' if report.positivity.P_positive_definite else 'NO'}",
            f"Q > 0 {'yes' if report.positivity.Q_positive_definite else 'NO'}",
            *(f"({c.equation}) {'holds' if c.holds else 'fails'}" for c in report.conditions),
        ]
        facts["sampled over the workspace"] = ", ".join(sampled)
        return facts

    return check


def _cmd_tune(args: argparse.Namespace) -> int:
    from ..tune import load_tune_spec, run_tune

    check_certify_options(args.certify_gap, args.certify_budget, "--certify-gap", "--certify-budget")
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
            check=None if args.no_verify else verify_check(spec, args.certify_gap, args.certify_budget),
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
    p.add_argument(
        "--no-verify", action="store_true", help="skip rled verify --certify on the tuned gains in the report"
    )
    p.add_argument(
        "--certify-gap",
        type=float,
        default=0.01,
        metavar="G",
        help="the report's certified verification: relative gap of each enclosure (default: %(default)s)",
    )
    p.add_argument(
        "--certify-budget",
        type=int,
        default=2000,
        metavar="N",
        help="the report's certified verification: boxes per enclosure, which bounds its time; a finding whose "
        "budget runs out is reported as such, never as certified (default: %(default)s)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    handlers["tune"] = _cmd_tune
