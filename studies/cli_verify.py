"""The ``rled verify`` subcommand: symbolic checks of (11)-(12) and certification of a gain set."""

from __future__ import annotations

import argparse
import json
import math
from typing import Callable

import numpy as np

from .cli import add_robot_options, echo, load_cli_robot

Command = Callable[[argparse.Namespace], int]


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
        help="JSON or TOML file with Gains fields (kappa, gamma, Gamma, sigma, eta, delta_hat0, epsilon, "
        "alpha_hat0); missing keys keep the robot's default gains",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--samples", type=int, default=721, metavar="N", help="workspace samples (default: %(default)s)")
    p.add_argument("--horizon", type=float, default=10.0, metavar="T", help="reference horizon in s (default: %(default)s)")
    from .bounds import DEFAULT_MAX_VERIFY_SAMPLES

    p.add_argument("--max-samples", type=int, default=DEFAULT_MAX_VERIFY_SAMPLES, metavar="N",
                   help=f"refuse more --samples (default {DEFAULT_MAX_VERIFY_SAMPLES:,})")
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
    import robot_models

    from .scenario import default_scenario
    from .verify import load_gains, verify

    from .bounds import check_count

    check_count("--samples", args.samples, args.max_samples, "--max-samples")
    robot = load_cli_robot(args)  # the robot, resolved once
    scenario = default_scenario(robot, horizon=args.horizon)
    gains = load_gains(args.gains, base=scenario.gains) if args.gains else scenario.gains
    report = verify(robot_models.derive(robot), gains=gains, samples=args.samples, scenario=scenario)
    data = report.to_json_dict()
    if args.json:
        echo(json.dumps(data, indent=2))
        return 0
    rows: list[tuple[str, object]] = [
        ("robot", f"{report.robot_name} (n={report.n})"),
        ("gains", f"kappa={report.gains.kappa:g}, gamma={report.gains.gamma:.6g} (gamma^2={report.gains.gamma ** 2:.6g})"),
        ("scenario", f"{report.scenario.reference} reference, q0 = {np.round(np.rad2deg(report.scenario.q0), 2).tolist()} deg"),
        ("workspace", report.workspace),
        ("D_dot - 2B skew (exact)", f"{report.skew_exact.zero} [{report.skew_exact.status}]"),
        ("max |N + N^T| (sampled)", data["skew_symmetry_max_residual"]),
        ("max |x^T N x|/|x|^2", data["skew_symmetry_max_quadratic_form"]),
        ("printed Q blocks that differ", ", ".join(data["printed_Q_differences"]) or "none"),
        *[(f"  {d.block}", f"printed {d.printed}, 1/2(PA+A^T P) = {d.recomputed}") for d in report.design.printed_Q_differences],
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
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        echo(f"{key:<{width}}  {_fmt(value)}")
    for note in report.notes:
        echo(f"note: {note}")
    return 0
