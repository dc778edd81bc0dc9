"""``rled sweep``: robustness studies over parameter sets on dask.distributed."""

from __future__ import annotations

import argparse
import sys

from .common import add_cluster_options, echo


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep import load_spec, run_sweep

    spec = load_spec(args.spec).replace(samples=args.samples, horizon=args.horizon)
    try:
        outcome = run_sweep(
            spec,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            progress=False if args.no_progress else None,
            max_samples=args.max_samples,
            scheduler_timeout=args.scheduler_timeout,
        )
    except KeyboardInterrupt:
        sys.stderr.write(
            f"rled sweep: interrupted; finished batches are kept in {args.out}, "
            "rerun with --resume to complete the sweep\n"
        )
        return 130
    echo(
        f"{outcome.samples} samples x {len(spec.laws)} laws: evaluated {outcome.batches_run} of "
        f"{outcome.batches_total} batches in {outcome.evaluate_s:.1f} s (cluster start-up {outcome.cluster_start_s:.1f} s)"
    )
    echo(f"wrote {len(outcome.files)} files to {outcome.out_dir} (results.parquet, summary.json, report.md, figures/)")
    return 0


def register(sub: argparse._SubParsersAction, handlers: dict) -> None:
    """Add the sweep subcommand."""
    from ..sweep import PRESETS
    from ..sweep.plan import DEFAULT_MAX_SAMPLES

    p = sub.add_parser(
        "sweep",
        help="robustness sweep over parameter sets (TOML spec or preset)",
        description=f"SPEC is a TOML file or a preset: {', '.join(PRESETS)}",
    )
    p.add_argument("spec", metavar="SPEC", help="sweep spec (.toml) or preset name")
    p.add_argument("--out", required=True, help="output directory (created; must not exist unless --resume)")
    p.add_argument(
        "--samples", type=int, default=None, help="number of Monte Carlo samples (a grid: its first N points)"
    )
    p.add_argument("--horizon", type=float, default=None, help="simulated time per sample [s]")
    add_cluster_options(p)
    p.add_argument(
        "--max-samples",
        type=int,
        default=DEFAULT_MAX_SAMPLES,
        metavar="N",
        help=f"refuse a plan of more samples (default {DEFAULT_MAX_SAMPLES:,})",
    )
    p.add_argument("--resume", action="store_true", help="complete an interrupted sweep in --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    handlers["sweep"] = _cmd_sweep
