"""Interval evaluation of CasADi functions on boxes, with outward rounding (python-flint ``arb``).

Why ``arb``: python-flint's ``arb`` is FLINT/Arb's ball arithmetic (a midpoint and a radius, every
operation rounded so that the ball contains the exact result), maintained, a PyPI wheel that needs
no C toolchain, and its 53-bit balls carry rigorous radii for every operation the toolkit's functions
use. codac was not tried (its contractors and tubes are not needed here), nor emitting C with an
interval type (it would need a correctly rounded interval library in C). The measurement behind it
is in benchmarks/README.md ("Certified verification"): ur5's 321-instruction M(q)
evaluates at a point in 0.2-0.4 ms and over a box (natural extension, its 933-instruction Jacobian
and the centred form) in 1.1-2.3 ms on the shared 2-core machine, so a branch-and-bound of a few
thousand boxes runs in seconds in Python. (What limits the 5-7-joint arms is the number of boxes,
not this cost: see the README.)

How: the SX algorithm of a function (MX functions are expanded to SX first) is translated once
into straight-line Python that applies each operation (``OP_ADD``, ``OP_MUL``, ``OP_SIN``, ...) to
``arb`` balls; an unsupported operation raises ``UnsupportedOperation`` naming it. Two enclosures
of f over a box X are formed and intersected:

- the natural extension f(X) (each operation on balls);
- the centred (mean-value) form f(c) + J(X) (X - c), c the box centre and J CasADi's exact Jacobian
  evaluated on X, whose overestimation shrinks quadratically with the width of X.

sin and cos are enclosed from their end points and the extrema inside the interval (Arb's own
ball sine uses |sin'| <= 1 and returns [-1, 1] for a ball of radius 0.5).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb

log = logging.getLogger(__name__)


class UnsupportedOperation(ValueError):
    """A CasADi operation without an interval extension here."""


TWO_PI = 2.0 * math.pi


def point(x: float) -> arb:
    """The exact ball of a double."""
    return arb(float(x))


def hull(lo: float, hi: float) -> arb:
    """A ball containing [lo, hi] (end points exact, radius rounded up)."""
    if not (lo <= hi):
        raise ValueError(f"interval [{lo!r}, {hi!r}] has lower > upper (or NaN); give lo <= hi")
    if lo == hi:
        return arb(float(lo))
    return arb(float(lo)).union(arb(float(hi)))


def lower(x: arb) -> float:
    """A double <= every point of the ball x (rounded down, one ulp of slack)."""
    if not x.is_finite():
        return -math.inf
    return float(np.nextafter(float(x.lower()), -np.inf))


def upper(x: arb) -> float:
    """A double >= every point of the ball x (rounded up, one ulp of slack)."""
    if not x.is_finite():
        return math.inf
    return float(np.nextafter(float(x.upper()), np.inf))


def _contains_period_point(lo: float, hi: float, phase: float) -> bool:
    """Whether phase + 2 k pi lies in [lo, hi] for some integer k (errs towards yes)."""
    k_lo = math.ceil((lo - phase) / TWO_PI - 1e-9)
    k_hi = math.floor((hi - phase) / TWO_PI + 1e-9)
    return k_lo <= k_hi


def _trig(x: arb, f: Callable[[arb], arb], phase_max: float, phase_min: float) -> arb:
    if not x.is_finite():
        return hull(-1.0, 1.0)
    a, b = x.lower(), x.upper()
    lo, hi = float(a), float(b)
    if hi - lo >= TWO_PI:
        return hull(-1.0, 1.0)
    out = f(a).union(f(b))
    if _contains_period_point(lo, hi, phase_max):
        out = out.union(arb(1))
    if _contains_period_point(lo, hi, phase_min):
        out = out.union(arb(-1))
    return out


def i_sin(x: arb) -> arb:
    """sin on a ball: end points and the extrema +-1 that lie inside."""
    return _trig(x, lambda y: y.sin(), math.pi / 2, -math.pi / 2)


def i_cos(x: arb) -> arb:
    """cos on a ball: end points and the extrema +-1 that lie inside."""
    return _trig(x, lambda y: y.cos(), 0.0, math.pi)


def i_sq(x: arb) -> arb:
    """x^2, non-negative (tighter than x * x for a ball around 0)."""
    lo, hi = arb(x.abs_lower()), arb(x.abs_upper())
    return lo * lo if lo == hi else (lo * lo).union(hi * hi)


def i_abs(x: arb) -> arb:
    """|x|."""
    return arb(x.abs_lower()).union(arb(x.abs_upper()))


def i_sqrt(x: arb) -> arb:
    """sqrt on a ball; the part below 0 is an error unless the ball only grazes 0."""
    if x.upper() < 0:
        raise ValueError(f"sqrt of the negative interval {x}")
    if x.lower() < 0:  # the true argument is >= 0 (e.g. a sum of squares): sqrt of [0, upper]
        return arb(0).union(arb(upper(x)).sqrt())
    return x.sqrt()


def i_pow(x: arb, y: arb) -> arb:
    """x^y; integer exponents by repeated products, others by exp(y log x) for x > 0."""
    if y.is_exact() and y.is_integer():
        k = int(y.unique_fmpz())  # type: ignore[arg-type]  # not None: y is an exact integer (checked above)
        if k == 2:
            return i_sq(x)
        if k >= 0:
            return x**k
        return 1 / (x ** (-k))
    return (y * x.log()).exp()


# SX operation code -> (arity, expression template of the straight-line code)
_BINARY = {
    ca.OP_ADD: "{0} + {1}",
    ca.OP_SUB: "{0} - {1}",
    ca.OP_MUL: "{0} * {1}",
    ca.OP_DIV: "{0} / {1}",
    ca.OP_POW: "POW({0}, {1})",
    ca.OP_CONSTPOW: "POW({0}, {1})",
    ca.OP_FMIN: "{0}.min({1})",
    ca.OP_FMAX: "{0}.max({1})",
    ca.OP_ATAN2: "{0}.atan2({1})",
}
_UNARY = {
    ca.OP_NEG: "-{0}",
    ca.OP_TWICE: "{0} + {0}",
    ca.OP_SQ: "SQ({0})",
    ca.OP_SQRT: "SQRT({0})",
    ca.OP_SIN: "SIN({0})",
    ca.OP_COS: "COS({0})",
    ca.OP_TAN: "{0}.tan()",
    ca.OP_EXP: "{0}.exp()",
    ca.OP_LOG: "{0}.log()",
    ca.OP_INV: "1 / {0}",
    ca.OP_FABS: "ABS({0})",
    ca.OP_ATAN: "{0}.atan()",
    ca.OP_TANH: "{0}.tanh()",
    ca.OP_ASSIGN: "{0}",
}
_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
_NAMESPACE = {"SIN": i_sin, "COS": i_cos, "SQ": i_sq, "SQRT": i_sqrt, "POW": i_pow, "ABS": i_abs, "arb": arb}


def _as_sx(fn: ca.Function) -> ca.Function:
    if fn.has_free():
        raise ValueError(f"function {fn.name()!r} has free symbols {fn.get_free()}; make them inputs")
    return fn if fn.is_a("SXFunction") else fn.expand()


def compile_arb(fn: ca.Function) -> Callable[[Sequence[arb]], list[arb]]:
    """Straight-line Python evaluating a one-input SX function on arb balls.

    The returned callable takes the input's nonzeros (a sequence of ``arb``) and returns the
    output's nonzeros. Raises ``UnsupportedOperation`` naming the first operation without an
    interval extension.
    """
    f = _as_sx(fn)
    if f.n_in() != 1 or f.n_out() != 1:
        raise ValueError(f"compile_arb needs one input and one output, {fn.name()!r} has {f.n_in()}, {f.n_out()}")
    lines = ["def _f(X):", f"    Y = [ZERO] * {f.nnz_out(0)}"]
    consts: dict[str, arb] = {"ZERO": arb(0)}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i, o = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            lines.append(f"    w{o[0]} = X[{i[1]}]")
        elif op == ca.OP_OUTPUT:
            lines.append(f"    Y[{o[1]}] = w{i[0]}")
        elif op == ca.OP_CONST:
            name = f"C{k}"
            consts[name] = arb(float(f.instruction_constant(k)))
            lines.append(f"    w{o[0]} = {name}")
        elif op in _BINARY:
            lines.append(f"    w{o[0]} = " + _BINARY[op].format(f"w{i[0]}", f"w{i[1]}"))
        elif op in _UNARY:
            lines.append(f"    w{o[0]} = " + _UNARY[op].format(f"w{i[0]}"))
        else:
            raise UnsupportedOperation(
                f"{fn.name()!r}: operation {_NAMES.get(op, op)} (instruction {k}) has no interval extension "
                f"in controllers.intervals; supported: {sorted(_NAMES[c] for c in (*_BINARY, *_UNARY))}"
            )
    lines.append("    return Y")
    scope = dict(_NAMESPACE, **consts)
    exec(compile("\n".join(lines), f"<interval {fn.name()}>", "exec"), scope)
    return scope["_f"]  # type: ignore[return-value]


@dataclass(frozen=True)
class Enclosure:
    """Entry-wise enclosure [lower, upper] of a function's outputs over a box (doubles, rounded outward)."""

    lower: np.ndarray
    upper: np.ndarray

    @property
    def width(self) -> np.ndarray:
        """upper - lower."""
        return self.upper - self.lower

    def contains(self, values: np.ndarray) -> np.ndarray:
        """Whether lower <= values <= upper, entry-wise (values broadcast against the enclosure)."""
        return (self.lower <= values) & (values <= self.upper)


