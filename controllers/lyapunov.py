"""The Lyapunov design of (11)-(12) and the certification of (13), (19), (25) for given gains.

State of (11): x = [q~', w, q~] with x' = -A x + C (I~ - K_N^-1 B q~' - K_N^-1 B_d q~' + Phi_a alpha~).
The printed A, C and P are taken as data; Q is recomputed as 1/2 (P A + A^T P) and compared
block by block with the printed Q (the printed Q21 = -M/gamma is wrong: it is -M, so the
printed Q is not even symmetric). Every block formula below is written once and evaluates
on CasADi symbols as well as on stacks of NumPy matrices (shape (S, n, n)).

Identities are proved by the exact normal form of ``robot_models.exact_algebra``. The bounds
along the reference and the conditions (13), (19), (25) are in ``controllers.certification``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast, overload

import casadi as ca
import numpy as np

from ..robot_models.exact_algebra import exact_zero, normal_form
from .sampling import Workspace
from .shared_loop import filter_rate, sliding_variable

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# Design matrices of (11), written once for CasADi and for stacks of NumPy matrices
# ---------------------------------------------------------------------------------------------


Matrix = ca.SX | ca.DM | np.ndarray
"""A CasADi matrix, or a NumPy matrix / stack of matrices (shape (..., n, n))."""
Scalar = ca.SX | float
Vector = ca.SX | np.ndarray | Sequence[float]


def _is_casadi(x: object) -> bool:
    return isinstance(x, (ca.SX, ca.DM, ca.MX))


def _inv(M: Matrix) -> Matrix:
    return ca.inv(M) if _is_casadi(M) else np.linalg.inv(M)


def _gain_matrix(M: Matrix, v: Vector) -> Matrix:
    """diag(v) shaped like M: SX for CasADi, broadcast to M's stack for NumPy."""
    if _is_casadi(M):
        return ca.diag(v if _is_casadi(v) else ca.DM(np.asarray(v, float)))
    return np.broadcast_to(np.diag(np.asarray(v, float).reshape(-1)), np.shape(M))


def _eye(M: Matrix) -> Matrix:
    n = M.shape[-1]
    return ca.SX.eye(n) if _is_casadi(M) else np.broadcast_to(np.eye(n), np.shape(M))


def _assemble(blocks: list[list[Matrix]]) -> Matrix:
    if _is_casadi(blocks[0][0]):
        return ca.blockcat([[ca.SX(b) for b in row] for row in blocks])
    return np.block([[np.asarray(b, float) for b in row] for row in blocks])


@dataclass(frozen=True)
class BlockTable:
    """A 3 x 3 block matrix of (11)-(12): the text of each block and ``grid(M, K, gamma, kappa, I)``
    returning the blocks as a 3 x 3 list, with K = K_N Gamma (diagonal) and I the identity."""

    letter: str
    texts: tuple[tuple[str, str, str], tuple[str, str, str], tuple[str, str, str]]
    grid: Callable[[Matrix, Matrix, Scalar, Scalar, Matrix], list[list[Matrix]]]

    def text(self, block: str) -> str:
        """The text of a block named "A12" or "12"."""
        return self.texts[int(block[-2]) - 1][int(block[-1]) - 1]


def _A_grid(M: Matrix, K: Matrix, g: Scalar, k: Scalar, I: Matrix) -> list[list[Matrix]]:
    Z, MiK = 0 * M, _inv(M) @ K
    return [[Z, g**2 * MiK, k * g**2 * MiK], [-(g**2) * I, 2 * g * I, Z], [-I, Z, Z]]


def _P_grid(M: Matrix, K: Matrix, g: Scalar, k: Scalar, I: Matrix) -> list[list[Matrix]]:
    Z = 0 * M
    return [[M, -M / g, (k / g) * M], [-M / g, K, Z], [(k / g) * M, Z, k * g**2 * K]]


def _Q_grid(M: Matrix, K: Matrix, g: Scalar, k: Scalar, I: Matrix) -> list[list[Matrix]]:
    Z = 0 * M
    return [[(g - k / g) * M, -M, Z], [-M, g * K, Z], [Z, Z, k**2 * g * K]]


