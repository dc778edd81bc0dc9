"""The ``rled verify`` subcommand: symbolic checks of (11)-(12) and certification of a gain set."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ...codegen.compiler import write_atomic
from ...controllers.parameter_schema import Group, names
from ...controllers.reference import DEFAULT_HORIZON
from ...controllers.sampling import WORKSPACE_SAMPLES
from ..jobs.bounds import DEFAULT_MAX_VERIFY_SAMPLES, check_count
from .common import add_robot_options, check_certify_options, echo, load_cli_robot

if TYPE_CHECKING:
    from ...controllers.branch_bound import Decision, Extremum
    from ...controllers.gains import Gains
    from ...robot_models import RLEDRobot
    from ..jobs.verify import VerificationReport
    from ..scenario.model import Scenario

Command = Callable[[argparse.Namespace], int]

# table line -> (enclosure key in the certificate, how the sampled value relates)
_CERTIFIED_LINES = {
    "lambda_p": "lambda_p",
    "lambda_q": "lambda_q",
    "sup ||B_d||": "sup_norm_B_d",
    "sup ||qd'||": "sup_norm_dqd",
    "vartheta": "vartheta",
}


def _enc(e: Extremum) -> str:
    lo, hi = e.lower, e.upper
    word = "certified" if e.certified else f"NOT certified: {e.status}"
    return f"[{_fmt(lo)}, {_fmt(hi)}] {word} ({e.boxes} boxes)"


def _decision(d: Decision, names: tuple[str, ...] = ()) -> str:
    holds = d.holds
    if holds is True:
        return f"yes, certified ({d.boxes} boxes)"
    if holds is False and d.box is not None and d.point is not None:
        box, point = d.box, d.point
        names = names or tuple(f"x{k + 1}" for k in range(len(point)))
        at = ", ".join(f"{n} = {v:.9g}" for n, v in zip(names, point))
        inside = ", ".join(f"{n} in [{a:.9g}, {b:.9g}]" for n, (a, b) in zip(names, box.as_lists()))
        return f"NO, certified: fails at {at} (box {inside}; other joints do not enter M)"
    return f"undecided after {d.boxes} boxes (lower bound {_fmt(d.lower)})"


def _with_enclosures(rows: list[tuple[str, object]], report: VerificationReport) -> list[tuple[str, object]]:
    cert = report.certificate
    if cert is None:
        return rows
    pos, bounds = cert.positivity, cert.bounds
    out: list[tuple[str, object]] = []
    for key, value in rows:
        shown = _fmt(value)
        if key in _CERTIFIED_LINES:
            name = _CERTIFIED_LINES[key]
            e = getattr(pos, name) if name.startswith("lambda") else getattr(bounds, name)
            out.append((key, f"{shown} sampled; {_enc(e)}"))
        elif key == "P positive definite":
            out.append((key, f"{shown} sampled; {_decision(pos.P_definite, pos.domain.names)}"))
        elif key == "Q positive definite":
            out.append((key, f"{shown} sampled; {_decision(pos.Q_definite, pos.domain.names)}"))
        elif key == "gamma_min":
            lo, hi = pos.gamma_min
            word = (
                "certified"
                if pos.generalised.lambda_max.certified
                else "NOT certified (sup lambda_max(S) short of the gap)"
            )
            out.append((key, f"{shown} sampled; [{_fmt(lo)}, {_fmt(hi)}] {word} (sqrt(kappa + sup lambda_max(S)))"))
        elif key == "rho, varrho":
            out.append((key, f"{shown} sampled"))
            out.append(("  rho", _enc(bounds.rho)))
            out.append(("  varrho", _enc(bounds.varrho)))
        elif key.startswith("(") and "gamma lambda_q" in key:
            eq = key[1:3]
            lv = cert.level(eq)
            out.append((key, f"{shown} sampled"))
            word = "certified" if lv.certified else "sound, gaps wider than asked"
            out.append(
                (
                    f"  ({eq}) certified",
                    f"gamma lambda_q >= {_fmt(lv.lhs_lower)}, rhs <= {_fmt(lv.rhs_upper)}; margin {_fmt(lv.margin)}, "
                    f"admissible level {_fmt(lv.level)}, scenario {_fmt(lv.value)}: inside {_fmt(lv.inside)} ({word})",
                )
            )
        else:
            out.append((key, value))
    M, S = pos.M_range, pos.generalised
    out.append(("eig M over the joint box", f"[{_enc(M.lambda_min)}] .. [{_enc(M.lambda_max)}]"))
    out.append(("eig (M, K_N Gamma)", f"[{_enc(S.lambda_min)}] .. [{_enc(S.lambda_max)}]"))
    out.append(
        (
            "certificate",
            f"{'all enclosures certified' if cert.certified else 'NOT all enclosures reached the gap'}, "
            f"gap {cert.gap:g}, {cert.boxes} boxes, {cert.seconds:.1f} s",
        )
    )
    return out


def register(subparsers: argparse._SubParsersAction, handlers: dict[str, Command]) -> None:
    """Add ``verify`` to the ``rled`` parser."""
    p = subparsers.add_parser(
        "verify",
        help="check the Lyapunov design (11)-(12) and the conditions (13), (19), (25) for a gain set",
        description=(
            "Recompute Q = 1/2 (PA + A^T P) and compare it with the printed Q, check the skew symmetry "
            "of D_dot - 2B, the positivity of P and Q over the workspace, the smallest admissible gamma, "
            "and evaluate the assumption gamma >= max{1, kappa} and the conditions (13), (19), (25) at t = 0."
        ),
    )
    add_robot_options(p, default="two_link_benchmark")
    p.add_argument(
        "--gains",
        metavar="FILE",
        help=f"JSON or TOML file with Gains fields ({', '.join(names(Group.GAIN))}); "
        "missing keys keep the robot's default gains",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--samples", type=int, default=WORKSPACE_SAMPLES, metavar="N", help="workspace samples (default: %(default)s)"
    )
    p.add_argument(
        "--horizon",
        type=float,
        default=DEFAULT_HORIZON,
        metavar="T",
        help="reference horizon in s (default: %(default)s)",
    )
    p.add_argument(
        "--max-samples",
        type=int,
        default=DEFAULT_MAX_VERIFY_SAMPLES,
        metavar="N",
        help=f"refuse more --samples (default {DEFAULT_MAX_VERIFY_SAMPLES:,})",
    )
    p.add_argument(
        "--certify",
        action="store_true",
        help="prove the bounds over the whole joint box and [0, T] by interval branch-and-bound; each line gains "
        "its enclosure and the word certified or sampled",
    )
    p.add_argument(
        "--gap", type=float, default=0.01, metavar="G", help="relative gap of each enclosure (default: %(default)s)"
    )
    p.add_argument(
        "--budget",
        type=int,
        default=2000,
        metavar="N",
        help="boxes per enclosure (default: %(default)s; the batched suprema along the reference get 50 times as many, "
        "the eigenvalue ranges of M and of (M, K_N Gamma) 100 times)",
    )
    p.add_argument(
        "--design",
        action="store_true",
        help="search kappa, gamma, Gamma, sigma (gamma >= max{1, kappa}) for the largest certified admissible region "
        "of (13), (19), (25) relative to the scenario's V(0), and certify the gains found",
    )
    p.add_argument("--write-gains", metavar="FILE", help="with --design: write the gains found as a JSON gains file")
    p.add_argument(
        "--design-iterations",
        type=int,
        default=60,
        metavar="N",
        help="differential-evolution generations (default: %(default)s)",
    )
    handlers["verify"] = run


def _fmt(x: object) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, float):
        return "inf" if math.isinf(x) else f"{x:.6g}"
    return str(x)


def run(args: argparse.Namespace) -> int:
    """Handler of ``rled verify``."""
    from ... import robot_models
    from ..jobs.verify import load_gains, verify
    from ..scenario.model import default_scenario

    check_count("--samples", args.samples, args.max_samples, "--max-samples")
    check_certify_options(args.gap, args.budget)
    robot = load_cli_robot(args)  # the robot, resolved once
    scenario = default_scenario(robot, horizon=args.horizon)
    gains = load_gains(args.gains, base=scenario.gains) if args.gains else scenario.gains
    if args.design:
        return _run_design(args, robot, scenario, gains)
    bar = None
    if args.certify and not args.json:
        from tqdm import tqdm

        bar = tqdm(desc="certify: boxes", unit="box", leave=False, file=sys.stderr, mininterval=1.0)
    try:
        report = verify(
            robot_models.derive(robot),
            gains=gains,
            samples=args.samples,
            scenario=scenario,
            certify=args.certify,
            gap=args.gap,
            budget=args.budget,
            box_progress=None if bar is None else bar.update,
        )
    finally:
        if bar is not None:
            bar.close()
    data = report.to_json_dict()
    if args.json:
        echo(json.dumps(data, indent=2))
        return 0
    rows: list[tuple[str, object]] = [
        ("robot", f"{report.robot_name} (n={report.n})"),
        (
            "gains",
            f"kappa={report.gains.kappa:g}, gamma={report.gains.gamma:.6g} (gamma^2={report.gains.gamma**2:.6g})",
        ),
        (
            "scenario",
            f"{report.scenario.reference} reference, q0 = {np.round(np.rad2deg(report.scenario.q0), 2).tolist()} deg",
        ),
        ("workspace", report.workspace),
        ("D_dot - 2B skew (exact)", f"{report.skew_exact.zero} [{report.skew_exact.status}]"),
        ("max |N + N^T| (sampled)", data["skew_symmetry_max_residual"]),
        ("max |x^T N x|/|x|^2", data["skew_symmetry_max_quadratic_form"]),
        ("printed Q blocks that differ", ", ".join(data["printed_Q_differences"]) or "none"),
        *[
            (f"  {d.block}", f"printed {d.printed}, 1/2(PA+A^T P) = {d.recomputed}")
            for d in report.design.printed_Q_differences
        ],
        ("printed A consistent with (7), (10)", report.design.printed_A_consistent),
        ("x^T P C = z^T K_N", report.design.PC_identity),
        ("x^T P C = z^T (as the proofs use)", report.design.PC_identity_without_KN),
        ("P positive definite", report.positivity.P_positive_definite),
        ("Q positive definite", report.positivity.Q_positive_definite),
        ("lambda_p", data["lambda_p"]),
        ("lambda_q", data["lambda_q"]),
        ("gamma_min", data["gamma_min"]),
        ("  P alone, Q alone", f"{_fmt(data['gamma_min_P'])}, {_fmt(data['gamma_min_Q'])}"),
        ("binding", data["binding"]),
        (f"gamma >= max{{1, kappa}} = {report.assumption_bound:g}", report.assumption_holds),
        ("sup ||B_d||", data["sup_norm_B_d"]),
        ("sup ||qd'||", data["sup_norm_dqd"]),
        ("vartheta", data["vartheta"]),
        ("rho, varrho", f"{_fmt(data['rho'])}, {_fmt(data['varrho'])}"),
        ("L_a(0), V(0)", f"{_fmt(data['L_a0'])}, {_fmt(data['V0'])}"),
        ("mu, mu_1", f"{_fmt(data['mu'])}, {_fmt(data['mu1'])}"),
    ]
    for c in report.conditions:
        rows.append((f"({c.equation}) gamma lambda_q > rhs", f"{_fmt(c.lhs)} > {_fmt(c.rhs)}: {_fmt(c.holds)}"))
    if report.certificate is not None:
        rows = _with_enclosures(rows, report)
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        echo(f"{key:<{width}}  {_fmt(value)}")
    for note in report.notes:
        echo(f"note: {note}")
    return 0


def _run_design(args: argparse.Namespace, robot: RLEDRobot, scenario: Scenario, gains: Gains) -> int:
    """``rled verify --design``: search, certify, print, write the gains file when asked."""
    from pathlib import Path

    from ... import robot_models
    from ..jobs.verify import design_gains

    if args.design_iterations < 1:
        raise ValueError(f"--design-iterations must be a positive integer, got {args.design_iterations}")
    result = design_gains(
        robot_models.derive(robot),
        scenario,
        base=gains,
        gap=args.gap,
        budget=args.budget,
        maxiter=args.design_iterations,
    )
    if args.write_gains:
        path = Path(args.write_gains)
        values = result.gains.as_dict()
        keep = {k: values[k] for k in names(Group.GAIN) if values[k] is not None}
        write_atomic(path, json.dumps(keep, indent=2) + "\n")
    if args.json:
        echo(json.dumps(_plain_json(result.as_dict()), indent=2))
        return 0
    g = result.gains
    cert = result.certificate
    echo(
        f"design: kappa={g.kappa:.6g}, gamma={g.gamma:.6g} (gamma^2={g.gamma**2:.6g}), Gamma={np.round(g.Gamma, 6).tolist()}, sigma={g.sigma:.6g}"
    )
    echo(f"  search: {result.evaluations} surrogate evaluations, worst log(level/V(0)) = {result.surrogate_score:.4g}")
    p = cert.positivity
    echo(
        f"  P > 0: {p.P_definite.status}, Q > 0: {p.Q_definite.status}; lambda_p in [{p.lambda_p.lower:.6g}, {p.lambda_p.upper:.6g}], "
        f"lambda_q in [{p.lambda_q.lower:.6g}, {p.lambda_q.upper:.6g}]"
    )
    for lv in cert.levels:
        echo(
            f"  ({lv.equation}) margin {_fmt(lv.margin)}, admissible V(0) < {_fmt(lv.level)}; scenario {_fmt(lv.value)}: "
            f"inside {_fmt(lv.inside)} ({'certified' if lv.certified else 'sound, gaps wider than asked'})"
        )
    echo(f"  region non-empty for all three: {_fmt(result.found)} ({result.verdict})")
    if not result.found:
        e = result.empty
        echo(
            f"  necessary condition over the gain box: gamma lambda_q <= {e.lhs_upper:.6g} against "
            f"3 sup||B_d|| + 2 vartheta sup||qd'|| >= {e.rhs_lower:.6g}: "
            + ("no gains in the box can satisfy (13), (19), (25) (proved)" if e.proved else "does not exclude the box")
        )
    if args.write_gains:
        echo(f"  gains written to {args.write_gains}")
    return 0


def _plain_json(value: object) -> object:
    if isinstance(value, dict):
        return {k: _plain_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain_json(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value
