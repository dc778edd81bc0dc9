"""The Lyapunov design of (11)-(12) and the certification of (13), (19), (25) for given gains.

State of (11): x = [q~', w, q~] with x' = -A x + C (I~ - K_N^-1 B q~' - K_N^-1 B_d q~' + Phi_a alpha~).
The printed A, C and P are taken as data; Q is recomputed as 1/2 (P A + A^T P) and compared
block by block with the printed Q (the printed Q21 = -M/gamma is wrong: it is -M, so the
printed Q is not even symmetric). Every block formula below is written once and evaluates
on CasADi symbols as well as on stacks of NumPy matrices (shape (S, n, n)).

Identities are proved by an exact normal form (``exact_zero``): every entry of a CasADi SX
expression is expanded into a rational function with exact rational coefficients, sin(.) and
cos(.) of one argument treated as atoms related by sin^2 + cos^2 = 1. CasADi's own
``simplify`` cannot cancel M M^-1 for n >= 2 nor N + N^T of the benchmark.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from fractions import Fraction
from typing import Callable, Iterator, Sequence, Union

import casadi as ca
import numpy as np

from robot_models import Dynamics

from .gains import Gains
from .reference import Reference

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# Exact normal form of SX expressions
# ---------------------------------------------------------------------------------------------

_Mono = tuple[tuple[int, int], ...]  # sorted (atom index, power)
_Poly = dict[_Mono, Fraction]
_ONE: _Poly = {(): Fraction(1)}


class ExpressionTooLarge(RuntimeError):
    """The exact expansion exceeded its term budget."""


def _mono_mul(a: _Mono, b: _Mono) -> _Mono:
    if not a:
        return b
    if not b:
        return a
    out: list[tuple[int, int]] = []
    i = j = 0
    while i < len(a) and j < len(b):
        if a[i][0] == b[j][0]:
            out.append((a[i][0], a[i][1] + b[j][1]))
            i += 1
            j += 1
        elif a[i][0] < b[j][0]:
            out.append(a[i])
            i += 1
        else:
            out.append(b[j])
            j += 1
    out.extend(a[i:])
    out.extend(b[j:])
    return tuple(out)


def _padd(a: _Poly, b: _Poly, sign: int = 1) -> _Poly:
    out = dict(a)
    for m, c in b.items():
        v = out.get(m, 0) + sign * c
        if v:
            out[m] = v
        else:
            out.pop(m, None)
    return out


def _pscale(a: _Poly, c: Fraction) -> _Poly:
    return {m: c * x for m, x in a.items()} if c else {}


def _pconst(a: _Poly) -> Fraction | None:
    if not a:
        return Fraction(0)
    if len(a) == 1 and () in a:
        return a[()]
    return None


class _Expander:
    """Turns SX scalars into (numerator, denominator) polynomials over atoms (a worker, not data)."""

    def __init__(self, max_terms: int = 200_000, deadline: float = math.inf) -> None:
        self.max_terms = max_terms
        self.deadline = deadline  # time.perf_counter() value after which expansion gives up
        self.atoms: list[str] = []
        self._atom_index: dict[object, int] = {}
        self._cos_to_sin: dict[int, int] = {}
        self._memo: dict[int, tuple[_Poly, _Poly]] = {}
        self._keep: list[ca.SX] = []  # keeps nodes alive so their hashes stay unique

    def _atom(self, key: object, label: str) -> int:
        if key not in self._atom_index:
            self._atom_index[key] = len(self.atoms)
            self.atoms.append(label)
        return self._atom_index[key]

    def _mul(self, a: _Poly, b: _Poly) -> _Poly:
        if len(a) * len(b) > self.max_terms:
            raise ExpressionTooLarge(f"product of {len(a)} x {len(b)} terms exceeds {self.max_terms}")
        if len(a) * len(b) > 1000 and time.perf_counter() > self.deadline:
            raise ExpressionTooLarge("time limit reached")
        out: dict[_Mono, Fraction] = {}
        for ma, x in a.items():
            for mb, y in b.items():
                m = _mono_mul(ma, mb)
                out[m] = out.get(m, 0) + x * y
        return self._reduce({m: c for m, c in out.items() if c})

    def _reduce(self, p: _Poly) -> _Poly:
        """Replace cos(a)^2 by 1 - sin(a)^2 until no cosine appears squared."""
        if not self._cos_to_sin:
            return p
        out: _Poly = {}
        work = list(p.items())
        while work:
            m, c = work.pop()
            powers = dict(m)
            hit = next((ci for ci, k in powers.items() if k >= 2 and ci in self._cos_to_sin), None)
            if hit is None:
                v = out.get(m, 0) + c
                if v:
                    out[m] = v
                else:
                    out.pop(m, None)
                continue
            si = self._cos_to_sin[hit]
            powers[hit] -= 2
            base = {k: e for k, e in powers.items() if e}
            work.append((tuple(sorted(base.items())), c))
            base2 = dict(base)
            base2[si] = base2.get(si, 0) + 2
            work.append((tuple(sorted(base2.items())), -c))
        return out

    def _add(self, a: tuple[_Poly, _Poly], b: tuple[_Poly, _Poly], sign: int) -> tuple[_Poly, _Poly]:
        (na, da), (nb, db) = a, b
        if da == db:
            return self._normal(_padd(na, nb, sign), da)
        return self._normal(_padd(self._mul(na, db), self._mul(nb, da), sign), self._mul(da, db))

    def _normal(self, num: _Poly, den: _Poly) -> tuple[_Poly, _Poly]:
        if not den:
            raise ZeroDivisionError("expression divides by an identically zero denominator")
        if not num:
            return {}, _ONE
        c = _pconst(den)
        if c is not None:
            return _pscale(num, 1 / c), _ONE
        # cancel the common monomial factor of numerator and denominator
        common: dict[int, int] | None = None
        for m in list(num) + list(den):
            powers = dict(m)
            common = powers if common is None else {a: min(e, powers.get(a, 0)) for a, e in common.items()}
            common = {a: e for a, e in common.items() if e}
            if not common:
                return num, den
        shift = common or {}
        divide = lambda p: {tuple((a, e - shift.get(a, 0)) for a, e in m if e - shift.get(a, 0)): x for m, x in p.items()}  # noqa: E731
        num, den = divide(num), divide(den)
        c = _pconst(den)
        return (_pscale(num, 1 / c), _ONE) if c is not None else (num, den)

    def render(self, num: _Poly, den: _Poly) -> str:
        """A readable form of a normal form, e.g. ``-M11`` or ``(gamma^2*kN)/(M11)``."""

        def poly(p: _Poly) -> str:
            if not p:
                return "0"
            terms = []
            for m, c in sorted(p.items(), key=lambda item: ([self.atoms[a] for a, _ in item[0]], item[0])):
                factors = [self.atoms[a] + (f"^{e}" if e > 1 else "") for a, e in m]
                coeff = float(c) if c.denominator > 10**6 else c
                if factors and abs(coeff) == 1:
                    text = ("-" if coeff < 0 else "") + "*".join(factors)
                else:
                    text = "*".join([str(coeff)] + factors)
                terms.append(text)
            return " + ".join(terms).replace("+ -", "- ")

        if den == _ONE:
            return poly(num)
        return f"({poly(num)})/({poly(den)})"

    def expand(self, e: ca.SX) -> tuple[_Poly, _Poly]:
        """(numerator, denominator) of a scalar SX expression."""
        stack = [e]
        while stack:
            if len(self._memo) % 256 == 0 and time.perf_counter() > self.deadline:
                raise ExpressionTooLarge("time limit reached")
            node = stack[-1]
            h = node.element_hash()
            if h in self._memo:
                stack.pop()
                continue
            if node.is_constant():
                value = float(node)
                if not math.isfinite(value):
                    raise ValueError(f"non-finite constant {value} in expression")
                self._memo[h] = ({(): Fraction(value)} if value else {}), _ONE
                self._keep.append(node)
                stack.pop()
                continue
            if node.is_symbolic():
                i = self._atom(("sym", h), node.name())
                self._memo[h] = {((i, 1),): Fraction(1)}, _ONE
                self._keep.append(node)
                stack.pop()
                continue
            deps = [node.dep(k) for k in range(node.n_dep())]
            missing = [d for d in deps if d.element_hash() not in self._memo]
            if missing:
                stack.extend(missing)
                continue
            self._memo[h] = self._combine(node.op(), [self._memo[d.element_hash()] for d in deps], deps)
            self._keep.append(node)
            stack.pop()
        return self._memo[e.element_hash()]

    def _combine(self, op: int, args: list[tuple[_Poly, _Poly]], deps: list[ca.SX]) -> tuple[_Poly, _Poly]:
        if op == ca.OP_ADD:
            return self._add(args[0], args[1], 1)
        if op == ca.OP_SUB:
            return self._add(args[0], args[1], -1)
        if op == ca.OP_NEG:
            return _pscale(args[0][0], Fraction(-1)), args[0][1]
        if op == ca.OP_TWICE:
            return _pscale(args[0][0], Fraction(2)), args[0][1]
        if op == ca.OP_MUL:
            (na, da), (nb, db) = args
            return self._normal(self._mul(na, nb), self._mul(da, db))
        if op == ca.OP_SQ:
            n, d = args[0]
            return self._normal(self._mul(n, n), self._mul(d, d))
        if op == ca.OP_DIV:
            (na, da), (nb, db) = args
            return self._normal(self._mul(na, db), self._mul(da, nb))
        if op == ca.OP_INV:
            n, d = args[0]
            return self._normal(d, n)
        if op in (ca.OP_CONSTPOW, ca.OP_POW):
            exponent = _pconst(args[1][0]) if _pconst(args[1][1]) == 1 else None
            if exponent is None or exponent.denominator != 1:
                raise NotImplementedError("only integer constant powers can be expanded exactly")
            k = int(exponent)
            base_n, base_d = args[0] if k >= 0 else (args[0][1], args[0][0])
            num, den = _ONE, _ONE
            for _ in range(abs(k)):
                num, den = self._mul(num, base_n), self._mul(den, base_d)
            return self._normal(num, den)
        if op in (ca.OP_SIN, ca.OP_COS):
            n, d = args[0]
            if _pconst(d) != 1:
                raise NotImplementedError("sin/cos of a rational (non-polynomial) argument")
            key = tuple(sorted(n.items()))
            label = str(deps[0])
            si = self._atom(("sin", key), f"sin({label})")
            co = self._atom(("cos", key), f"cos({label})")
            self._cos_to_sin[co] = si
            return {((si if op == ca.OP_SIN else co, 1),): Fraction(1)}, _ONE
        raise NotImplementedError(f"CasADi operation {op} has no exact expansion")


@dataclass(frozen=True)
class ZeroCheck:
    """Result of ``exact_zero``: ``zero`` when every entry's exact normal form vanishes.

    A False ``zero`` with ``nonzero_entries`` means the normal form did not vanish; for
    expressions with sin/cos only sin^2 + cos^2 = 1 is used (a sound, not complete, test).
    ``largest_coefficient`` is the largest |coefficient| left in a non-vanishing numerator.
    """

    zero: bool
    entries: int
    nonzero_entries: tuple[tuple[int, int], ...]
    largest_coefficient: float
    atoms: int
    status: str = "expanded"  # "expanded", or why the expansion gave up


def exact_zero(expr: ca.SX, max_terms: int = 200_000, time_limit: float = math.inf) -> ZeroCheck:
    """Decide exactly whether every entry of ``expr`` is identically zero (see module doc).

    Gives up (``status`` says why, ``zero`` False) past ``max_terms`` terms in one product or
    ``time_limit`` seconds.
    """
    expr = ca.SX(expr)
    expander = _Expander(max_terms=max_terms, deadline=time.perf_counter() + time_limit)
    nonzero: list[tuple[int, int]] = []
    largest = 0.0
    try:
        for j in range(expr.size2()):
            for i in range(expr.size1()):
                if not expr.has_nz(i, j):
                    continue
                num, _ = expander.expand(expr[i, j])
                if num:
                    nonzero.append((i, j))
                    largest = max(largest, max(abs(float(c)) for c in num.values()))
    except ExpressionTooLarge as exc:
        log.info("exact_zero gave up: %s", exc)
        return ZeroCheck(False, expr.numel(), (), math.nan, len(expander.atoms), status=f"gave up: {exc}")
    return ZeroCheck(not nonzero, expr.numel(), tuple(nonzero), largest, len(expander.atoms))


def normal_form(expr: ca.SX) -> str:
    """The exact normal form of a scalar SX expression as text (see ``exact_zero``)."""
    expander = _Expander()
    return expander.render(*expander.expand(ca.SX(expr)))


# ---------------------------------------------------------------------------------------------
# Design matrices of (11), written once for CasADi and for stacks of NumPy matrices
# ---------------------------------------------------------------------------------------------


Matrix = Union[ca.SX, ca.DM, np.ndarray]
"""A CasADi matrix, or a NumPy matrix / stack of matrices (shape (..., n, n))."""
Scalar = Union[ca.SX, float]
Vector = Union[ca.SX, np.ndarray, Sequence[float]]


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


# Each block: (text, f(M, K, gamma, kappa, Minv, I)) with K = K_N Gamma (diagonal).
_Block = tuple[str, Callable]

A_BLOCKS: dict[str, _Block] = {
    "A11": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "A12": ("gamma^2 M^-1 K_N Gamma", lambda M, K, g, k, Mi, I: g**2 * (Mi @ K)),
    "A13": ("kappa gamma^2 M^-1 K_N Gamma", lambda M, K, g, k, Mi, I: k * g**2 * (Mi @ K)),
    "A21": ("-gamma^2 I", lambda M, K, g, k, Mi, I: -(g**2) * I),
    "A22": ("2 gamma I", lambda M, K, g, k, Mi, I: 2 * g * I),
    "A23": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "A31": ("-I", lambda M, K, g, k, Mi, I: -I),
    "A32": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "A33": ("0", lambda M, K, g, k, Mi, I: 0 * M),
}
"""A of (11), as printed."""

P_BLOCKS: dict[str, _Block] = {
    "P11": ("M", lambda M, K, g, k, Mi, I: M),
    "P12": ("-M/gamma", lambda M, K, g, k, Mi, I: -M / g),
    "P13": ("(kappa/gamma) M", lambda M, K, g, k, Mi, I: (k / g) * M),
    "P21": ("-M/gamma", lambda M, K, g, k, Mi, I: -M / g),
    "P22": ("K_N Gamma", lambda M, K, g, k, Mi, I: K),
    "P23": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "P31": ("(kappa/gamma) M", lambda M, K, g, k, Mi, I: (k / g) * M),
    "P32": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "P33": ("kappa gamma^2 K_N Gamma", lambda M, K, g, k, Mi, I: k * g**2 * K),
}
"""P after (11), as printed."""

PRINTED_Q_BLOCKS: dict[str, _Block] = {
    "Q11": ("(gamma - kappa/gamma) M", lambda M, K, g, k, Mi, I: (g - k / g) * M),
    "Q12": ("-M", lambda M, K, g, k, Mi, I: -M),
    "Q13": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "Q21": ("-M/gamma", lambda M, K, g, k, Mi, I: -M / g),
    "Q22": ("gamma K_N Gamma", lambda M, K, g, k, Mi, I: g * K),
    "Q23": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "Q31": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "Q32": ("0", lambda M, K, g, k, Mi, I: 0 * M),
    "Q33": ("kappa^2 gamma K_N Gamma", lambda M, K, g, k, Mi, I: k**2 * g * K),
}
"""Q after (11), as printed (data, not trusted)."""

Q_BLOCKS: dict[str, _Block] = {**PRINTED_Q_BLOCKS, "Q21": ("-M", lambda M, K, g, k, Mi, I: -M)}
"""Closed form of 1/2 (P A + A^T P); ``compare_printed_Q`` proves it equal to the recomputation."""

BLOCK_NAMES = tuple(f"{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


def _build(
    blocks: dict[str, _Block], prefix: str, M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar
) -> Matrix:
    K = _gain_matrix(M, kN * Gamma if _is_casadi(kN) else np.asarray(kN, float) * np.asarray(Gamma, float))
    Mi = _inv(M) if prefix == "A" else None
    I = _eye(M)
    grid = [[blocks[f"{prefix}{r}{c}"][1](M, K, gamma, kappa, Mi, I) for c in (1, 2, 3)] for r in (1, 2, 3)]
    return _assemble(grid)


def matrix_A(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """A of (11) for M = D + J, diag K_N = kN, diag Gamma, gamma, kappa (CasADi or NumPy stack)."""
    return _build(A_BLOCKS, "A", M, kN, Gamma, gamma, kappa)


def matrix_C(M: Matrix, kN: Vector) -> Matrix:
    """C of (11): [M^-1 K_N; 0; 0]."""
    top = _inv(M) @ _gain_matrix(M, kN)
    zero = 0 * M
    if _is_casadi(M):
        return ca.vertcat(ca.SX(top), ca.SX(zero), ca.SX(zero))
    return np.concatenate([top, zero, zero], axis=-2)


def matrix_P(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """P after (11) (as printed)."""
    return _build(P_BLOCKS, "P", M, kN, Gamma, gamma, kappa)


def matrix_Q(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """Q = 1/2 (P A + A^T P) in closed form (printed Q with Q21 = -M instead of -M/gamma)."""
    return _build(Q_BLOCKS, "Q", M, kN, Gamma, gamma, kappa)


def matrix_Q_printed(M: Matrix, kN: Vector, Gamma: Vector, gamma: Scalar, kappa: Scalar) -> Matrix:
    """Q after (11) exactly as printed (not symmetric)."""
    return _build(PRINTED_Q_BLOCKS, "Q", M, kN, Gamma, gamma, kappa)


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
    def create(cls, n: int) -> "DesignSymbols":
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


def error_dynamics_rhs(s: DesignSymbols, x: ca.SX, r: ca.SX) -> ca.SX:
    """x' of (10) with (7) for x = [q~', w, q~] and r the bracket of (11) (I~ - K_N^-1 B q~' ...)."""
    n = s.n
    dq, w, e = x[0:n], x[n : 2 * n], x[2 * n : 3 * n]
    KN, Gamma = ca.diag(s.kN), ca.diag(s.Gamma)
    g, k = s.gamma, s.kappa
    ddq = ca.solve(s.M, KN @ (-(g**2) * Gamma @ w - k * g**2 * Gamma @ e + r))  # (10)
    dw = -2 * g * w + g**2 * dq  # (7)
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
                    printed=PRINTED_Q_BLOCKS[b][0],
                    recomputed=Q_BLOCKS[b][0],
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
    z = dq - w / s.gamma + (s.kappa / s.gamma) * e  # (9)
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
# Skew symmetry of D_dot - 2B, exactly
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Workspace sampling and positivity of P, Q
# ---------------------------------------------------------------------------------------------


def _joints_in(expr: ca.SX, q: ca.SX) -> list[int]:
    return [i for i in range(q.shape[0]) if ca.depends_on(expr, q[i])]


@dataclass(frozen=True, eq=False)
class Workspace:
    """Configurations q (S x n) covering the joints a quantity depends on, with ``description``."""

    q: np.ndarray
    joints: tuple[int, ...]
    description: str

    @property
    def size(self) -> int:
        """Number of configurations."""
        return int(self.q.shape[0])


def sample_workspace(
    dynamics: Dynamics, expression: Callable[[ca.SX], ca.SX], samples: int = 721, seed: int = 0
) -> Workspace:
    """Configurations within ``robot.position_limits()`` for ``expression(q)``.

    Only the joints the expression depends on are varied: one joint, a grid of ``samples``
    points; two joints, a ceil(sqrt(samples))^2 grid; more, ``samples`` uniform random draws.
    The others sit at 0 clipped into their limits.
    """
    if samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    n = dynamics.n
    lower, upper = dynamics.robot.position_limits()
    q_sym = ca.SX.sym("q", n)
    joints = _joints_in(ca.SX(expression(q_sym)), q_sym)
    base = np.clip(np.zeros(n), lower, upper)
    names = dynamics.robot.joint_names
    if not joints:
        return Workspace(base[None, :], (), "one configuration (no dependence on q)")
    if len(joints) == 1:
        j = joints[0]
        qs = np.repeat(base[None, :], samples, axis=0)
        qs[:, j] = np.linspace(lower[j], upper[j], samples)
        text = f"grid of {samples} points over {names[j]} in [{lower[j]:.4g}, {upper[j]:.4g}]"
        return Workspace(qs, (j,), text)
    if len(joints) == 2:
        k = max(2, math.ceil(math.sqrt(samples)))
        a, b = joints
        ga, gb = np.meshgrid(np.linspace(lower[a], upper[a], k), np.linspace(lower[b], upper[b], k), indexing="ij")
        qs = np.repeat(base[None, :], k * k, axis=0)
        qs[:, a], qs[:, b] = ga.ravel(), gb.ravel()
        return Workspace(qs, (a, b), f"{k} x {k} grid over {names[a]}, {names[b]} within the joint limits")
    rng = np.random.default_rng(seed)
    qs = np.repeat(base[None, :], samples, axis=0)
    qs[:, joints] = rng.uniform(lower[joints], upper[joints], (samples, len(joints)))
    return Workspace(qs, tuple(joints), f"{samples} uniform random configurations within the joint limits")


_MAPPED: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}


