"""An exact zero test for CasADi SX expressions.

Every entry is expanded into a rational function with exact rational coefficients, sin(.) and
cos(.) of one argument treated as atoms related by sin^2 + cos^2 = 1. CasADi's own
``simplify`` cannot cancel M M^-1 for n >= 2 nor the symmetric part of D_dot - 2B, so
identities the toolkit proves (skew-symmetry, the Lyapunov design of (11)) go through here.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca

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
        divide = lambda p: {
            tuple((a, e - shift.get(a, 0)) for a, e in m if e - shift.get(a, 0)): x for m, x in p.items()
        }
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
