"""Vectorised interval evaluation of a CasADi SX function on many boxes at once (NumPy, outward rounding).

``controllers.intervals`` evaluates one box at a time on python-flint ``arb`` balls: rigorous, but
each operation is a Python call on one ball (about a microsecond), so a branch-and-bound of ten
thousand boxes of a few hundred operations costs seconds. Here the SX algorithm is translated once
into straight-line NumPy code on arrays of lower and upper ends, one entry per box, so one pass
evaluates a whole batch of boxes. Measured (``python -m benchmarks.certify_two_link --per-box 4096``,
benchmarks/README.md, "Certified verification"): on rho's first row, 21 us a box against 260 us for
``arb`` one box at a time, with enclosures 3 times narrower thanks to the affine forms below.

Rounding: every operation rounds its result outward by one ulp (``np.nextafter``). For +, -, *, /
and sqrt, which IEEE 754 rounds correctly to nearest, that is rigorous. For sin, cos, exp, log,
tanh and atan the libm result is not correctly rounded: they are widened by ``TRANSCENDENTAL_ULPS``
ulps of the result (and sin, cos also by that many ulps of 1 absolutely), a bound far above the
documented error of glibc and NumPy's SIMD kernels (<= 4 ulp); tests/test_certified.py checks it
against mpmath on this platform. NaN (0 * inf, a square root of a negative interval) becomes the
whole line [-inf, inf], so it can only widen an enclosure.

sin and cos are enclosed from their end points and the extrema +-1 inside the interval, as in
``controllers.intervals``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import casadi as ca
import numpy as np

from .intervals import UnsupportedOperation, _as_sx

TRANSCENDENTAL_ULPS = 16
"""Widening of transcendental results, in ulps (of the value, and of 1 for sin and cos)."""

_EPS = np.finfo(float).eps
_TWO_PI = 2.0 * math.pi
_INF = np.inf

Pair = tuple[np.ndarray, np.ndarray]


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -_INF)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, _INF)


def _add(al: np.ndarray, ah: np.ndarray, bl: np.ndarray, bh: np.ndarray) -> Pair:
    return _down(al + bl), _up(ah + bh)


def _sub(al: np.ndarray, ah: np.ndarray, bl: np.ndarray, bh: np.ndarray) -> Pair:
    return _down(al - bh), _up(ah - bl)


def _mul(al: np.ndarray, ah: np.ndarray, bl: np.ndarray, bh: np.ndarray) -> Pair:
    p1, p2, p3, p4 = al * bl, al * bh, ah * bl, ah * bh
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    return _down(lo), _up(hi)


def _div(al: np.ndarray, ah: np.ndarray, bl: np.ndarray, bh: np.ndarray) -> Pair:
    with np.errstate(divide="ignore", invalid="ignore"):
        p1, p2, p3, p4 = al / bl, al / bh, ah / bl, ah / bh
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    zero = (bl <= 0) & (bh >= 0)  # a divisor that may vanish: nothing is known
    return np.where(zero, -_INF, _down(lo)), np.where(zero, _INF, _up(hi))


def _neg(al: np.ndarray, ah: np.ndarray) -> Pair:
    return -ah, -al


def _twice(al: np.ndarray, ah: np.ndarray) -> Pair:
    return al + al, ah + ah  # exact (a power of two), overflow goes to inf on the right side


def _sq(al: np.ndarray, ah: np.ndarray) -> Pair:
    a2, b2 = al * al, ah * ah
    lo = np.where(al > 0, a2, np.where(ah < 0, b2, 0.0))
    hi = np.maximum(a2, b2)
    return np.maximum(_down(lo), 0.0), _up(hi)


def _sqrt(al: np.ndarray, ah: np.ndarray) -> Pair:
    with np.errstate(invalid="ignore"):
        lo = np.sqrt(np.maximum(al, 0.0))
        hi = np.sqrt(ah)  # NaN if the whole interval is negative: the whole line below
    return np.maximum(_down(lo), 0.0), _up(hi)


def _fabs(al: np.ndarray, ah: np.ndarray) -> Pair:
    lo = np.where(al > 0, al, np.where(ah < 0, -ah, 0.0))
    return lo, np.maximum(-al, ah)


def _sign(al: np.ndarray, ah: np.ndarray) -> Pair:
    return np.where(al > 0, 1.0, np.where(ah < 0, -1.0, np.where(al < 0, -1.0, 0.0))), np.where(
        ah < 0, -1.0, np.where(al > 0, 1.0, np.where(ah > 0, 1.0, 0.0))
    )


def _fmin(al: np.ndarray, ah: np.ndarray, bl: np.ndarray, bh: np.ndarray) -> Pair:
    return np.minimum(al, bl), np.minimum(ah, bh)


def _fmax(al: np.ndarray, ah: np.ndarray, bl: np.ndarray, bh: np.ndarray) -> Pair:
    return np.maximum(al, bl), np.maximum(ah, bh)


def _inv(al: np.ndarray, ah: np.ndarray) -> Pair:
    one = np.ones_like(al)
    return _div(one, one, al, ah)


def _widen(lo: np.ndarray, hi: np.ndarray, absolute: float) -> Pair:
    k = TRANSCENDENTAL_ULPS * _EPS
    return lo - (k * np.abs(lo) + absolute), hi + (k * np.abs(hi) + absolute)


def _trig(al: np.ndarray, ah: np.ndarray, f: Callable[[np.ndarray], np.ndarray], phase_max: float) -> Pair:
    fa, fb = f(al), f(ah)
    lo, hi = _widen(np.minimum(fa, fb), np.maximum(fa, fb), TRANSCENDENTAL_ULPS * _EPS)
    with np.errstate(invalid="ignore"):
        k_lo = np.ceil((al - phase_max) / _TWO_PI - 1e-9)
        k_hi = np.floor((ah - phase_max) / _TWO_PI + 1e-9)
        has_max = k_lo <= k_hi
        k_lo = np.ceil((al - phase_max - math.pi) / _TWO_PI - 1e-9)
        k_hi = np.floor((ah - phase_max - math.pi) / _TWO_PI + 1e-9)
        has_min = k_lo <= k_hi
    whole = ~((ah - al) < _TWO_PI)  # also NaN / infinite ends
    hi = np.where(has_max | whole, 1.0, np.minimum(hi, 1.0))
    lo = np.where(has_min | whole, -1.0, np.maximum(lo, -1.0))
    return lo, hi


def _sin(al: np.ndarray, ah: np.ndarray) -> Pair:
    return _trig(al, ah, np.sin, math.pi / 2)


def _cos(al: np.ndarray, ah: np.ndarray) -> Pair:
    return _trig(al, ah, np.cos, 0.0)


def _monotone(f: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray, np.ndarray], Pair]:
    def g(al: np.ndarray, ah: np.ndarray) -> Pair:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return _widen(f(al), f(ah), 0.0)

    return g


def _pow_int(al: np.ndarray, ah: np.ndarray, k: int) -> Pair:
    if k == 0:
        one = np.ones_like(al)
        return one, one
    if k < 0:
        lo, hi = _pow_int(al, ah, -k)
        return _inv(lo, hi)
    if k % 2 == 0:
        lo, hi = _sq(al, ah)
        return _pow_int(lo, hi, k // 2)
    if k == 1:
        return al, ah
    lo, hi = _pow_int(al, ah, k - 1)
    return _mul(lo, hi, al, ah)


_BINARY = {
    ca.OP_ADD: "ADD",
    ca.OP_SUB: "SUB",
    ca.OP_MUL: "MUL",
    ca.OP_DIV: "DIV",
    ca.OP_FMIN: "FMIN",
    ca.OP_FMAX: "FMAX",
}
_UNARY = {
    ca.OP_NEG: "NEG",
    ca.OP_TWICE: "TWICE",
    ca.OP_SQ: "SQ",
    ca.OP_SQRT: "SQRT",
    ca.OP_SIN: "SIN",
    ca.OP_COS: "COS",
    ca.OP_EXP: "EXP",
    ca.OP_LOG: "LOG",
    ca.OP_TANH: "TANH",
    ca.OP_ATAN: "ATAN",
    ca.OP_INV: "INV",
    ca.OP_FABS: "ABS",
    ca.OP_SIGN: "SIGN",
}
_NAMESPACE: dict[str, object] = {
    "ADD": _add,
    "SUB": _sub,
    "MUL": _mul,
    "DIV": _div,
    "NEG": _neg,
    "TWICE": _twice,
    "SQ": _sq,
    "SQRT": _sqrt,
    "SIN": _sin,
    "COS": _cos,
    "EXP": _monotone(np.exp),
    "LOG": _monotone(np.log),
    "TANH": _monotone(np.tanh),
    "ATAN": _monotone(np.arctan),
    "INV": _inv,
    "ABS": _fabs,
    "SIGN": _sign,
    "FMIN": _fmin,
    "FMAX": _fmax,
    "POWI": _pow_int,
    "np": np,
}
_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}


def _integer_exponent(f: ca.Function, k: int) -> int | None:
    """The exponent of a power instruction when it is an integer constant, else None."""
    dep = f.instruction_input(k)[1]
    for j in range(k - 1, -1, -1):  # the last instruction that wrote the exponent's work slot
        out = f.instruction_output(j)
        if f.instruction_id(j) != ca.OP_OUTPUT and out and out[0] == dep:
            if f.instruction_id(j) != ca.OP_CONST:
                return None
            v = float(f.instruction_constant(j))
            return int(v) if v.is_integer() and abs(v) <= 64 else None
    return None


class _Spelling:
    """How one arithmetic writes a work slot, an input, an output and a constant in the
    straight-line code (operations are calls of the same names in either namespace)."""

    def __init__(
        self,
        slot: Callable[[int], str],
        input: Callable[[str, int], list[str]],
        output: Callable[[int, str], str],
        const: Callable[[str, float], str],
    ) -> None:
        self.slot, self.input, self.output, self.const = slot, input, output, const


def _straight_line(f: ca.Function, name: str, kind: str, spell: _Spelling) -> list[str]:
    """The body of ``_f`` for SX function ``f``: one line per instruction in ``spell``'s arithmetic,
    then NaN outputs widened to the whole line. UnsupportedOperation for an operation ``kind`` lacks."""
    lines: list[str] = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i, o = f.instruction_input(k), f.instruction_output(k)
        w = spell.slot(o[0]) if o else ""
        if op == ca.OP_INPUT:
            lines += spell.input(w, i[1])
        elif op == ca.OP_OUTPUT:
            lines.append(spell.output(o[1], spell.slot(i[0])))
        elif op == ca.OP_CONST:
            lines.append(spell.const(w, float(f.instruction_constant(k))))
        elif op in _BINARY:
            lines.append(f"    {w} = {_BINARY[op]}({spell.slot(i[0])}, {spell.slot(i[1])})")
        elif op in _UNARY:
            lines.append(f"    {w} = {_UNARY[op]}({spell.slot(i[0])})")
        elif op == ca.OP_ASSIGN:
            lines.append(f"    {w} = {spell.slot(i[0])}")
        elif op in (ca.OP_CONSTPOW, ca.OP_POW) and _integer_exponent(f, k) is not None:
            lines.append(f"    {w} = POWI({spell.slot(i[0])}, {_integer_exponent(f, k)})")
        else:
            raise UnsupportedOperation(
                f"{name!r}: operation {_NAMES.get(op, op)} (instruction {k}) has no {kind} "
                "extension in controllers.interval_batch; use controllers.intervals (one box at a time)"
            )
    lines.append("    bad = np.isnan(YL) | np.isnan(YH)")
    lines.append("    return np.where(bad, -np.inf, YL), np.where(bad, np.inf, YH)")
    return lines


def _compiled(lines: list[str], label: str, namespace: dict[str, object]) -> Callable[..., Any]:
    """The function ``_f`` that ``lines`` define, compiled in a copy of ``namespace``."""
    scope = dict(namespace)
    exec(compile("\n".join(lines), label, "exec"), scope)
    return cast(Callable[..., Any], scope["_f"])


_INTERVAL_SPELLING = _Spelling(
    slot=lambda j: f"l{j}, h{j}",
    input=lambda w, j: [f"    {w} = XL[:, {j}], XH[:, {j}]"],
    output=lambda j, x: f"    YL[:, {j}], YH[:, {j}] = {x}",
    const=lambda w, v: f"    {w} = np.full(N, {v!r}), np.full(N, {v!r})",
)
"""Intervals: a work slot is the pair of arrays l<j>, h<j>."""


class _StraightLineBatch:
    """What both batch evaluators share: the compiled straight-line code ``_f`` over N boxes."""

    kind = ""
    name: str
    n_in: int
    _f: Callable[..., Any]

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> Pair:
        """Lower and upper ends of the outputs over the boxes [lo[b], hi[b]] (shapes (N, n_in) -> (N, n_out))."""
        lo = np.atleast_2d(np.asarray(lo, dtype=float))
        hi = np.atleast_2d(np.asarray(hi, dtype=float))
        if lo.shape != hi.shape or lo.shape[1] != self.n_in:
            raise ValueError(
                f"{self.kind} {self.name}: boxes need shape (N, {self.n_in}) for lo and hi, got {lo.shape}, {hi.shape}"
            )
        with np.errstate(invalid="ignore", over="ignore"):
            return self._f(lo, hi, lo.shape[0])


class BatchFunction(_StraightLineBatch):
    """Interval extension of a one-input SX function, evaluated on a batch of boxes at once.

    ``__call__(lo, hi)`` takes arrays of shape (N, n_in) (N boxes) and returns the lower and upper
    ends of every output nonzero, arrays of shape (N, n_out). Raises ``UnsupportedOperation`` at
    construction for an operation without an interval extension here (``controllers.intervals``
    handles more, one box at a time).
    """

    kind = "batch interval"

    def __init__(self, fn: ca.Function) -> None:
        f = _as_sx(fn)
        if f.n_in() != 1 or f.n_out() != 1:
            raise ValueError(f"BatchFunction needs one input and one output, {fn.name()!r} has {f.n_in()}, {f.n_out()}")
        self.name = fn.name()
        self.n_in = int(f.nnz_in(0))
        self.n_out = int(f.nnz_out(0))
        lines = ["def _f(XL, XH, N):", f"    YL = np.full((N, {self.n_out}), -np.inf)", "    YH = -YL"]
        lines += _straight_line(f, fn.name(), self.kind, _INTERVAL_SPELLING)
        self._f = _compiled(lines, f"<{self.kind} {self.name}>", _NAMESPACE)
        self.instructions = int(f.n_instructions())


# ---------------------------------------------------------------------------------------------
# Affine arithmetic: x = c + sum_k a_k eps_k + [-e, e], eps_k in [-1, 1] one per box coordinate
# ---------------------------------------------------------------------------------------------
#
# An affine form keeps the first-order dependence of every intermediate on the box's coordinates, so
# that cancelling terms (cos q1 (9.81 cos q0 + u) - ... minus cos q1 9.81 cos q0 - ...) cancel to first
# order instead of adding their widths, the dependency problem of the natural extension. Nonlinear
# operations add their remainder to e: a product the product of the radii, sin/cos half the squared
# radius (|f''| <= 1), 1/y and sqrt their min-range (Chebyshev-type) linearisation error. Every
# floating-point result adds ROUND * eps * (the sum of the magnitudes it was formed from) to e, a bound
# of the rounding error of the few correctly rounded operations that form each coefficient; e itself
# is accumulated with upward rounding.

_ROUND = 4.0 * _EPS
_TINY = 1e-300  # covers underflow of the rounding bound itself
Form = tuple[np.ndarray, np.ndarray, np.ndarray]  # c (N,), a (N, K), e (N,)


def _rad(x: Form) -> np.ndarray:
    return _up(np.sum(np.abs(x[1]), axis=1) + x[2]) * (1 + _ROUND)


def _range(x: Form) -> Pair:
    r = _rad(x)
    return _down(x[0] - r), _up(x[0] + r)


def _from_interval(lo: np.ndarray, hi: np.ndarray, k: int) -> Form:
    c = 0.5 * (lo + hi)
    e = _up(np.maximum(hi - c, c - lo))
    e = np.where(np.isfinite(e), e, _INF)
    c = np.where(np.isfinite(c), c, 0.0)
    return c, np.zeros((lo.shape[0], k)), e


def _err(*parts: np.ndarray | float) -> np.ndarray:
    total = np.asarray(parts[0], dtype=float)
    for p in parts[1:]:
        total = total + p
    return _up(total * (1 + _ROUND))


def _a_add(x: Form, y: Form) -> Form:
    c, a = x[0] + y[0], x[1] + y[1]
    mag = np.abs(c) + np.sum(np.abs(a), axis=1)
    return c, a, _err(x[2], y[2], _ROUND * mag, _TINY)


def _a_sub(x: Form, y: Form) -> Form:
    c, a = x[0] - y[0], x[1] - y[1]
    mag = np.abs(c) + np.sum(np.abs(a), axis=1)
    return c, a, _err(x[2], y[2], _ROUND * mag, _TINY)


def _a_neg(x: Form) -> Form:
    return -x[0], -x[1], x[2]


def _a_twice(x: Form) -> Form:
    return 2 * x[0], 2 * x[1], 2 * x[2]


def _a_scale(x: Form, s: np.ndarray, extra: np.ndarray) -> Form:
    """s * x + [-extra, extra] (s a double per box)."""
    c, a = s * x[0], s[:, None] * x[1]
    mag = np.abs(c) + np.sum(np.abs(a), axis=1)
    return c, a, _err(np.abs(s) * x[2], extra, _ROUND * mag, _TINY)


def _a_mul(x: Form, y: Form) -> Form:
    xc, xa, xe = x
    yc, ya, ye = y
    c = xc * yc
    a = xc[:, None] * ya + yc[:, None] * xa
    mag = np.abs(c) + np.sum(np.abs(a), axis=1)
    nonlin = _rad(x) * _rad(y)
    return c, a, _err(np.abs(xc) * ye, np.abs(yc) * xe, nonlin, 2 * _ROUND * mag, _TINY)


def _a_sq(x: Form) -> Form:
    xc, xa, xe = x
    r = _rad(x)
    r2 = _up(r * r)
    c = xc * xc + 0.5 * r2  # (X1 + Ex)^2 in [0, r^2]: centre r^2/2, radius r^2/2
    a = 2 * xc[:, None] * xa
    mag = np.abs(c) + np.sum(np.abs(a), axis=1)
    return c, a, _err(2 * np.abs(xc) * xe, 0.5 * r2, 2 * _ROUND * mag, _TINY)


def _a_linear(x: Form, alpha: np.ndarray, zeta: np.ndarray, delta: np.ndarray) -> Form:
    """alpha x + zeta + [-delta, delta]."""
    y = _a_scale(x, alpha, delta)
    c = y[0] + zeta
    return c, y[1], _err(y[2], _ROUND * np.abs(c), _TINY)


def _a_inv(x: Form) -> Form:
    lo, hi = _range(x)
    neg = hi < 0
    l_, h_ = np.where(neg, -hi, lo), np.where(neg, -lo, hi)  # 1/y on [l, h], l > 0 (mirrored if negative)
    ok = l_ > 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        l_, h_ = np.where(ok, l_, 1.0), np.where(ok, h_, 1.0)
        alpha = -1.0 / (h_ * h_)
        g_lo = _down(2.0 / h_) * (1 - _ROUND)  # g(y) = 1/y - alpha y decreases: [g(h), g(l)]
        g_hi = _up(1.0 / l_ + l_ / (h_ * h_)) * (1 + _ROUND)
    zeta, delta = 0.5 * (g_lo + g_hi), _up(0.5 * (g_hi - g_lo)) * (1 + _ROUND)
    sgn = np.where(neg, -1.0, 1.0)
    y = _a_linear(x, alpha, sgn * zeta, delta)  # for y < 0: 1/y = -(1/(-y)) = alpha y - zeta
    bad = ~ok | ~np.isfinite(y[2])
    return _unbounded_where(bad, y)


def _unbounded_where(bad: np.ndarray, y: Form) -> Form:
    if not bad.any():
        return y
    return np.where(bad, 0.0, y[0]), np.where(bad[:, None], 0.0, y[1]), np.where(bad, _INF, y[2])


def _a_div(x: Form, y: Form) -> Form:
    return _a_mul(x, _a_inv(y))


def _a_sqrt(x: Form) -> Form:
    lo, hi = _range(x)
    l_ = np.maximum(lo, 0.0)
    h_ = np.maximum(hi, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sh, sl = np.sqrt(h_), np.sqrt(l_)
        alpha = np.where(h_ > 0, 0.5 / sh, 0.0)  # g(y) = sqrt(y) - alpha y increases on [l, h]
        g_lo = _down(_down(sl) - _up(alpha * l_)) * (1 + np.sign(-1) * _ROUND)
        g_hi = _up(_up(sh) - _down(alpha * h_))
    g_lo = np.minimum(g_lo, g_hi)
    zeta, delta = 0.5 * (g_lo + g_hi), _up(0.5 * (g_hi - g_lo)) * (1 + _ROUND) + _TINY
    # the affine form may reach below 0 where sqrt is undefined; the true argument does not (it is the
    # function's own value), so the form is used on [max(lo, 0), hi] only: exact for lo >= 0
    return _unbounded_where(~np.isfinite(h_) | (hi < 0), _a_linear(x, alpha, zeta, delta))


def _a_trig(x: Form, f: Callable[[np.ndarray], np.ndarray], df: Callable[[np.ndarray], np.ndarray], interval) -> Form:
    xc = x[0]
    r = _rad(x)
    fc, dfc = f(xc), df(xc)
    k = x[1].shape[1]
    c = fc
    a = dfc[:, None] * x[1]
    mag = np.abs(c) + np.sum(np.abs(a), axis=1)
    # f(x) = f(c) + f'(c) (x - c) + R, |R| <= r^2 / 2 (|f''| <= 1); f, f' off by their libm error
    e = _err(
        np.abs(dfc) * x[2],
        _up(0.5 * _up(r * r)),
        TRANSCENDENTAL_ULPS * _EPS * (1 + r),
        _ROUND * mag,
        _TINY,
    )
    lo, hi = _range(x)
    il, ih = interval(lo, hi)
    plain = _from_interval(il, ih, k)
    worse = e >= plain[2]  # the remainder alone exceeds the whole range: keep only the range
    if worse.any():
        c = np.where(worse, plain[0], c)
        a = np.where(worse[:, None], 0.0, a)
        e = np.where(worse, plain[2], e)
    return c, a, e


def _a_sin(x: Form) -> Form:
    return _a_trig(x, np.sin, np.cos, _sin)


def _a_cos(x: Form) -> Form:
    return _a_trig(x, np.cos, lambda v: -np.sin(v), _cos)


def _a_via_interval(op: Callable[[np.ndarray, np.ndarray], Pair]) -> Callable[[Form], Form]:
    def g(x: Form) -> Form:
        lo, hi = _range(x)
        il, ih = op(lo, hi)
        bad = np.isnan(il) | np.isnan(ih)
        return _from_interval(np.where(bad, -_INF, il), np.where(bad, _INF, ih), x[1].shape[1])

    return g


def _a_via_interval2(
    op: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], Pair],
) -> Callable[[Form, Form], Form]:
    def g(x: Form, y: Form) -> Form:
        (xl, xh), (yl, yh) = _range(x), _range(y)
        il, ih = op(xl, xh, yl, yh)
        return _from_interval(il, ih, x[1].shape[1])

    return g


def _a_pow_int(x: Form, k: int) -> Form:
    if k == 0:
        return np.ones_like(x[0]), np.zeros_like(x[1]), np.zeros_like(x[0])
    if k < 0:
        return _a_inv(_a_pow_int(x, -k))
    if k == 1:
        return x
    if k % 2 == 0:
        return _a_pow_int(_a_sq(x), k // 2)
    return _a_mul(_a_pow_int(x, k - 1), x)


_A_NAMESPACE: dict[str, object] = {
    "ADD": _a_add,
    "SUB": _a_sub,
    "MUL": _a_mul,
    "DIV": _a_div,
    "NEG": _a_neg,
    "TWICE": _a_twice,
    "SQ": _a_sq,
    "SQRT": _a_sqrt,
    "SIN": _a_sin,
    "COS": _a_cos,
    "EXP": _a_via_interval(_monotone(np.exp)),
    "LOG": _a_via_interval(_monotone(np.log)),
    "TANH": _a_via_interval(_monotone(np.tanh)),
    "ATAN": _a_via_interval(_monotone(np.arctan)),
    "INV": _a_inv,
    "ABS": _a_via_interval(_fabs),
    "SIGN": _a_via_interval(_sign),
    "FMIN": _a_via_interval2(_fmin),
    "FMAX": _a_via_interval2(_fmax),
    "POWI": _a_pow_int,
    "RANGE": _range,
    "np": np,
}


_AFFINE_SPELLING = _Spelling(
    slot=lambda j: f"w{j}",
    input=lambda w, j: [f"    _a = ZA.copy(); _a[:, {j}] = R[:, {j}]", f"    {w} = (C[:, {j}], _a, ZE)"],
    output=lambda j, x: f"    YL[:, {j}], YH[:, {j}] = RANGE({x})",
    const=lambda w, v: f"    {w} = (np.full(N, {v!r}), ZA, ZE)",
)
"""Affine forms: a work slot is the form w<j> = (centre, noise coefficients, error)."""


class AffineBatchFunction(_StraightLineBatch):
    """Like ``BatchFunction`` but in affine arithmetic (one noise symbol per box coordinate): the
    enclosure of each output is the range of its affine form, intersected with nothing else here
    (``ScalarBoxes`` intersects it with the interval forms)."""

    kind = "affine batch"

    def __init__(self, fn: ca.Function) -> None:
        f = _as_sx(fn)
        if f.n_in() != 1 or f.n_out() != 1:
            raise ValueError(
                f"AffineBatchFunction needs one input and one output, {fn.name()!r} has {f.n_in()}, {f.n_out()}"
            )
        self.name = fn.name()
        self.n_in = int(f.nnz_in(0))
        self.n_out = int(f.nnz_out(0))
        lines = [
            "def _f(XL, XH, N):",
            f"    YL = np.full((N, {self.n_out}), -np.inf)",
            "    YH = -YL",
            "    C = 0.5 * (XL + XH)",
            "    R = np.nextafter(np.maximum(XH - C, C - XL), np.inf)",
            f"    ZA = np.zeros((N, {self.n_in}))",
            "    ZE = np.zeros(N)",
        ]
        lines += _straight_line(f, fn.name(), self.kind, _AFFINE_SPELLING)
        self._f = _compiled(lines, f"<{self.kind} {self.name}>", _A_NAMESPACE)


class ScalarBoxes:
    """A scalar SX function f(x) with its gradient g and Hessian H, evaluated on batches of boxes.

    ``evaluate(lo, hi)`` returns, per box X with midpoint c and radii r, the intersection of three
    enclosures of f over X:

    - the natural extension f(X), intersected with the range of f's affine form (affine arithmetic,
      ``AffineBatchFunction``);
    - the centred (mean-value) form f(c) + g(X) (X - c);
    - the second-order form f(c) + g(c) (x - c) + 1/2 (x - c)^T H(X) (x - c) (Taylor's theorem with
      the Lagrange remainder), bounded above by f(c) + sum_k |g_k(c)| r_k + 1/2 sum_k max(0, H_kk) r_k^2
      + sum_{j<k} |H_jk| r_j r_k (and below likewise). Its first-order part uses the gradient at the
      point c, so it does not suffer the dependency blow-up of g(X); near an extremum, where H is
      definite, the diagonal terms vanish and the bound is close to the value at the best corner of
      the linear part.

    It also returns the enclosure of f at c (the probe) and of g over X (for monotonicity and the
    split direction). The affine form is computed for f only unless ``affine_all`` (then also for g and
    H); the second-order form only with ``second_order=True``. Off by default: on the two-link arm's
    suprema the Hessian costs about as much per box as it saves in boxes (benchmarks/README.md).
    """

    def __init__(self, fn: ca.Function, second_order: bool = False, affine_all: bool = False) -> None:
        f = _as_sx(fn)
        if f.n_in() != 1 or f.nnz_out(0) != 1:
            raise ValueError(f"ScalarBoxes needs a scalar function of one vector input, {fn.name()!r} is not")
        x = ca.SX.sym("x", f.nnz_in(0))
        y = f(x)
        self.name = fn.name()
        self.n = int(x.shape[0])
        self.second_order = second_order
        if second_order:
            H, g = ca.hessian(y, x)
            iu = np.triu_indices(self.n)
            self._iu = iu
            h = ca.vertcat(*[H[int(a), int(b)] for a, b in zip(*iu)])
            outs = ca.vertcat(y, g, h)
        else:
            g = ca.gradient(y, x)
            outs = ca.vertcat(y, g)
        box_fn = ca.Function(f"{self.name}_box", [x], [ca.densify(outs)])
        self._natural = BatchFunction(box_fn)
        self._affine = AffineBatchFunction(box_fn if affine_all else ca.Function(f"{self.name}_val", [x], [y]))
        self.point = BatchFunction(ca.Function(f"{self.name}_pt", [x], [ca.densify(ca.vertcat(y, g))]))

    def box(self, lo: np.ndarray, hi: np.ndarray) -> Pair:
        """f, g and H (upper triangle) over the boxes: natural extension intersected with affine arithmetic."""
        nl, nh = self._natural(lo, hi)
        al, ah = self._affine(lo, hi)
        k = al.shape[1]
        nl[:, :k], nh[:, :k] = np.maximum(nl[:, :k], al), np.minimum(nh[:, :k], ah)
        return nl, nh

    def evaluate(self, lo: np.ndarray, hi: np.ndarray) -> tuple[Pair, Pair, Pair]:
        """((f_lo, f_hi) over each box, (fc_lo, fc_hi) at its midpoint, (g_lo, g_hi) of the gradient)."""
        n = self.n
        yl, yh = self.box(lo, hi)
        c = 0.5 * (lo + hi)
        cl, ch = self.point(c, c)
        fcl, fch = cl[:, 0], ch[:, 0]
        gl, gh = yl[:, 1 : n + 1], yh[:, 1 : n + 1]
        # centred form: f(c) + sum_k g_k(X) (X_k - c_k), each product and sum rounded outward
        dl, dh = _down(lo - c), _up(hi - c)
        pl, ph = _mul(gl, gh, dl, dh)
        zero = hi - lo == 0  # a degenerate coordinate contributes nothing (even with an unbounded gradient)
        pl, ph = np.where(zero, 0.0, pl), np.where(zero, 0.0, ph)
        sl, sh = fcl.copy(), fch.copy()
        for k in range(n):
            sl, sh = _add(sl, sh, pl[:, k], ph[:, k])
        f_lo = np.maximum(yl[:, 0], np.where(np.isnan(sl), -_INF, sl))
        f_hi = np.minimum(yh[:, 0], np.where(np.isnan(sh), _INF, sh))
        if self.second_order:
            r = np.where(zero, 0.0, np.maximum(dh, -dl))  # radii, rounded up
            gc = np.maximum(np.abs(cl[:, 1 : n + 1]), np.abs(ch[:, 1 : n + 1]))
            lin = np.zeros(lo.shape[0])
            with np.errstate(invalid="ignore"):  # inf * 0: NaN, which becomes an unbounded bound below
                for k in range(n):
                    lin = _up(lin + _up(gc[:, k] * r[:, k]))
            quad_up = np.zeros(lo.shape[0])  # sup of the remainder (>= 0 by construction)
            quad_dn = np.zeros(lo.shape[0])  # -inf of the remainder (>= 0)
            for col, (a, b) in enumerate(zip(*self._iu)):
                hl, hh = yl[:, n + 1 + col], yh[:, n + 1 + col]
                rr = _up(r[:, a] * r[:, b])
                rr = np.where(rr == 0, 0.0, rr)
                if a == b:
                    quad_up = _up(quad_up + np.where(rr > 0, _up(0.5 * np.maximum(hh, 0.0) * rr), 0.0))
                    quad_dn = _up(quad_dn + np.where(rr > 0, _up(0.5 * np.maximum(-hl, 0.0) * rr), 0.0))
                else:
                    mag = np.where(rr > 0, _up(np.maximum(np.abs(hl), np.abs(hh)) * rr), 0.0)
                    quad_up = _up(quad_up + mag)
                    quad_dn = _up(quad_dn + mag)
            with np.errstate(invalid="ignore"):
                t_hi = _up(_up(fch + lin) + quad_up)
                t_lo = _down(_down(fcl - lin) - quad_dn)
            f_hi = np.minimum(f_hi, np.where(np.isnan(t_hi), _INF, t_hi))
            f_lo = np.maximum(f_lo, np.where(np.isnan(t_lo), -_INF, t_lo))
        return (f_lo, f_hi), (fcl, fch), (gl, gh)


__all__ = ["AffineBatchFunction", "BatchFunction", "ScalarBoxes", "TRANSCENDENTAL_ULPS"]