def _evaluate(fn: ca.Function, *columns: np.ndarray) -> np.ndarray:
    """Evaluate fn on S stacked inputs (each S x k); returns S x rows x cols."""
    S = columns[0].shape[0]
    key = (id(fn), S)
    if key not in _MAPPED or _MAPPED[key][0] is not fn:
        if len(_MAPPED) > 64:
            _MAPPED.clear()
        _MAPPED[key] = (fn, fn.map(S))
    out = _MAPPED[key][1](*[np.asarray(c, float).T for c in columns]).full()
    rows, cols = fn.size1_out(0), fn.size2_out(0)
    return out.reshape(rows, S, cols).transpose(1, 0, 2)


def mass_matrices(dynamics: Dynamics, workspace: Workspace) -> np.ndarray:
    """M(q) = D(q) + J at every configuration, S x n x n."""
    return _evaluate(dynamics.M, workspace.q)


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


def positivity(workspace: Workspace, M: np.ndarray, kN: np.ndarray, Gamma: np.ndarray, gamma: float, kappa: float) -> Positivity:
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


# ---------------------------------------------------------------------------------------------
# Bounds along the reference: ||B_d||, theta, rho, varrho, sup ||qd'||
# ---------------------------------------------------------------------------------------------


def coriolis_difference(dynamics: Dynamics) -> ca.Function:
    """B_d(q, dqd) of (10): B_d q~' = B(q, q')qd' - B(q, qd')qd', column k = B(q, e_k) qd'."""
    n = dynamics.n
    q, v, dqd = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("dqd", n)
    Bd = ca.jacobian(dynamics.B(q, v) @ dqd, v)  # B is linear in its velocity argument
    return ca.Function("B_d", [q, dqd], [Bd], ["q", "dqd"], ["B_d"])