def _printed_Q_grid(M: Matrix, K: Matrix, g: Scalar, k: Scalar, I: Matrix) -> list[list[Matrix]]:
    grid = _Q_grid(M, K, g, k, I)
    grid[1][0] = -M / g  # as printed
    return grid


A_TABLE = BlockTable(
    "A",
    (
        ("0", "gamma^2 M^-1 K_N Gamma", "kappa gamma^2 M^-1 K_N Gamma"),
        ("-gamma^2 I", "2 gamma I", "0"),
        ("-I", "0", "0"),
    ),
    _A_grid,
)
"""A of (11), as printed."""

P_TABLE = BlockTable(
    "P",
    (
        ("M", "-M/gamma", "(kappa/gamma) M"),
        ("-M/gamma", "K_N Gamma", "0"),
        ("(kappa/gamma) M", "0", "kappa gamma^2 K_N Gamma"),
    ),
    _P_grid,
)
"""P after (11), as printed."""

PRINTED_Q_TABLE = BlockTable(
    "Q",
    (
        ("(gamma - kappa/gamma) M", "-M", "0"),
        ("-M/gamma", "gamma K_N Gamma", "0"),
        ("0", "0", "kappa^2 gamma K_N Gamma"),
    ),
    _printed_Q_grid,
)
"""Q after (11), as printed (data, not trusted)."""

Q_TABLE = BlockTable(
    "Q",
    (("(gamma - kappa/gamma) M", "-M", "0"), ("-M", "gamma K_N Gamma", "0"), ("0", "0", "kappa^2 gamma K_N Gamma")),
    _Q_grid,
)
"""Closed form of 1/2 (P A + A^T P); ``check_design`` proves it equal to the recomputation."""