@dataclass(frozen=True, eq=False)
class Linearisation:
    """y(c) (balls), the Jacobian J(c) at the box centre (balls, by ``pattern`` (row, col)), the
    offsets hi - c and lo - c of the box's faces (balls) and the remainder balls e of
    ``IntervalFunction.linearisation``."""

    yc: list
    pattern: tuple[tuple[int, int], ...]
    Jc: list
    up: list
    down: list
    remainder: list

    def at_offset(self, signs: Sequence[int]) -> list[arb]:
        """y(c) + J(c) (v - c) at the corner v with v_j = hi_j (s_j = +1) or lo_j (s_j = -1), as balls."""
        out = list(self.yc)
        for (r, col), Jv in zip(self.pattern, self.Jc):
            out[r] = out[r] + Jv * (self.up[col] if signs[col] > 0 else self.down[col])
        return out


class IntervalFunction:
    """Interval extension of a CasADi function of one or more inputs.

    The inputs are concatenated into one vector x (each input dense, column-major); the outputs
    into one vector y likewise, so an n x n output ``k`` is ``y[offset[k]: offset[k] + n*n]``
    reshaped in Fortran order. ``balls(lo, hi)`` returns the arb enclosures of y over the box
    lo <= x <= hi (natural extension intersected with the centred form), ``enclose`` the same as
    doubles.
    """

    def __init__(self, fn: ca.Function, centred: bool = True) -> None:
        f = _as_sx(fn)
        ins = [ca.SX.sym(f.name_in(k), f.size_in(k)) for k in range(f.n_in())]
        x = ca.vertcat(*[ca.vec(s) for s in ins])
        outs = f.call(ins)
        y = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
        self.name = fn.name()
        self.n_x = int(x.shape[0])
        self.n_y = int(y.shape[0])
        self.output_shapes = tuple((f.size1_out(k), f.size2_out(k)) for k in range(f.n_out()))
        offsets = np.cumsum([0] + [r * c for r, c in self.output_shapes])
        self.output_offsets = tuple(int(o) for o in offsets[:-1])
        self.centred = centred
        self._y = compile_arb(ca.Function(f"{self.name}_y", [x], [ca.densify(y)]))
        self._numeric = ca.Function(f"{self.name}_num", [x], [ca.densify(y)])
        if centred:
            J = ca.jacobian(y, x)
            rows, cols = J.sparsity().get_triplet()
            self._jac_rows = np.asarray(rows, dtype=int)
            self._jac_cols = np.asarray(cols, dtype=int)
            self._J = compile_arb(ca.Function(f"{self.name}_jac", [x], [J]))
        self.evaluations = 0

    def point_balls(self, x: np.ndarray) -> list[arb]:
        """Thin enclosures of y at one point (doubles, exact as balls)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        self._check(x.size)
        self.evaluations += 1
        return self._y([arb(float(v)) for v in x])

    def balls(self, lo: np.ndarray, hi: np.ndarray) -> list[arb]:
        """Enclosures of y over the box [lo, hi]: natural extension, intersected with the centred form."""
        lo = np.asarray(lo, dtype=float).reshape(-1)
        hi = np.asarray(hi, dtype=float).reshape(-1)
        self._check(lo.size)
        self._check(hi.size)
        X = [hull(a, b) for a, b in zip(lo, hi)]
        self.evaluations += 1
        natural = self._y(X)
        if not self.centred or np.all(lo == hi):
            return natural
        c = 0.5 * (lo + hi)
        c = np.where(np.isfinite(c), c, 0.0)
        yc = self._y([arb(float(v)) for v in c])
        J = self._J(X)
        dx = [Xi - arb(float(ci)) for Xi, ci in zip(X, c)]
        centred = list(yc)
        for r, col, Jv in zip(self._jac_rows, self._jac_cols, J):
            centred[r] = centred[r] + Jv * dx[col]
        out = []
        for a, b in zip(natural, centred):
            if not b.is_finite():  # e.g. the Jacobian of sqrt at 0: the centred form says nothing
                out.append(a)
                continue
            both = a.intersection(b) if a.overlaps(b) else None
            if both is None:  # cannot happen for sound enclosures: keep the natural one and say so
                log.error("interval %s: natural %s and centred %s enclosures are disjoint", self.name, a, b)
                both = a
            out.append(both)
        return out

    def linearisation(self, lo: np.ndarray, hi: np.ndarray) -> Linearisation:
        """y(x) = y(c) + J(c) (x - c) + e(x) on the box, with balls ``e`` enclosing the remainder
        e(x) = (J(xi) - J(c)) (x - c) for every x of the box (second order in the width)."""
        if not self.centred:
            raise ValueError(f"interval {self.name}: a linearisation needs centred=True")
        lo = np.asarray(lo, dtype=float).reshape(-1)
        hi = np.asarray(hi, dtype=float).reshape(-1)
        self._check(lo.size)
        c = 0.5 * (lo + hi)
        ca_ = [arb(float(v)) for v in c]
        X = [hull(a, b) for a, b in zip(lo, hi)]
        self.evaluations += 1
        yc = self._y(ca_)
        Jc = self._J(ca_)
        JX = self._J(X)
        dx = [Xi - ci for Xi, ci in zip(X, ca_)]
        e = [arb(0)] * self.n_y
        for r, col, a, b in zip(self._jac_rows, self._jac_cols, JX, Jc):
            e[r] = e[r] + (a - b) * dx[col]
        up = [arb(float(b)) - ci for b, ci in zip(hi, ca_)]  # hi - c and lo - c, each exact up to a ball:
        down = [arb(float(a)) - ci for a, ci in zip(lo, ca_)]  # the corners are the box's own, not 2c - hi
        return Linearisation(yc, tuple(zip(self._jac_rows.tolist(), self._jac_cols.tolist())), Jc, up, down, e)

    def smear(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """sum over outputs of sup |dy_i/dx_k| (hi_k - lo_k) per coordinate k (the split heuristic)."""
        if not self.centred:
            return np.asarray(hi, float) - np.asarray(lo, float)
        X = [hull(a, b) for a, b in zip(np.asarray(lo, float), np.asarray(hi, float))]
        out = np.zeros(self.n_x)
        for col, Jv in zip(self._jac_cols, self._J(X)):
            out[col] += upper(arb(Jv.abs_upper())) if Jv.is_finite() else math.inf
        return out * (np.asarray(hi, float) - np.asarray(lo, float))

    def enclose(self, lo: np.ndarray, hi: np.ndarray) -> Enclosure:
        """``balls`` as doubles rounded outward."""
        b = self.balls(lo, hi)
        return Enclosure(np.array([lower(v) for v in b]), np.array([upper(v) for v in b]))

    def matrix(self, balls: Sequence[arb], output: int = 0) -> list[list[arb]]:
        """Output ``output`` of a ``balls`` result as a list of rows of arb."""
        r, c = self.output_shapes[output]
        off = self.output_offsets[output]
        return [[balls[off + i + j * r] for j in range(c)] for i in range(r)]

    def numeric(self, x: np.ndarray) -> np.ndarray:
        """Float evaluation of y at a point (for sanity checks; not rigorous)."""
        return np.asarray(self._numeric(np.asarray(x, float))).ravel()

    def _check(self, size: int) -> None:
        if size != self.n_x:
            raise ValueError(f"interval {self.name}: box has {size} coordinates, the function takes {self.n_x}")


__all__ = [
    "Enclosure",
    "IntervalFunction",
    "UnsupportedOperation",
    "compile_arb",
    "hull",
    "i_cos",
    "i_sin",
    "lower",
    "point",
    "upper",
]