def regressor_rates(dynamics: Dynamics) -> ca.Function:
    """(q, v, a) -> stacked d(phi_i)/dq (n blocks of m x n): Phi_dot's part proportional to q'."""
    n = dynamics.n
    q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
    Phi = dynamics.regressor.Phi(q, v, a)
    blocks = [ca.jacobian(Phi[i, :].T, q) for i in range(n)]
    return ca.Function("Phi_rates", [q, v, a], [ca.vertcat(*blocks)], ["q", "v", "a"], ["dphi_dq"])


@dataclass(frozen=True)
class TrajectoryBounds:
    """Sampled suprema used by (13), (19), (25) over the workspace and the reference on [0, horizon].

    ``vartheta``: sup ||D_dot(q, v) - B(q, v)|| / ||v|| over sampled directions v;
    ``rho``: sup ||Phi_a(q, qd', qd'')||; ``varrho``: sup of ||Phi_a_dot|| / ||q'|| for the part of
    Phi_a_dot proportional to q' (d(Phi_a)/dq q'); the rest of Phi_a_dot does not vanish at
    q' = 0 (its sup is ``sup_norm_Phi_a_dot_at_rest``), so the paper's ||Phi_a_dot|| <= varrho ||q'||
    cannot hold as stated and ``varrho`` is an optimistic reading. Norms are spectral norms;
    ||Phi_a|| = max_i ||phi_i|| since Phi_a is block diagonal by rows.
    """

    horizon: float
    time_samples: int
    directions: int
    sup_norm_dqd: float
    sup_norm_B_d: float
    vartheta: float
    rho: float
    varrho: float
    sup_norm_Phi_a_dot_at_rest: float


