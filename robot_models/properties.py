"""Structural properties of the dynamics: skew-symmetry of D_dot - 2B, positivity of M = D + J."""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dynamics import Dynamics
from .exact_algebra import ZeroCheck, exact_zero


@dataclass(frozen=True)
class SkewSymmetryReport:
    """Largest residuals of the skew-symmetry of N = D_dot - 2B and the smallest eigenvalue of M."""

    samples: int
    max_symmetric_part: float  # max |N + N^T| entry
    max_quadratic_form: float  # max |x^T N x| / |x|^2
    relative_residual: float  # max_symmetric_part / max |N|
    min_eigenvalue_M: float
    positive_definite: bool

    @property
    def skew_symmetric(self) -> bool:
        """True when the symmetric part vanishes to round-off."""
        return self.relative_residual < 1e-10


def check_skew_symmetry(
    dynamics: Dynamics,
    samples: int = 200,
    seed: int = 0,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    velocity_scale: float = 3.0,
) -> SkewSymmetryReport:
    """Sample random states: D_dot - 2B must be skew-symmetric and M positive definite.

    D_dot is the exact directional derivative of D along q' (``dynamics.D_dot``).
    """
    if samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    n = dynamics.n
    lower = -np.pi * np.ones(n) if lower is None else np.asarray(lower, dtype=float)
    upper = np.pi * np.ones(n) if upper is None else np.asarray(upper, dtype=float)
    rng = np.random.default_rng(seed)
    sym_max = quad_max = scale = 0.0
    eig_min = np.inf
    for _ in range(samples):
        q = rng.uniform(lower, upper)
        dq = rng.uniform(-velocity_scale, velocity_scale, n)
        N = np.array(dynamics.D_dot(q, dq)) - 2.0 * np.array(dynamics.B(q, dq))
        sym_max = max(sym_max, float(np.abs(N + N.T).max()))
        x = rng.standard_normal(n)
        quad_max = max(quad_max, abs(float(x @ N @ x)) / float(x @ x))
        scale = max(scale, float(np.abs(N).max()))
        eig_min = min(eig_min, float(np.linalg.eigvalsh(np.array(dynamics.M(q))).min()))
    return SkewSymmetryReport(
        samples=samples,
        max_symmetric_part=sym_max,
        max_quadratic_form=quad_max,
        relative_residual=sym_max / max(scale, np.finfo(float).tiny),
        min_eigenvalue_M=eig_min,
        positive_definite=bool(eig_min > 0.0),
    )


def skew_symmetry_exact(dynamics: Dynamics, max_terms: int = 200_000, time_limit: float = 15.0) -> ZeroCheck:
    """Exact normal form of N + N^T with N = D_dot - 2B on SX symbols (zero: proved skew).

    The two-link benchmark takes milliseconds, a 6-joint arm about a second; past
    ``time_limit`` seconds (a 7-joint arm needs minutes) the status says it gave up.
    """
    n = dynamics.n
    q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
    N = dynamics.D_dot(q, v) - 2 * dynamics.B(q, v)
    S = N + N.T
    simplified = ca.simplify(S)
    if all(simplified[i].is_zero() for i in range(simplified.numel())):
        return ZeroCheck(True, S.numel(), (), 0.0, 0, status="casadi simplify")
    try:
        return exact_zero(S, max_terms=max_terms, time_limit=time_limit)
    except NotImplementedError as exc:
        return ZeroCheck(False, S.numel(), (), math.nan, 0, status=f"gave up: {exc}")