BLOCK_NAMES = tuple(f"{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


def _build(table: BlockTable, M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    # a CasADi Vector is an SX (the symbols of DesignSymbols)
    K = _gain_matrix(M, cast(ca.SX, kN) * Gamma if _is_casadi(kN) else np.asarray(kN, float) * np.asarray(Gamma, float))
    return _assemble(table.grid(M, K, gamma, kappa, _eye(M)))


@overload
def matrix_A(M: ca.SX, kN: ca.SX, Gamma: ca.SX, gamma: ca.SX, kappa: ca.SX) -> ca.SX: ...
@overload
def matrix_A(M: np.ndarray, kN: Vector, Gamma: Vector, gamma: float, kappa: float) -> np.ndarray: ...
def matrix_A(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """A of (11) for M = D + J, diag K_N = kN, diag Gamma, gamma, kappa (CasADi or NumPy stack)."""
    return _build(A_TABLE, M, kN, Gamma, gamma, kappa)


def matrix_C(M: Matrix, kN: Vector) -> Matrix:
    """C of (11): [M^-1 K_N; 0; 0]."""
    top = _inv(M) @ _gain_matrix(M, kN)
    zero = 0 * M
    if _is_casadi(M):
        return ca.vertcat(ca.SX(top), ca.SX(zero), ca.SX(zero))
    return np.concatenate([top, zero, zero], axis=-2)


@overload
def matrix_P(M: ca.SX, kN: ca.SX, Gamma: ca.SX, gamma: ca.SX, kappa: ca.SX) -> ca.SX: ...
@overload
def matrix_P(M: np.ndarray, kN: Vector, Gamma: Vector, gamma: float, kappa: float) -> np.ndarray: ...
def matrix_P(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """P after (11) (as printed)."""
    return _build(P_TABLE, M, kN, Gamma, gamma, kappa)


@overload
def matrix_Q(M: ca.SX, kN: ca.SX, Gamma: ca.SX, gamma: ca.SX, kappa: ca.SX) -> ca.SX: ...
@overload
def matrix_Q(M: np.ndarray, kN: Vector, Gamma: Vector, gamma: float, kappa: float) -> np.ndarray: ...
def matrix_Q(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """Q = 1/2 (P A + A^T P) in closed form (printed Q with Q21 = -M instead of -M/gamma)."""
    return _build(Q_TABLE, M, kN, Gamma, gamma, kappa)


@overload
def matrix_Q_printed(M: ca.SX, kN: ca.SX, Gamma: ca.SX, gamma: ca.SX, kappa: ca.SX) -> ca.SX: ...
@overload
def matrix_Q_printed(M: np.ndarray, kN: Vector, Gamma: Vector, gamma: float, kappa: float) -> np.ndarray: ...
def matrix_Q_printed(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """Q after (11) exactly as printed (not symmetric)."""
    return _build(PRINTED_Q_TABLE, M, kN, Gamma, gamma, kappa)


@overload
def recompute_Q(A: ca.SX, P: ca.SX) -> ca.SX: ...
@overload
def recompute_Q(A: np.ndarray, P: np.ndarray) -> np.ndarray: ...
def recompute_Q(A: Matrix, P: Matrix) -> Matrix:
    """1/2 (P A + A^T P) of (11)-(12)."""
    At = A.T if _is_casadi(A) else np.swapaxes(A, -1, -2)
    return 0.5 * (P @ A + At @ P)


@dataclass(frozen=True, eq=False)
class DesignSymbols:
    """Symbols of the design: symmetric M = D + J (n x n), diag K_N, diag Gamma, gamma, kappa."""

    n: int
    M: ca.SX
    kN: ca.SX
    Gamma: ca.SX
    gamma: ca.SX
    kappa: ca.SX

    @classmethod
    def create(cls, n: int) -> DesignSymbols:
        """Fresh symbols for n joints (M_ij = M_ji share one symbol)."""
        if n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        M = ca.SX(n, n)
        for i in range(n):
            for j in range(i, n):
                s = ca.SX.sym(f"M{i + 1}{j + 1}")
                M[i, j] = s
                M[j, i] = s
        return cls(n, M, ca.SX.sym("kN", n), ca.SX.sym("Gamma", n), ca.SX.sym("gamma"), ca.SX.sym("kappa"))

    def args(self) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
        """(M, kN, Gamma, gamma, kappa) for the matrix builders."""
        return self.M, self.kN, self.Gamma, self.gamma, self.kappa


def _block(X: ca.SX, n: int, name: str) -> ca.SX:
    r, c = int(name[-2]) - 1, int(name[-1]) - 1
    return X[r * n : (r + 1) * n, c * n : (c + 1) * n]


@dataclass(frozen=True)
class BlockDifference:
    """A block where the printed Q differs from 1/2 (P A + A^T P)."""

    block: str
    printed: str
    recomputed: str
    printed_scalar: str  # exact normal form for n = 1 (M11 = M, kN, Gamma scalars)
    recomputed_scalar: str


@dataclass(frozen=True)
class DesignCheck:
    """Symbolic facts about (11)-(12), proved by ``exact_zero`` for n = ``n``.

    ``printed_Q_differences``: blocks of the printed Q that differ from 1/2 (P A + A^T P);
    ``closed_form_Q_exact``: ``matrix_Q`` equals the recomputation in every block;
    ``printed_A_consistent`` / ``printed_C_consistent``: -d(x')/dx and d(x')/dr of (7), (10)
    equal the printed A and C; ``PC_identity``: x^T P C = z^T K_N with z of (9);
    ``PC_identity_without_KN``: x^T P C = z^T (what (30), (32), (35) write) holds.
    """

    n: int
    printed_Q_differences: tuple[BlockDifference, ...]
    printed_Q_symmetric: bool
    closed_form_Q_exact: bool
    printed_A_consistent: bool
    printed_C_consistent: bool
    PC_identity: bool
    PC_identity_without_KN: bool

    @property
    def differing_blocks(self) -> tuple[str, ...]:
        """Names of the printed-Q blocks that are wrong."""
        return tuple(d.block for d in self.printed_Q_differences)


def _scalar_form(name: str, recomputed: bool) -> str:
    s = DesignSymbols.create(1)
    if recomputed:
        Q = recompute_Q(matrix_A(*s.args()), matrix_P(*s.args()))
    else:
        Q = matrix_Q_printed(*s.args())
    return normal_form(_block(Q, 1, name))


@overload
def error_state(dq_err: ca.SX, w: ca.SX, q_err: ca.SX) -> ca.SX: ...
@overload
def error_state(dq_err: np.ndarray, w: np.ndarray, q_err: np.ndarray) -> np.ndarray: ...
def error_state(dq_err: Matrix, w: Matrix, q_err: Matrix) -> Matrix:
    """The state x = [q~', w, q~] of (11) (CasADi columns or NumPy vectors)."""
    if _is_casadi(dq_err):
        return ca.vertcat(dq_err, w, q_err)
    return np.concatenate([np.asarray(dq_err, float), np.asarray(w, float), np.asarray(q_err, float)])


def error_dynamics_rhs(s: DesignSymbols, x: ca.SX, r: ca.SX) -> ca.SX:
    """x' of (10) with (7) for x = [q~', w, q~] and r the bracket of (11) (I~ - K_N^-1 B q~' ...)."""
    n = s.n
    dq, w, e = x[0:n], x[n : 2 * n], x[2 * n : 3 * n]
    KN, Gamma = ca.diag(s.kN), ca.diag(s.Gamma)
    g, k = s.gamma, s.kappa
    ddq = ca.solve(s.M, KN @ (-(g**2) * Gamma @ w - k * g**2 * Gamma @ e + r))  # (10)
    dw = filter_rate(w, dq, g)  # (7)
    return ca.vertcat(ddq, dw, dq)


def check_design(n: int = 2) -> DesignCheck:
    """Recompute Q = 1/2 (P A + A^T P) symbolically and check the identities the proofs use."""
    s = DesignSymbols.create(n)
    A, C, P = matrix_A(*s.args()), matrix_C(s.M, s.kN), matrix_P(*s.args())
    Q_re = recompute_Q(A, P)
    Q_pr = matrix_Q_printed(*s.args())
    Q_cf = matrix_Q(*s.args())
    differences = []
    for name in BLOCK_NAMES:
        b = f"Q{name}"
        if not exact_zero(_block(Q_re, n, b) - _block(Q_pr, n, b)).zero:
            differences.append(
                BlockDifference(
                    block=b,
                    printed=PRINTED_Q_TABLE.text(b),
                    recomputed=Q_TABLE.text(b),
                    printed_scalar=_scalar_form(b, recomputed=False),
                    recomputed_scalar=_scalar_form(b, recomputed=True),
                )
            )
    closed_form = exact_zero(Q_re - Q_cf).zero
    symmetric = exact_zero(Q_pr - Q_pr.T).zero
    x, r = ca.SX.sym("x", 3 * n), ca.SX.sym("r", n)
    rhs = error_dynamics_rhs(s, x, r)
    A_derived = -ca.jacobian(rhs, x)
    C_derived = ca.jacobian(rhs, r)
    dq, w, e = x[0:n], x[n : 2 * n], x[2 * n :]
    z = sliding_variable(dq, w, e, s.gamma, s.kappa)  # (9)
    xPC = x.T @ P @ C
    result = DesignCheck(
        n=n,
        printed_Q_differences=tuple(differences),
        printed_Q_symmetric=symmetric,
        closed_form_Q_exact=closed_form,
        printed_A_consistent=exact_zero(A_derived - A).zero,
        printed_C_consistent=exact_zero(C_derived - C).zero,
        PC_identity=exact_zero(xPC - z.T @ ca.diag(s.kN)).zero,
        PC_identity_without_KN=exact_zero(xPC - z.T).zero,
    )
    log.info("design check n=%d: printed Q differs in %s", n, result.differing_blocks)
    return result


# ---------------------------------------------------------------------------------------------
# Positivity of P, Q over a sampled workspace
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Positivity:
    """(12) over the workspace: lambda_p = inf lambda_min(P), lambda_q = inf lambda_min(Q) / gamma."""

    gamma: float
    kappa: float
    lambda_p: float
    lambda_q: float
    q_at_lambda_p: np.ndarray
    q_at_lambda_q: np.ndarray
    lambda_q_printed: float  # the same for the symmetric part of the printed Q
    P_positive_definite: bool
    Q_positive_definite: bool


def _min_eig(X: np.ndarray) -> np.ndarray:
    return np.linalg.eigvalsh(0.5 * (X + np.swapaxes(X, -1, -2)))[..., 0]


def positivity(
    workspace: Workspace, M: np.ndarray, kN: np.ndarray, Gamma: np.ndarray, gamma: float, kappa: float
) -> Positivity:
    """lambda_p, lambda_q of (12) with P and the recomputed Q over the sampled M (S x n x n)."""
    lp = _min_eig(matrix_P(M, kN, Gamma, gamma, kappa))
    lq = _min_eig(matrix_Q(M, kN, Gamma, gamma, kappa))
    lq_printed = _min_eig(matrix_Q_printed(M, kN, Gamma, gamma, kappa))
    ip, iq = int(np.argmin(lp)), int(np.argmin(lq))
    return Positivity(
        gamma=float(gamma),
        kappa=float(kappa),
        lambda_p=float(lp[ip]),
        lambda_q=float(lq[iq] / gamma),
        q_at_lambda_p=workspace.q[ip].copy(),
        q_at_lambda_q=workspace.q[iq].copy(),
        lambda_q_printed=float(lq_printed.min() / gamma),
        P_positive_definite=bool(lp[ip] > 0),
        Q_positive_definite=bool(lq[iq] > 0),
    )


@dataclass(frozen=True)
class GammaMin:
    """Smallest gamma (kappa, Gamma fixed) with P and Q positive definite at every sample.

    ``binding`` names the matrix that is indefinite at ``below`` (just under ``gamma_min``);
    ``gamma_min_P`` and ``gamma_min_Q`` are the thresholds of each matrix alone. A threshold is
    None when no gamma up to ``gamma_max`` works.
    """

    gamma_min: float | None
    below: float | None
    binding: str | None
    gamma_min_P: float | None
    gamma_min_Q: float | None
    kappa: float
    gamma_max: float


def _definite(M: np.ndarray, kN: np.ndarray, Gamma: np.ndarray, gamma: float, kappa: float) -> tuple[bool, bool]:
    p = bool(_min_eig(matrix_P(M, kN, Gamma, gamma, kappa)).min() > 0)
    q = bool(_min_eig(matrix_Q(M, kN, Gamma, gamma, kappa)).min() > 0)
    return p, q


def _threshold(ok: Callable[[float], bool], rtol: float, gamma_max: float) -> tuple[float | None, float | None]:
    """(smallest gamma with ok, a gamma just below it without), by doubling then bisection."""
    hi = 1.0
    while not ok(hi):
        hi *= 2.0
        if hi > gamma_max:
            return None, None
    lo = hi / 2.0
    while ok(lo):
        lo /= 2.0
        if lo < 1e-12:
            return 0.0, None
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi, lo


def minimal_gamma(
    M: np.ndarray, kN: np.ndarray, Gamma: np.ndarray, kappa: float, rtol: float = 1e-10, gamma_max: float = 1e8
) -> GammaMin:
    """Bisection on gamma for positive definiteness of P and Q over the sampled M (S x n x n).

    Both conditions are monotone in gamma for this P and Q (Schur complements:
    P > 0 iff K_N Gamma > M (1/gamma^2 + kappa/gamma^4), Q > 0 iff gamma^2 > kappa and
    (gamma^2 - kappa) K_N Gamma > M), so bisection between an indefinite and a definite
    gamma finds the threshold.
    """
    g_both, below = _threshold(lambda g: all(_definite(M, kN, Gamma, g, kappa)), rtol, gamma_max)
    g_P, _ = _threshold(lambda g: _definite(M, kN, Gamma, g, kappa)[0], rtol, gamma_max)
    g_Q, _ = _threshold(lambda g: _definite(M, kN, Gamma, g, kappa)[1], rtol, gamma_max)
    binding = None
    if below is not None:
        p, q = _definite(M, kN, Gamma, below, kappa)
        binding = "P and Q" if not (p or q) else ("P" if not p else "Q")
    return GammaMin(g_both, below, binding, g_P, g_Q, float(kappa), gamma_max)