def _directions(n: int, count: int, seed: int) -> np.ndarray:
    if n == 1:
        return np.ones((1, 1))
    if n == 2:
        t = np.linspace(0.0, np.pi, count, endpoint=False)
        return np.stack([np.cos(t), np.sin(t)], axis=1)
    rng = np.random.default_rng(seed)
    u = np.vstack([np.eye(n), rng.standard_normal((count, n))])
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _spectral(X: np.ndarray) -> np.ndarray:
    """Spectral norms of a stack of matrices, via the smaller Gram matrix."""
    Xt = np.swapaxes(X, -1, -2)
    G = X @ Xt if X.shape[-2] <= X.shape[-1] else Xt @ X
    return np.sqrt(np.maximum(np.linalg.eigvalsh(G)[..., -1], 0.0))


def _reference_rows(reference: Reference, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """(qd, dqd, ddqd, dddqd), each len(times) x n."""
    out = _evaluate_many(reference.function, times[:, None])
    return tuple(o[:, :, 0] for o in out)


def _evaluate_many(fn: ca.Function, *columns: np.ndarray) -> list[np.ndarray]:
    S = columns[0].shape[0]
    outs = fn.map(S)(*[np.asarray(c, float).T for c in columns])
    outs = outs if isinstance(outs, (tuple, list)) else [outs]
    return [
        np.asarray(o.full()).reshape(fn.size1_out(k), S, fn.size2_out(k)).transpose(1, 0, 2)
        for k, o in enumerate(outs)
    ]


def _batches(
    dynamics: Dynamics,
    expression: Callable[[ca.SX], ca.SX],
    reference: Reference,
    horizon: float,
    samples: int,
    time_samples: int,
    seed: int,
) -> Iterator[tuple[np.ndarray, ...]]:
    """Workspace x reference samples: the full product on grids, random (q, t) pairs otherwise.

    On a grid (the quantity depends on at most two joints) every configuration meets every one
    of ``time_samples`` instants. For random workspaces the product adds nothing over as many
    random pairs, so max(1, time_samples // 25) batches of ``samples`` fresh (q, t) pairs are drawn.
    """
    ws = sample_workspace(dynamics, expression, samples, seed)
    if len(ws.joints) <= 2:
        times = np.linspace(0.0, horizon, time_samples)
        rows = _reference_rows(reference, times)
        for k in range(times.size):
            yield (ws.q,) + tuple(np.repeat(r[k][None, :], ws.size, axis=0) for r in rows)
        return
    rng = np.random.default_rng(seed + 1)
    for b in range(max(1, time_samples // 25)):
        qs = ws.q if b == 0 else sample_workspace(dynamics, expression, samples, seed + 1000 + b).q
        times = rng.uniform(0.0, horizon, qs.shape[0])
        yield (qs,) + _reference_rows(reference, times)


def trajectory_bounds(
    dynamics: Dynamics,
    reference: Reference,
    horizon: float = 10.0,
    samples: int = 721,
    time_samples: int = 201,
    directions: int = 64,
    seed: int = 0,
) -> TrajectoryBounds:
    """Sample the suprema of ||qd'||, ||B_d||, vartheta, rho and varrho (see ``TrajectoryBounds``)."""
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive number of seconds, got {horizon!r}")
    if time_samples < 2:
        raise ValueError(f"time_samples must be at least 2, got {time_samples!r}")
    n = dynamics.n
    dense = _reference_rows(reference, np.linspace(0.0, horizon, max(2001, time_samples)))
    sup_dqd = float(np.linalg.norm(dense[1], axis=1).max())

    v_sym = ca.SX.sym("v", n)
    coriolis = lambda q: dynamics.B(q, v_sym)  # noqa: E731
    Bd_fn = coriolis_difference(dynamics)
    sup_Bd = 0.0
    for qs, _, dqd, _, _ in _batches(dynamics, coriolis, reference, horizon, samples, time_samples, seed):
        sup_Bd = max(sup_Bd, float(_spectral(_evaluate(Bd_fn, qs, dqd)).max()))

    U = _directions(n, directions, seed)
    ws_B = sample_workspace(dynamics, coriolis, samples, seed)
    q_s = ca.SX.sym("q", n)
    diff = ca.Function("D_dot_minus_B", [q_s, v_sym], [dynamics.D_dot(q_s, v_sym) - dynamics.B(q_s, v_sym)])
    theta = 0.0
    for u in U:
        X = _evaluate(diff, ws_B.q, np.repeat(u[None, :], ws_B.size, axis=0))
        theta = max(theta, float(_spectral(X).max()))

    reg = dynamics.regressor
    rates = regressor_rates(dynamics)
    m = reg.m
    a_sym = ca.SX.sym("a", n)
    regressor = lambda q: reg.Phi(q, v_sym, a_sym)  # noqa: E731
    rho = varrho = rest = 0.0
    for qs, _, V, Acc, Jerk in _batches(dynamics, regressor, reference, horizon, samples, time_samples, seed):
        S = qs.shape[0]
        Phi = _evaluate(reg.Phi, qs, V, Acc)
        rho = max(rho, float(np.linalg.norm(Phi, axis=2).max()))  # ||Phi_a|| = max_i ||phi_i||
        R = _evaluate(rates, qs, V, Acc).reshape(S, n, m, n)
        varrho = max(varrho, float(_spectral(R).max()))
        Phi_dot0 = _evaluate(reg.Phi_dot, qs, np.zeros((S, n)), V, Acc, Jerk)
        rest = max(rest, float(np.linalg.norm(Phi_dot0, axis=2).max()))
    return TrajectoryBounds(
        horizon=float(horizon),
        time_samples=int(time_samples),
        directions=int(U.shape[0]),
        sup_norm_dqd=sup_dqd,
        sup_norm_B_d=sup_Bd,
        vartheta=theta,
        rho=rho,
        varrho=varrho,
        sup_norm_Phi_a_dot_at_rest=rest,
    )


# ---------------------------------------------------------------------------------------------
# Lyapunov functions at t = 0 and the conditions (13), (19), (25)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InitialValues:
    """L_a(0) of (28), V(0) of (33) and V(0) of (40) for an initial state.

    ``L_a0_KN_weighted`` uses (1/2 sigma) alpha~^T K_Na alpha~, the weighting under which
    x^T P C Phi_a alpha~ = z^T K_N Phi_a alpha~ is cancelled by the adaptation law (8).
    """

    x0: np.ndarray
    alpha_tilde0: np.ndarray
    Itilde0: np.ndarray
    delta: np.ndarray  # (14): ||L - L0||, ||R - R0||, ||Ke - Ke0||
    delta_hat0: np.ndarray
    L_d0: float
    L_a0: float
    L_a0_KN_weighted: float
    V0: float
    V0_simplified: float  # (40) with delta_3 + zeta_2


def initial_values(
    P0: np.ndarray,
    x0: np.ndarray,
    alpha_tilde0: np.ndarray,
    Itilde0: np.ndarray,
    L: np.ndarray,
    delta: np.ndarray,
    delta_hat0: np.ndarray,
    eta: np.ndarray,
    sigma: float,
    kN: np.ndarray,
    zeta2: float,
) -> InitialValues:
    """Evaluate (28), (33) and (40) (diagonal L given by its entries)."""
    L_d = 0.5 * float(x0 @ P0 @ x0)
    L_a = L_d + float(alpha_tilde0 @ alpha_tilde0) / (2 * sigma)
    m = alpha_tilde0.size // kN.size
    L_aw = L_d + float(alpha_tilde0 @ (np.repeat(kN, m) * alpha_tilde0)) / (2 * sigma)
    current = 0.5 * float(Itilde0 @ (L * Itilde0))
    V = L_a + current + 0.5 * float(np.sum((delta - delta_hat0) ** 2 / eta))
    delta_bar = delta + np.array([0.0, 0.0, zeta2])
    V_bar = L_a + current + 0.5 * float(np.sum((delta_bar - delta_hat0) ** 2 / eta))
    return InitialValues(
        x0=x0, alpha_tilde0=alpha_tilde0, Itilde0=Itilde0, delta=delta, delta_hat0=delta_hat0,
        L_d0=L_d, L_a0=L_a, L_a0_KN_weighted=L_aw, V0=V, V0_simplified=V_bar,
    )


@dataclass(frozen=True)
class Condition:
    """One stability condition gamma lambda_q > rhs at t = 0, with the terms of its right side."""

    equation: str
    lhs: float
    rhs: float
    holds: bool
    terms: tuple[tuple[str, float], ...]


def stability_condition(
    equation: str,
    gamma: float,
    lambda_q: float,
    lambda_p: float,
    sup_B_d: float,
    vartheta: float,
    sup_dqd: float,
    lyapunov0: float,
    mu: float = 0.0,
) -> Condition:
    """gamma lambda_q > 3 ||B_d|| + mu + 2 vartheta (sup ||qd'|| + sqrt(2 V / lambda_p)) of (13), (19), (25).

    (13) takes mu = 0 and V = L_a; the right side is +inf when lambda_p <= 0.
    """
    lhs = gamma * lambda_q
    radius = math.sqrt(2.0 * lyapunov0 / lambda_p) if lambda_p > 0 else math.inf
    rhs = 3.0 * sup_B_d + mu + 2.0 * vartheta * (sup_dqd + radius)
    terms = (
        ("3 sup||B_d||", 3.0 * sup_B_d),
        ("mu", mu),
        ("2 vartheta sup||qd'||", 2.0 * vartheta * sup_dqd),
        ("2 vartheta sqrt(2 V(0)/lambda_p)", 2.0 * vartheta * radius),
    )
    return Condition(equation, lhs, rhs, bool(lhs > rhs), terms)


@dataclass(frozen=True)
class ActuatorConstants:
    """lambda_r, beta, mu of Theorem 1 and zeta_1, zeta_2, beta_1, mu_1 of Theorem 2 / (43)."""

    lambda_r: float
    alpha_k: float
    alpha_l: float
    beta: float
    mu: float
    zeta1: float
    zeta2: float
    beta1: float
    mu1: float


def actuator_constants(
    R: np.ndarray, Ke: np.ndarray, L: np.ndarray, sigma: float, rho: float, varrho: float, norm_alpha_hat: float
) -> ActuatorConstants:
    """(19): mu = beta^2 / (4 lambda_r), beta = 3 + ||K_e||; (43), (25): zeta_1, zeta_2, mu_1."""
    lam_r = float(np.min(R))
    a_k, a_l = float(np.max(np.abs(Ke))), float(np.max(np.abs(L)))
    beta = 3.0 + a_k
    zeta2 = a_l * varrho * norm_alpha_hat
    zeta1 = zeta2 + 3.0 * a_l * sigma * rho**2
    beta1 = 3.0 + zeta1 + a_k
    return ActuatorConstants(
        lambda_r=lam_r, alpha_k=a_k, alpha_l=a_l, beta=beta, mu=beta**2 / (4 * lam_r),
        zeta1=zeta1, zeta2=zeta2, beta1=beta1, mu1=beta1**2 / (4 * lam_r),
    )


def assumption_gamma(gains: Gains) -> tuple[bool, float, float]:
    """gamma >= max{1, kappa}, assumed in (30), (35), (42): (holds, gamma, max{1, kappa})."""
    bound = max(1.0, gains.kappa)
    return bool(gains.gamma >= bound), gains.gamma, bound


__all__ = [
    "A_BLOCKS",
    "ActuatorConstants",
    "BLOCK_NAMES",
    "BlockDifference",
    "Condition",
    "DesignCheck",
    "DesignSymbols",
    "ExpressionTooLarge",
    "GammaMin",
    "InitialValues",
    "P_BLOCKS",
    "PRINTED_Q_BLOCKS",
    "Positivity",
    "Q_BLOCKS",
    "TrajectoryBounds",
    "Workspace",
    "ZeroCheck",
    "actuator_constants",
    "assumption_gamma",
    "check_design",
    "coriolis_difference",
    "error_dynamics_rhs",
    "exact_zero",
    "initial_values",
    "mass_matrices",
    "matrix_A",
    "matrix_C",
    "matrix_P",
    "matrix_Q",
    "matrix_Q_printed",
    "minimal_gamma",
    "normal_form",
    "positivity",
    "recompute_Q",
    "regressor_rates",
    "sample_workspace",
    "skew_symmetry_exact",
    "stability_condition",
    "trajectory_bounds",
]
