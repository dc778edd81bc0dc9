"""Certified bounds for the Lyapunov design (11)-(12) and the conditions (13), (19), (25).

Every number here is an enclosure [lower, upper] from interval arithmetic with outward rounding
(``controllers.intervals``) refined by branch-and-bound (``controllers.branch_bound``) over the
set the quantity is defined on: the joint box (``robot.position_limits()``: the URDF or catalogue
limits, [-pi, pi] for continuous joints), the reference's time interval [0, T], and unit
directions where a norm needs them.

Eigenvalues of a symmetric interval matrix
------------------------------------------
For a family of symmetric matrices A with |A - A_c| <= R entry-wise (A_c a double matrix, R >= 0)
Weyl's inequality gives |lambda_k(A) - lambda_k(A_c)| <= ||A - A_c||_2 <= ||R||_2 <=
min(||R||_F, sqrt(||R||_1 ||R||_inf)). lambda_min(A_c) itself is enclosed by
[l, x^T A_c x / x^T x]: x the computed eigenvector (Rayleigh quotient in ball arithmetic), l a
shift for which the Cholesky factorisation of A_c - l I succeeds in ball arithmetic (every pivot
a ball > 0, which proves positive definiteness). Spectral norms go through the Gram matrix
A^T A the same way (lambda_p and lambda_q). The range of M's own eigenvalues and of the
generalised ones of (M, K_N Gamma) (``eigen_range`` without a transform, with or without a metric)
is proved level by level on batches of boxes instead (``controllers.definite``: M(q) - t K > 0 and
t K - M(q) > 0 by interval Cholesky, K = I or K_N Gamma), through the robot's structure where it
applies (``controllers.articulated``).

Positivity of P and Q for every q: reduction to generalised eigenvalues
-----------------------------------------------------------------------
With M = D(q) + J and K = K_N Gamma (diagonal, positive), P after (11) is
P = [[M, -M/gamma, (kappa/gamma) M], [-M/gamma, K, 0], [(kappa/gamma) M, 0, kappa gamma^2 K]]
and Q = 1/2 (P A + A^T P) of (11)-(12), recomputed (the printed Q21 = -M/gamma is -M),
Q = [[(gamma - kappa/gamma) M, -M, 0], [-M, gamma K, 0], [0, 0, kappa^2 gamma K]].
Let S = K^-1/2 M K^-1/2; its eigenvalues s are the generalised eigenvalues of (M, K_N Gamma).

- P: the lower-right block diag(K, kappa gamma^2 K) is positive definite, so P > 0 iff its Schur
  complement M - (1/gamma^2) M K^-1 M - (kappa^2/gamma^2) M (kappa gamma^2 K)^-1 M
  = M - c_P M K^-1 M = K^1/2 (S - c_P S^2) K^1/2 > 0, c_P = 1/gamma^2 + kappa/gamma^4, i.e.
  s (1 - c_P s) > 0 for every eigenvalue s > 0 of S: lambda_max(S) < gamma^4 / (gamma^2 + kappa).
- Q: the block kappa^2 gamma K is positive definite and decouples; of the upper 2 x 2 block,
  gamma K > 0 and its Schur complement (gamma - kappa/gamma) M - (1/gamma) M K^-1 M
  = K^1/2 ((gamma - kappa/gamma) S - S^2/gamma) K^1/2 > 0 iff s < gamma^2 - kappa for every s:
  lambda_max(S) < gamma^2 - kappa.

So P > 0 and Q > 0 for every q of the box iff s_bar = sup_q lambda_max(S(q)) < gamma^2 - kappa
(the bound of P is larger by kappa^2 / (gamma^2 + kappa)): Q binds, gamma_min = sqrt(kappa + s_bar),
and P alone needs gamma^2 > (s_bar + sqrt(s_bar^2 + 4 kappa s_bar)) / 2. lambda_p and lambda_q of (12)
(the infima of lambda_min(P) and of lambda_min(Q)/gamma) are not functions of S alone unless K is a
multiple of I, so they are enclosed by branch-and-bound on the 3n x 3n matrices themselves.

The admissible region of (13), (19), (25)
-----------------------------------------
Each condition reads gamma lambda_q > 3 ||B_d|| + mu + 2 vartheta (sup ||qd'|| + sqrt(2 V / lambda_p))
(mu = 0 and V = L_a for (13); mu of (19); mu_1 of (25), V of (33) / (40)). With the margin
m = gamma lambda_q - 3 ||B_d|| - mu - 2 vartheta sup ||qd'||, it holds for some initial state iff
m > 0, and then exactly for V(0) < V_max = lambda_p m^2 / (8 vartheta^2) (V_max = inf if vartheta = 0).
The certified level uses the certified lower ends of lambda_p, lambda_q and the certified upper
ends of the suprema, so it is a lower bound of the true level.

What the certificate covers: the bounds the paper's Theorems 1 and 2 use, for the recomputed Q (the
Q21 erratum) and the given robot model, at t = 0 along the reference on [0, T]. It does not repair
the proofs' other gaps that ``rled verify`` reports: x^T P C = z^T K_N (not z^T), so the adaptation (8)
cancels the parameter term only with the K_N-weighted L_a; and ||Phi_a_dot|| <= varrho ||q'|| fails at
q' = 0, so varrho bounds only the part of Phi_a_dot proportional to q'.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb

from ..robot_models import Dynamics
from . import branch_bound as bb
from .articulated import folded_lambda_max, freed_lambda_min
from .definite import MatrixBoxes, decide_below, extremal_eigen
from .intervals import IntervalFunction, UnsupportedOperation, lower, upper
from .reference import Reference

log = logging.getLogger(__name__)

ArbMatrix = list[list[arb]]
Progress = Callable[[int], None]

# ---------------------------------------------------------------------------------------------
# Certified linear algebra on small dense matrices of balls
# ---------------------------------------------------------------------------------------------


def _a(x: float) -> arb:
    return arb(float(x))


def cholesky_positive(A: ArbMatrix) -> bool:
    """True if every matrix in the ball matrix A is positive definite: Cholesky in ball arithmetic
    with every pivot a ball > 0 (False means not proved, not disproved)."""
    n = len(A)
    L: list[list[arb]] = [[arb(0)] * n for _ in range(n)]
    for j in range(n):
        s = A[j][j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        if not s > 0:
            return False
        d = s.sqrt()
        L[j][j] = d
        for i in range(j + 1, n):
            t = A[i][j]
            for k in range(j):
                t = t - L[i][k] * L[j][k]
            L[i][j] = t / d
    return True


def _shifted(Ac: np.ndarray, shift: float) -> ArbMatrix:
    n = Ac.shape[0]
    return [[_a(Ac[i, j]) - (_a(shift) if i == j else 0) for j in range(n)] for i in range(n)]


def _gershgorin_min(Ac: np.ndarray) -> float:
    n = Ac.shape[0]
    best = math.inf
    for i in range(n):
        s = _a(Ac[i, i])
        for j in range(n):
            if j != i:
                s = s - abs(_a(Ac[i, j]))
        best = min(best, lower(s))
    return best


def eig_min_point(Ac: np.ndarray) -> tuple[float, float]:
    """Enclosure [l, u] of lambda_min of the exact symmetric double matrix Ac."""
    Ac = np.asarray(Ac, dtype=float)
    n = Ac.shape[0]
    w, V = np.linalg.eigh(Ac)
    x = V[:, 0]
    xa = [_a(v) for v in x]
    num = arb(0)
    for i in range(n):
        row = arb(0)
        for j in range(n):
            row = row + _a(Ac[i, j]) * xa[j]
        num = num + xa[i] * row
    den = sum((v * v for v in xa), arb(0))
    u = upper(num / den)
    scale = max(1.0, float(np.max(np.abs(w))))
    delta = 8.0 * n * np.finfo(float).eps * scale
    for _ in range(8):
        shift = float(w[0] - delta)
        if cholesky_positive(_shifted(Ac, shift)):
            return shift, max(u, shift)
        delta *= 16.0
    g = _gershgorin_min(Ac)
    return g, max(u, g)


def symmetric_centre(A: ArbMatrix) -> tuple[np.ndarray, float]:
    """(A_c, r): a symmetric double matrix and an upper bound r of ||A - A_c||_2 over every symmetric
    matrix whose entries lie in the balls of A."""
    n = len(A)
    Ac = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            m = 0.5 * (float(A[i][j].mid()) + float(A[j][i].mid()))
            Ac[i, j] = Ac[j, i] = m
    R = [[arb(0)] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            d = A[i][j] - _a(Ac[i, j])
            R[i][j] = arb(max(upper(d), -lower(d), 0.0))
    return Ac, _radius_norm(R)


def _radius_norm(R: ArbMatrix) -> float:
    """Upper bound of ||E||_2 for every E with |E| <= R: min(||R||_F, sqrt(||R||_1 ||R||_inf))."""
    rows, cols = len(R), len(R[0])
    fro = arb(0)
    for row in R:
        for v in row:
            fro = fro + v * v
    r_inf = max(upper(sum(row, arb(0))) for row in R)
    r_one = max(upper(sum((R[i][j] for i in range(rows)), arb(0))) for j in range(cols))
    return min(upper(fro.sqrt()), upper((_a(r_inf) * _a(r_one)).sqrt()))


def _gershgorin_positive(B: ArbMatrix) -> bool:
    """Every member of the ball matrix B strictly diagonally dominant with a positive diagonal (so
    positive definite when symmetric)."""
    n = len(B)
    for i in range(n):
        s = B[i][i]
        for j in range(n):
            if j != i:
                s = s - arb(B[i][j].abs_upper())
        if not s > 0:
            return False
    return True


def _congruence_bounds(A: ArbMatrix, Ac: np.ndarray) -> tuple[float, float]:
    """(lower bound of lambda_min, upper bound of lambda_max) over the family A by Gershgorin after
    an approximate diagonalisation: with V the computed eigenvectors of A_c, A - l I > 0 iff
    V^T (A - l I) V = B - l G > 0 (V nonsingular: G = V^T V diagonally dominant), and B - l G is
    positive definite when strictly diagonally dominant with a positive diagonal. Each row then
    carries only its own eigenvector's perturbations, so the bound of a small eigenvalue is not
    spoiled by the large entries (unlike Weyl's ||A - A_c||). -inf / inf when the test fails."""
    n = len(A)
    _, V = np.linalg.eigh(Ac)
    Va = [[_a(V[i, j]) for j in range(n)] for i in range(n)]
    AV = [[sum((A[i][k] * Va[k][j] for k in range(n)), arb(0)) for j in range(n)] for i in range(n)]
    B = [[sum((Va[k][i] * AV[k][j] for k in range(n)), arb(0)) for j in range(n)] for i in range(n)]
    G = [[sum((Va[k][i] * Va[k][j] for k in range(n)), arb(0)) for j in range(n)] for i in range(n)]
    if not _gershgorin_positive(G):
        return -math.inf, math.inf

    def off(M: ArbMatrix, i: int) -> arb:
        return sum((arb(M[i][j].abs_upper()) for j in range(n) if j != i), arb(0))

    lo_guess = min(lower(B[i][i] - off(B, i)) for i in range(n))
    hi_guess = max(upper(B[i][i] + off(B, i)) for i in range(n))
    out = [-math.inf, math.inf]
    for k, (guess, sign) in enumerate(((lo_guess, 1), (hi_guess, -1))):
        slack = 1e-12 * max(1.0, abs(guess))
        for _ in range(3):
            ell = guess - sign * slack
            C_ = [[sign * (B[i][j] - _a(ell) * G[i][j]) for j in range(n)] for i in range(n)]
            if _gershgorin_positive(C_):
                out[k] = ell
                break
            slack *= 1e3
    return out[0], out[1]


def eig_range_family(A: ArbMatrix) -> tuple[float, float, float, float]:
    """For the symmetric ball matrix A: (lower bound of lambda_min over the family,
    upper bound of lambda_min(A_c) + r, lower bound of lambda_max(A_c) - r, upper bound of lambda_max);
    the middle two are inner ends when A is the thin enclosure of one matrix. The outer ends are the
    better of Weyl's bound and ``_congruence_bounds``."""
    Ac, r = symmetric_centre(A)
    l_lo, l_hi = eig_min_point(Ac)
    m_lo, m_hi = eig_min_point(-Ac)  # lambda_max(Ac) in [-m_hi, -m_lo]
    c_lo, c_hi = _congruence_bounds(A, Ac) if r > 0 else (-math.inf, math.inf)
    return (
        max(lower(_a(l_lo) - _a(r)), c_lo),
        upper(_a(l_hi) + _a(r)),
        lower(_a(-m_hi) - _a(r)),
        min(upper(_a(-m_lo) + _a(r)), c_hi),
    )


def spectral_norm_family(A: ArbMatrix) -> tuple[float, float]:
    """(lower bound of ||A_c||_2 - r, upper bound of ||A_c||_2 + r) for the ball matrix A (any shape),
    r an upper bound of ||A - A_c||_2: an upper bound of the spectral norm over the family and, for a
    thin A, a lower bound of the norm of the enclosed matrix."""
    rows, cols = len(A), len(A[0])
    if rows == 1 or cols == 1:  # a vector: its Euclidean norm from the entries' absolute bounds, no Weyl
        entries = [v for row in A for v in row]
        hi = sum((arb(v.abs_upper()) ** 2 for v in entries), arb(0)).sqrt()
        lo = sum((arb(v.abs_lower()) ** 2 for v in entries), arb(0)).sqrt()
        return lower(lo), upper(hi)
    Ac = np.array([[float(A[i][j].mid()) for j in range(cols)] for i in range(rows)])
    R = [[arb(0)] * cols for _ in range(rows)]
    for i in range(rows):
        for j in range(cols):
            d = A[i][j] - _a(Ac[i, j])
            R[i][j] = arb(max(upper(d), -lower(d), 0.0))
    r = _radius_norm(R)
    G = Ac.T @ Ac if rows >= cols else Ac @ Ac.T
    k = G.shape[0]
    X = Ac if rows >= cols else Ac.T
    # the Gram matrix in ball arithmetic, a thin ball matrix around the double G
    Gb = [[sum((_a(X[p, i]) * _a(X[p, j]) for p in range(X.shape[0])), arb(0)) for j in range(k)] for i in range(k)]
    _, _, g_lo, g_hi = eig_range_family(Gb)
    s_hi = upper(_a(max(g_hi, 0.0)).sqrt() + _a(r))
    s_lo = lower(_a(max(g_lo, 0.0)).sqrt() - _a(r))
    return s_lo, s_hi


# ---------------------------------------------------------------------------------------------
# Functions of a box of the active coordinates
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Domain:
    """The box a quantity is defined on: names, lower and upper ends of each coordinate."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray

    def describe(self) -> str:
        """ "q2 in [-3.142, 3.142], t in [0, 10]"."""
        return ", ".join(f"{n} in [{a:.4g}, {b:.4g}]" for n, a, b in zip(self.names, self.lo, self.hi))


CORNER_DIMS = 3
"""Boxes with at most this many non-degenerate coordinates also get the second-order (corner) bound."""


class BoxFunction:
    """An ``IntervalFunction`` of the active coordinates with caches of box evaluations.

    ``eig_bounds`` and ``norm_bound`` give, for a matrix output over a box, the better of two
    certified bounds: first order (Weyl on the entry-wise enclosure) and second order: with the
    linearisation A(x) = L(x) + E(x), L affine and ||E|| <= r2 on the box, lambda_max(T(A(x)))
    <= max over the box's corners of lambda_max(T(L(corner))) + r2 (lambda_max and the spectral norm
    are convex, so their maximum of an affine matrix function over a box is at a corner; T is the
    affine map applied to M, such as S = K^-1/2 M K^-1/2 or P, Q of (11)); likewise lambda_min from below.
    """

    def __init__(self, fn: ca.Function, cache_size: int = 200_000) -> None:
        self.f = IntervalFunction(fn)
        self._cache: dict[bytes, list[arb]] = {}
        self._derived: dict[tuple[object, bytes], object] = {}
        self._cache_size = cache_size

    def balls(self, lo: np.ndarray, hi: np.ndarray) -> list[arb]:
        """Enclosure of the outputs over [lo, hi] (cached)."""
        key = np.concatenate([lo, hi]).tobytes()
        hit = self._cache.get(key)
        if hit is None:
            hit = self.f.balls(lo, hi)
            if len(self._cache) >= self._cache_size:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def matrix(self, lo: np.ndarray, hi: np.ndarray, output: int = 0) -> ArbMatrix:
        """Output ``output`` over [lo, hi] as rows of balls."""
        return self.f.matrix(self.balls(lo, hi), output)

    def _memo(self, tag: object, lo: np.ndarray, hi: np.ndarray, compute: Callable[[], object]) -> object:
        key = (tag, np.concatenate([lo, hi]).tobytes())
        hit = self._derived.get(key)
        if hit is None:
            hit = compute()
            if len(self._derived) >= self._cache_size:
                self._derived.clear()
            self._derived[key] = hit
        return hit

    def _corners(
        self, lo: np.ndarray, hi: np.ndarray, transform: Callable[[ArbMatrix], ArbMatrix]
    ) -> tuple[list[ArbMatrix], float, bool]:
        """Transformed corner matrices of the linearisation and the remainder bound r2 (symmetric?)."""
        lin = self.f.linearisation(lo, hi)
        free = [j for j in range(lo.size) if hi[j] > lo[j]]
        corners = []
        for k in range(2 ** len(free)):
            signs = [1] * lo.size
            for b, j in enumerate(free):
                signs[j] = 1 if (k >> b) & 1 else -1
            corners.append(transform(self.f.matrix(lin.at_offset(signs))))
        base = self.f.matrix(lin.yc)
        perturbed = [[a + e for a, e in zip(row_a, row_e)] for row_a, row_e in zip(base, self.f.matrix(lin.remainder))]
        Tb, Tp = transform(base), transform(perturbed)
        D = [[arb(max(abs(upper(p - b)), abs(lower(p - b)))) for p, b in zip(rp, rb)] for rp, rb in zip(Tp, Tb)]
        return corners, _radius_norm(D), True

    def eig_bounds(
        self,
        lo: np.ndarray,
        hi: np.ndarray,
        transform: Callable[[ArbMatrix], ArbMatrix] = lambda A: A,
        tag: object = "M",
    ) -> tuple[float, float]:
        """(lower bound of inf lambda_min, upper bound of sup lambda_max) of transform(A(x)) over the box."""

        def compute() -> tuple[float, float]:
            first = eig_range_family(transform(self.matrix(lo, hi)))
            l_lo, m_hi = first[0], first[3]
            if 0 < int(np.count_nonzero(hi > lo)) <= CORNER_DIMS:
                corners, r2, _ = self._corners(lo, hi, transform)
                ranges = [eig_range_family(C) for C in corners]
                l_lo = max(l_lo, lower(_a(min(r[0] for r in ranges)) - _a(r2)))
                m_hi = min(m_hi, upper(_a(max(r[3] for r in ranges)) + _a(r2)))
            return l_lo, m_hi

        return self._memo(("eig", tag), lo, hi, compute)  # type: ignore[return-value]

    def eig_point(
        self, x: np.ndarray, transform: Callable[[ArbMatrix], ArbMatrix] = lambda A: A, tag: object = "M"
    ) -> tuple[float, float]:
        """(upper bound of lambda_min, lower bound of lambda_max) of transform(A(x)) at the point x."""

        def compute() -> tuple[float, float]:
            r = eig_range_family(transform(self.matrix(x, x)))
            return r[1], r[2]

        return self._memo(("eigpt", tag), x, x, compute)  # type: ignore[return-value]

    def norm_bound(self, lo: np.ndarray, hi: np.ndarray) -> float:
        """Upper bound of sup ||A(x)||_2 over the box (first or second order, whichever is smaller)."""

        def compute() -> float:
            best = spectral_norm_family(self.matrix(lo, hi))[1]
            if 0 < int(np.count_nonzero(hi > lo)) <= CORNER_DIMS:
                corners, r2, _ = self._corners(lo, hi, lambda A: A)
                best = min(best, upper(_a(max(spectral_norm_family(C)[1] for C in corners)) + _a(r2)))
            return best

        return self._memo("norm", lo, hi, compute)  # type: ignore[return-value]

    def choose(self, lo: np.ndarray, hi: np.ndarray) -> int:
        """The coordinate with the largest smear (see ``IntervalFunction.smear``)."""
        return int(np.argmax(self.f.smear(lo, hi)))

    def norm_point(self, x: np.ndarray) -> float:
        """Lower bound of ||A(x)||_2 at the point x."""
        return spectral_norm_family(self.matrix(x, x))[0]


def _active(expr: ca.SX, x: ca.SX) -> list[int]:
    return [i for i in range(x.shape[0]) if ca.depends_on(expr, x[i])]


def joint_box(dynamics: Dynamics) -> tuple[np.ndarray, np.ndarray]:
    """The joint box: ``robot.position_limits()`` (URDF or catalogue limits, [-pi, pi] if continuous)."""
    return dynamics.robot.position_limits()


@dataclass(frozen=True, eq=False)
class MassMatrixBoxes:
    """M(q) = D(q) + J as a ``BoxFunction`` of the joints it depends on (the others do not matter);
    ``source`` is that function of the active joints, ``batch`` its batched enclosures
    (``controllers.definite``, built on first use)."""

    dynamics: Dynamics
    joints: tuple[int, ...]
    function: BoxFunction
    domain: Domain
    source: ca.Function

    @functools.cached_property
    def batch(self) -> MatrixBoxes:
        """M on batches of boxes (natural extension and affine form, NumPy), with D = M - J >= 0 used
        when ``inertia_floor`` proves every body inertia PSD."""
        J = np.asarray(self.dynamics.robot.model.armature, float)
        proved = math.isfinite(inertia_floor(self.dynamics.robot.model))
        return MatrixBoxes.build(self.source, J if proved else None)

    @classmethod
    def build(cls, dynamics: Dynamics) -> MassMatrixBoxes:
        """From ``dynamics.M`` and the joint box."""
        n = dynamics.n
        q = ca.SX.sym("q", n)
        M = dynamics.M(q)
        joints = _active(M, q)
        lo, hi = joint_box(dynamics)
        base = np.clip(np.zeros(n), lo, hi)
        qa = ca.SX.sym("qa", len(joints))
        full = [ca.SX(float(base[i])) for i in range(n)]
        for k, j in enumerate(joints):
            full[j] = qa[k]
        Ma = ca.substitute(M, q, ca.vertcat(*full)) if joints else M
        fn = ca.Function("M_active", [qa], [Ma])
        names = tuple(f"q{j + 1}" for j in joints)
        return cls(dynamics, tuple(joints), BoxFunction(fn), Domain(names, lo[joints], hi[joints]), fn)

    def full_q(self, x: np.ndarray) -> np.ndarray:
        """A full configuration for active coordinates x (others at 0 clipped into the limits)."""
        lo, hi = joint_box(self.dynamics)
        q = np.clip(np.zeros(self.dynamics.n), lo, hi)
        q[list(self.joints)] = x
        return q

    def box(self, lo: np.ndarray, hi: np.ndarray) -> ArbMatrix:
        """M over the box of active joints."""
        return self.function.matrix(lo, hi)

    def at(self, x: np.ndarray) -> ArbMatrix:
        """Thin M at one point."""
        return self.function.matrix(x, x)


def inertia_floor(model: object) -> float:
    """A lower bound of lambda_min(M(q)) for every q: min_j J_j (the rotor inertias, ``model.armature``),
    valid when every body's spatial inertia is positive semidefinite, because then
    D(q) = sum_i J_i(q)^T I_i J_i(q) >= 0 (the composite-rigid-body form of the mass matrix) and
    M = D + diag(J). Each body is checked in ball arithmetic: a body of mass 0 by the Cholesky test of
    its rotational inertia (or none), any other by that of its 6 x 6 spatial inertia. -inf when a body
    cannot be proved (e.g. a point mass, whose 6 x 6 inertia is singular) - then no floor is used.
    Likewise lambda_min(K^-1/2 M K^-1/2) >= min_j J_j / K_j."""
    import pinocchio as pin

    if not isinstance(model, pin.Model):
        raise TypeError(f"inertia_floor needs a pinocchio.Model (a robot's .model), not {type(model).__name__}")
    for k in range(1, model.njoints):
        inertia = model.inertias[k]
        if inertia.mass == 0:
            block = np.asarray(inertia.inertia, float)
            if not np.any(block):
                continue
        else:
            block = np.asarray(inertia.matrix(), float)
        if not cholesky_positive([[_a(v) for v in row] for row in block]):
            log.info("inertia floor: body %d's inertia is not proved positive definite; no floor", k)
            return -math.inf
    J = np.asarray(model.armature, float)
    return float(np.min(J)) if J.size and np.all(J >= 0) else -math.inf


def pencil_floor(model: object, K: np.ndarray) -> float:
    """A lower bound of lambda_min of the pencil (M(q), diag(K)) for every q: min_j J_j / K_j rounded
    down (ball arithmetic) where ``inertia_floor`` proves D >= 0, -inf otherwise."""
    import pinocchio as pin

    if not math.isfinite(inertia_floor(model)) or not isinstance(model, pin.Model):  # it raises for a non-Model
        return -math.inf
    J = np.asarray(model.armature, dtype=float)
    return lower(min((_a(j) / _a(k) for j, k in zip(J, np.asarray(K, float))), key=lower))


def generalised(M: ArbMatrix, K: np.ndarray) -> ArbMatrix:
    """S = K^-1/2 M K^-1/2 for diagonal K > 0 (its eigenvalues: those of the pencil (M, K))."""
    n = len(M)
    root = [_a(k).sqrt() for k in K]
    return [[M[i][j] / (root[i] * root[j]) for j in range(n)] for i in range(n)]


def _scale(M: ArbMatrix, c: arb) -> ArbMatrix:
    return [[c * v for v in row] for row in M]


def _diag(values: Sequence[arb], n: int) -> ArbMatrix:
    return [[values[i] if i == j else arb(0) for j in range(n)] for i in range(n)]


def _zeros(n: int) -> ArbMatrix:
    return [[arb(0)] * n for _ in range(n)]


def _blocks(grid: list[list[ArbMatrix]]) -> ArbMatrix:
    out: ArbMatrix = []
    for row in grid:
        n = len(row[0])
        for i in range(n):
            out.append([v for block in row for v in block[i]])
    return out


def P_balls(M: ArbMatrix, K: np.ndarray, gamma: float, kappa: float) -> ArbMatrix:
    """P after (11) in ball arithmetic."""
    n, g, k = len(M), _a(gamma), _a(kappa)
    Kd = _diag([_a(v) for v in K], n)
    Z = _zeros(n)
    return _blocks(
        [
            [M, _scale(M, -1 / g), _scale(M, k / g)],
            [_scale(M, -1 / g), Kd, Z],
            [_scale(M, k / g), Z, _scale(Kd, k * g * g)],
        ]
    )


def Q_balls(M: ArbMatrix, K: np.ndarray, gamma: float, kappa: float) -> ArbMatrix:
    """The recomputed Q = 1/2 (P A + A^T P) of (11)-(12) in ball arithmetic (Q21 = -M)."""
    n, g, k = len(M), _a(gamma), _a(kappa)
    Kd = _diag([_a(v) for v in K], n)
    Z = _zeros(n)
    return _blocks(
        [
            [_scale(M, g - k / g), _scale(M, arb(-1)), Z],
            [_scale(M, arb(-1)), _scale(Kd, g), Z],
            [Z, Z, _scale(Kd, k * k * g)],
        ]
    )


# ---------------------------------------------------------------------------------------------
# Eigenvalue ranges and positivity over the joint box
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EigenRange:
    """Certified inf lambda_min and sup lambda_max of a symmetric matrix function over the joint box."""

    name: str
    lambda_min: bb.Extremum
    lambda_max: bb.Extremum

    @property
    def certified(self) -> bool:
        """Both ends certified to the gap."""
        return self.lambda_min.certified and self.lambda_max.certified

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {"name": self.name, "lambda_min": self.lambda_min.as_dict(), "lambda_max": self.lambda_max.as_dict()}


def eigen_range(
    mm: MassMatrixBoxes,
    transform: Callable[[ArbMatrix], ArbMatrix] | None = None,
    name: str = "M",
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    progress: Progress | None = None,
    tag: object = None,
    lambda_min_floor: float = -math.inf,
    metric: np.ndarray | None = None,
) -> EigenRange:
    """inf_q lambda_min and sup_q lambda_max of ``transform(M(q))`` over the joint box, ``budget`` boxes
    for each end. ``lambda_min_floor``: a certified lower bound of lambda_min valid on the whole box
    (e.g. ``inertia_floor``), used as the bound of every box where it is better.

    With ``metric`` K (diagonal, positive; no transform) the range of the generalised eigenvalues of
    (M(q), K), i.e. of K^-1/2 M K^-1/2, both ends proved as levels M(q) - t K > 0 and t K - M(q) > 0
    on batches of boxes (``controllers.definite.extremal_eigen`` on ``MatrixBoxes.pencil``).

    Without a transform (M itself) both ends are proved levels on batches of boxes:
    lambda_min(M(q)) >= t on a box because M(q) - t I > 0 there, lambda_max(M(q)) <= t because
    t I - M(q) > 0, by interval Cholesky (``controllers.definite.extremal_eigen``); the lower end, when
    the floor is proved and some joints' rotor inertias lie above lambda_min (ur5, panda), through the
    light joints only (``controllers.articulated.freed_lambda_min``), and the upper end, when M depends on
    a leaf joint and at least two others remain, with the leaf's body folded into its parent
    (``controllers.articulated.folded_lambda_max``: one coordinate fewer). With a transform
    (ball arithmetic on one box at a time, ``tag`` names the transform in the box caches and must
    change whenever the transform does) Weyl's bound on the entry-wise enclosure and the
    second-order corner bound (``BoxFunction.eig_bounds``)."""
    dom = mm.domain
    if metric is not None and transform is not None:
        raise ValueError("eigen_range takes a metric or a transform, not both")
    if transform is None:
        mb = mm.batch if metric is None else mm.batch.pencil(metric)
        robot = mm.dynamics.robot
        label = f"lambda_min({name})"
        freed = freed_lambda_min(robot, mb, mm.joints, dom.lo, dom.hi, gap, budget, lambda_min_floor, label, progress)
        lmin = (
            freed
            if freed is not None
            else extremal_eigen(mb, "inf", dom.lo, dom.hi, gap, budget, lambda_min_floor, label, progress)
        )
        label = f"lambda_max({name})"
        # the fold's lemma needs PSD body inertias, which a finite floor proves (inertia_floor)
        folded = (
            folded_lambda_max(robot, mb, mm.joints, dom.lo, dom.hi, gap, budget, label, progress)
            if math.isfinite(lambda_min_floor)
            else None
        )
        lmax = (
            folded
            if folded is not None
            else extremal_eigen(mb, "sup", dom.lo, dom.hi, gap, budget, name=label, progress=progress)
        )
        return EigenRange(name, lmin, lmax)
    tag = name if tag is None else tag
    bf = mm.function
    lmin = bb.extremum(
        "inf",
        lambda a, b: max(bf.eig_bounds(a, b, transform, tag)[0], lambda_min_floor),
        lambda x: bf.eig_point(x, transform, tag)[0],
        dom.lo,
        dom.hi,
        gap,
        budget,
        f"lambda_min({name})",
        progress,
        bf.choose,
    )
    lmax = bb.extremum(
        "sup",
        lambda a, b: bf.eig_bounds(a, b, transform, tag)[1],
        lambda x: bf.eig_point(x, transform, tag)[1],
        dom.lo,
        dom.hi,
        gap,
        budget,
        f"lambda_max({name})",
        progress,
        bf.choose,
    )
    return EigenRange(name, lmin, lmax)


@dataclass(frozen=True)
class CertifiedPositivity:
    """P > 0 and Q > 0 for every q of the joint box, lambda_p, lambda_q and gamma_min, certified.

    ``generalised``: the range of the eigenvalues of (M(q), K_N Gamma); ``P_definite`` and
    ``Q_definite``: decisions of lambda_max(S(q)) < gamma^4/(gamma^2 + kappa) and < gamma^2 - kappa
    (see the module doc) with a box and a point when refuted; ``lambda_p`` (inf lambda_min(P)) and
    ``lambda_q`` (inf lambda_min(Q) / gamma) enclosures; ``gamma_min`` = sqrt(kappa + s_bar) as
    [lower, upper] (Q binds), ``gamma_min_P`` for P alone.
    """

    gamma: float
    kappa: float
    M_range: EigenRange
    generalised: EigenRange
    P_definite: bb.Decision
    Q_definite: bb.Decision
    lambda_p: bb.Extremum
    lambda_q: bb.Extremum
    gamma_min: tuple[float, float]
    gamma_min_P: tuple[float, float]
    domain: Domain

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {
            "domain": self.domain.describe(),
            "M_eigenvalues": self.M_range.as_dict(),
            "generalised_eigenvalues_M_KN_Gamma": self.generalised.as_dict(),
            "P_positive_definite": self.P_definite.as_dict(),
            "Q_positive_definite": self.Q_definite.as_dict(),
            "lambda_p": self.lambda_p.as_dict(),
            "lambda_q": self.lambda_q.as_dict(),
            "gamma_min": list(self.gamma_min),
            "gamma_min_P": list(self.gamma_min_P),
        }


def gamma_thresholds(s_lo: float, s_hi: float, kappa: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """gamma_min = sqrt(kappa + s_bar) and gamma_min_P = sqrt((s + sqrt(s^2 + 4 kappa s))/2) for s_bar in [s_lo, s_hi]."""
    k = _a(kappa)

    def both(s: float) -> tuple[arb, arb]:
        sa = _a(s)
        return (k + sa).sqrt(), ((sa + (sa * sa + 4 * k * sa).sqrt()) / 2).sqrt()

    (q_lo, p_lo), (q_hi, p_hi) = both(s_lo), both(s_hi)
    return (lower(q_lo), upper(q_hi)), (lower(p_lo), upper(p_hi))


def certified_positivity(
    dynamics: Dynamics,
    KN: np.ndarray,
    Gamma: np.ndarray,
    gamma: float,
    kappa: float,
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    mass: MassMatrixBoxes | None = None,
    progress: Progress | None = None,
) -> CertifiedPositivity:
    """Certify P > 0, Q > 0 over the joint box and enclose lambda_p, lambda_q, gamma_min (module doc)."""
    mm = mass or MassMatrixBoxes.build(dynamics)
    K = np.asarray(KN, float) * np.asarray(Gamma, float)
    dom = mm.domain
    floor = inertia_floor(dynamics.robot.model)
    M_range = eigen_range(  # batched boxes: EIGEN_BUDGET_FACTOR times the arb budget
        mm, name="M", gap=gap, budget=budget * EIGEN_BUDGET_FACTOR, progress=progress, lambda_min_floor=floor
    )
    S_floor = pencil_floor(dynamics.robot.model, K)
    S_budget = budget * EIGEN_BUDGET_FACTOR  # batched boxes, as for M
    S_range = eigen_range(
        mm, name="K^-1/2 M K^-1/2", gap=gap, budget=S_budget, progress=progress, lambda_min_floor=S_floor, metric=K
    )
    g, k = _a(gamma), _a(kappa)
    pencil = mm.batch.pencil(K)

    smax = S_range.lambda_max

    def decision(threshold: arb, label: str) -> bb.Decision:
        # lambda_max(S) < thr for every q; the threshold's ball is crossed at its safe end: its lower
        # end to prove (every q below it), its upper end to refute (a point at or above it). The
        # certified range decides unless the threshold lies inside its enclosure.
        if smax.upper < lower(threshold):
            return bb.Decision(True, lower(threshold - _a(smax.upper)), smax.boxes, None, None, None, label)
        if smax.lower >= upper(threshold):
            at = np.asarray(smax.argbest, float)
            value = upper(threshold - _a(smax.lower))
            bound = lower(threshold - _a(smax.upper))  # inf over the box of thr - lambda_max(S)
            return bb.Decision(False, bound, smax.boxes, at, value, bb.Box(at, at), label)
        proof = decide_below(pencil, lower(threshold), dom.lo, dom.hi, budget, label, progress)
        if proof.holds is not False or lower(threshold) == upper(threshold):
            return proof
        refutation = decide_below(pencil, upper(threshold), dom.lo, dom.hi, budget, label, progress)
        if refutation.holds is False:
            return refutation
        return bb.Decision(None, proof.lower, proof.boxes + refutation.boxes, None, None, proof.box, label)

    P_dec = decision(g**4 / (g * g + k), "P > 0: lambda_max(S) < gamma^4/(gamma^2+kappa)")
    Q_dec = decision(g * g - k, "Q > 0: lambda_max(S) < gamma^2 - kappa")

    bf = mm.function

    def fam(builder: Callable[..., ArbMatrix], scale: float, tag: str) -> tuple[bb.Bound, bb.Probe]:
        T = lambda A: builder(A, K, gamma, kappa)
        key = (tag, float(gamma), float(kappa), K.tobytes())
        return (
            lambda a, b: lower(_a(bf.eig_bounds(a, b, T, key)[0]) / _a(scale)),
            lambda x: upper(_a(bf.eig_point(x, T, key)[0]) / _a(scale)),
        )

    (bP, pP), (bQ, pQ) = fam(P_balls, 1.0, "P"), fam(Q_balls, gamma, "Q")
    lp = bb.extremum("inf", bP, pP, dom.lo, dom.hi, gap, budget, "lambda_p", progress, bf.choose)
    lq = bb.extremum("inf", bQ, pQ, dom.lo, dom.hi, gap, budget, "lambda_q", progress, bf.choose)
    smax = S_range.lambda_max
    gmin, gmin_P = gamma_thresholds(smax.lower, smax.upper, kappa)
    return CertifiedPositivity(
        float(gamma),
        float(kappa),
        M_range,
        S_range,
        P_dec,
        Q_dec,
        lp,
        lq,
        gmin,
        gmin_P,
        dom,
    )


# ---------------------------------------------------------------------------------------------
# Suprema along the reference: ||qd'||, ||B_d||, vartheta, rho, varrho
# ---------------------------------------------------------------------------------------------


def combine_sup(parts: Sequence[bb.Extremum], name: str) -> bb.Extremum:
    """sup over a union: the max of the parts' enclosures."""
    lo = max(p.lower for p in parts)
    hi = max(p.upper for p in parts)
    best = max(parts, key=lambda p: p.lower)
    worst = max(parts, key=lambda p: p.upper)
    g = bb.relative_gap(lo, hi)
    target = max(p.target_gap for p in parts)
    return bb.Extremum(
        "sup",
        lo,
        hi,
        g,
        target,
        sum(p.boxes for p in parts),
        all(p.certified for p in parts) and g <= target,
        best.argbest,
        worst.worst_box,
        name,
    )


def _sup_scalar(
    fn: ca.Function, lo: np.ndarray, hi: np.ndarray, gap: float, budget: int, name: str, progress: Progress | None
) -> bb.Extremum:
    bf = BoxFunction(fn)
    return bb.extremum(
        "sup",
        lambda a, b: upper(bf.balls(a, b)[0]),
        lambda x: lower(bf.balls(x, x)[0]),
        lo,
        hi,
        gap,
        budget,
        name,
        progress,
        bf.choose,
    )


@dataclass(frozen=True)
class CertifiedBounds:
    """Certified suprema of (13), (19), (25) over the joint box and t in [0, horizon] (see
    ``controllers.certification.TrajectoryBounds`` for the definitions)."""

    horizon: float
    sup_norm_dqd: bb.Extremum
    sup_norm_B_d: bb.Extremum
    vartheta: bb.Extremum
    rho: bb.Extremum
    varrho: bb.Extremum

    def items(self) -> tuple[tuple[str, bb.Extremum], ...]:
        """(key, enclosure) pairs."""
        return (
            ("sup_norm_dqd", self.sup_norm_dqd),
            ("sup_norm_B_d", self.sup_norm_B_d),
            ("vartheta", self.vartheta),
            ("rho", self.rho),
            ("varrho", self.varrho),
        )

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {"horizon": self.horizon, **{k: v.as_dict() for k, v in self.items()}}


def _compose(
    expr_of: Callable[..., ca.SX | ca.DM],
    dynamics: Dynamics,
    reference: Reference,
    horizon: float,
    extra: int = 0,
    name: str = "g",
) -> tuple[ca.Function, np.ndarray, np.ndarray]:
    """A function of (active joints, t, extra coordinates u) built from expr_of(q, t-reference, u)."""
    n = dynamics.n
    q, t, u = ca.SX.sym("q", n), ca.SX.sym("t"), ca.SX.sym("u", extra)
    _, dqd, ddqd, _ = reference.function(t)
    expr = ca.SX(expr_of(q, dqd, ddqd, u))
    joints = _active(expr, q)
    jlo, jhi = joint_box(dynamics)
    base = np.clip(np.zeros(n), jlo, jhi)
    qa = ca.SX.sym("qa", len(joints))
    full = [ca.SX(float(base[i])) for i in range(n)]
    for k, j in enumerate(joints):
        full[j] = qa[k]
    expr = ca.substitute(expr, q, ca.vertcat(*full))
    x = ca.vertcat(qa, t, u)
    lo = np.concatenate([jlo[joints], [0.0], -np.ones(extra)])
    hi = np.concatenate([jhi[joints], [float(horizon)], np.ones(extra)])
    return ca.Function(name, [x], [expr]), lo, hi


BATCHED_BUDGET_FACTOR = 50
"""``sup_norm`` evaluates its boxes in batches, each box at a few hundredths of the cost of one box of the
one-at-a-time (arb) enclosures, so it gets this many times the budget."""

EIGEN_BUDGET_FACTOR = 100
"""The eigenvalue ranges of M and of (M, K_N Gamma) (batched proved levels) get this many times the budget
per end: at the default budget of ``rled verify`` (2,000) that is 200,000 boxes per end, enough for
ur5 and panda at a 1 % gap (at most about 60,000 per end, ``benchmarks/README.md``, "Certified
verification")."""


def _faces(lo: np.ndarray, hi: np.ndarray, groups: Sequence[range]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The root boxes of directions: for each group of coordinates (one direction in [-1, 1]^d) one face
    per coordinate k of the group with w_k = 1 (the opposite faces give the same norms); the product
    over the groups."""
    roots = [(lo.copy(), hi.copy())]
    for group in groups:
        grown = []
        for a, b in roots:
            for k in group:
                a2, b2 = a.copy(), b.copy()
                a2[k] = b2[k] = 1.0
                grown.append((a2, b2))
        roots = grown
    return roots


def _sqrt_extremum(e: bb.Extremum, gap: float, name: str, floor: float = -math.inf) -> bb.Extremum:
    """sup sqrt(f) from an enclosure of sup f (ends rounded outward; the gap recomputed from
    max(lower, floor))."""
    lo = lower(_a(max(e.lower, 0.0)).sqrt())
    hi = upper(_a(max(e.upper, 0.0)).sqrt()) if math.isfinite(e.upper) else math.inf
    g = bb.relative_gap(max(lo, floor), hi)
    return bb.Extremum(e.sense, lo, hi, g, gap, e.boxes, bool(g <= gap), e.argbest, e.worst_box, name)


def sup_norm(
    matrix_of: Callable[..., ca.SX | ca.DM],
    dynamics: Dynamics,
    reference: Reference,
    horizon: float,
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    name: str = "sup ||A||",
    progress: Progress | None = None,
    direction: int = 0,
    floor: float = -math.inf,
) -> bb.Extremum:
    """Certified sup of ||A(q, qd'(t), qd''(t), v)||_2 / ||v|| over the joint box, t in [0, horizon] and
    (if ``direction`` = d > 0) v in R^d, by branch-and-bound on one scalar.

    The spectral norm is a supremum over unit directions w, ||A||^2 = sup_w ||A w||^2 / ||w||^2, and
    so is ||A v|| / ||v|| over v, so the quantity is sup f with
    f(q, t, v, w) = ||A(q, t, v) w||^2 / (||w||^2 ||v||^2), a smooth scalar of the joints A depends
    on (the others are dropped), t (pinned when A does not depend on it), v and w, each direction
    ranging over the faces w_k = 1, w_j in [-1, 1] of the cube (w has min(rows, cols) entries, using
    ||A|| = ||A^T||). w is dropped for a vector A (||A||^2 = sum of squares) and for a matrix with two
    columns (or rows), whose ||A||^2 is the larger eigenvalue (a + c)/2 + sqrt(((a - c)/2)^2 + b^2) of its
    2 x 2 Gram matrix [[a, b], [b, c]]. The scalar is enclosed by the natural extension
    intersected with the centred form (``controllers.interval_batch``), which avoids the dependency
    blow-up of an entry-wise matrix enclosure followed by a norm bound. f is searched to the gap
    0.99 (2 G - G^2), which gives sqrt(f) the gap G. ``floor``: a norm attained elsewhere (another row of a
    maximum over rows, see ``bb.batch_extremum``).
    """
    from .interval_batch import ScalarBoxes

    n = dynamics.n
    probe_q = ca.SX.sym("q", n)
    probe_t = ca.SX.sym("t")
    _, dq, ddq, _ = reference.function(probe_t)
    shape = ca.SX(matrix_of(probe_q, dq, ddq, ca.SX.sym("v", direction))).shape
    transpose = shape[0] < shape[1]
    width = 0 if min(shape) <= 2 else min(shape)

    def scalar(q: ca.SX, dqd: ca.SX, ddqd: ca.SX, u: ca.SX) -> ca.SX:
        v, w = u[:direction], u[direction:]
        A = ca.SX(matrix_of(q, dqd, ddqd, v))
        if transpose:
            A = A.T
        if width:
            value = ca.sumsqr(A @ w) / ca.sumsqr(w)
        elif min(shape) == 2:  # lambda_max of the 2 x 2 Gram matrix [[a, b], [b, c]] in closed form
            a, b, c = ca.sumsqr(A[:, 0]), ca.dot(A[:, 0], A[:, 1]), ca.sumsqr(A[:, 1])
            value = (a + c) / 2 + ca.sqrt(((a - c) / 2) ** 2 + b**2)
        else:
            value = ca.sumsqr(A)
        return value / ca.sumsqr(v) if direction else value

    fn, lo, hi = _compose(scalar, dynamics, reference, horizon, extra=direction + width, name="sup_norm")
    x = ca.SX.sym("x", lo.size)
    t_index = lo.size - direction - width - 1
    if not ca.depends_on(fn(x), x[t_index]):
        hi[t_index] = lo[t_index]  # pinned: its interval would only be split for nothing
    base = t_index + 1
    groups = [range(base, base + direction)] if direction else []
    if width:
        groups.append(range(base + direction, base + direction + width))
    roots = _faces(lo, hi, groups)
    g_f = 0.99 * (2 * gap - gap * gap)  # 1 - sqrt(lo/hi) <= G iff 1 - lo/hi <= 2G - G^2; 1 % spare for rounding
    f_floor = float(floor) ** 2 if floor > 0 else -math.inf
    try:
        boxes = ScalarBoxes(fn)
    except UnsupportedOperation as exc:  # one box at a time in arb, which has more operations
        log.info("%s: %s; falling back to arb, one box at a time", name, exc)
        parts = [_sup_scalar(fn, a, b, g_f, budget, name, progress) for a, b in roots]
        e = combine_sup(parts, name)
        return _sqrt_extremum(e, gap, name, floor)
    e = bb.batch_extremum(
        "sup", boxes.evaluate, roots, g_f, budget * BATCHED_BUDGET_FACTOR, name, progress, floor=f_floor
    )
    return _sqrt_extremum(e, gap, name, floor)


def certified_bounds(
    dynamics: Dynamics,
    reference: Reference,
    horizon: float,
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    progress: Progress | None = None,
) -> CertifiedBounds:
    """Certified sup ||qd'||, sup ||B_d||, vartheta, rho, varrho over the joint box x [0, horizon], each
    by ``sup_norm`` (one scalar branch-and-bound; ``budget`` * ``BATCHED_BUDGET_FACTOR`` boxes each, and
    per row for rho, varrho).

    vartheta = sup over q and v of ||(D_dot - B)(q, v)||_2 / ||v|| (the map is linear in v);
    rho = max_i sup ||phi_i|| (Phi_a is block diagonal by rows); varrho = max_i sup ||d phi_i / dq||.
    """
    from .certification import coriolis_difference, regressor_rates

    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive number of seconds, got {horizon!r}")
    args = (dynamics, reference, horizon, gap, budget)
    sup_dqd = sup_norm(lambda q, dqd, ddqd, v: dqd, *args, "sup ||qd'||", progress)
    Bd = coriolis_difference(dynamics)
    sup_Bd = sup_norm(lambda q, dqd, ddqd, v: Bd(q, dqd), *args, "sup ||B_d||", progress)
    theta = sup_norm(
        lambda q, dqd, ddqd, v: dynamics.D_dot(q, v) - dynamics.B(q, v),
        *args,
        "vartheta",
        progress,
        direction=dynamics.n,
    )
    reg = dynamics.regressor
    rates = regressor_rates(dynamics)
    m = reg.m
    rho_parts: list[bb.Extremum] = []
    varrho_parts: list[bb.Extremum] = []
    for i in range(dynamics.n):  # each row only has to be shown below the largest norm attained so far
        rho_parts.append(
            sup_norm(
                lambda q, dqd, ddqd, v, i=i: reg.Phi(q, dqd, ddqd)[i, :],
                *args,
                f"||phi_{i + 1}||",
                progress,
                floor=max((p.lower for p in rho_parts), default=-math.inf),
            )
        )
        varrho_parts.append(
            sup_norm(
                lambda q, dqd, ddqd, v, i=i: rates(q, dqd, ddqd)[i * m : (i + 1) * m, :],
                *args,
                f"||d phi_{i + 1}/dq||",
                progress,
                floor=max((p.lower for p in varrho_parts), default=-math.inf),
            )
        )
    return CertifiedBounds(
        float(horizon), sup_dqd, sup_Bd, theta, combine_sup(rho_parts, "rho"), combine_sup(varrho_parts, "varrho")
    )


# ---------------------------------------------------------------------------------------------
# The conditions (13), (19), (25): admissible levels
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AdmissibleLevel:
    """One condition gamma lambda_q > 3||B_d|| + mu + 2 vartheta (sup||qd'|| + sqrt(2 V / lambda_p)).

    ``margin`` = gamma lambda_q - 3||B_d|| - mu - 2 vartheta sup||qd'|| (a certified lower bound, from the
    lower ends of lambda_q, lambda_p and the upper ends of the suprema); the condition holds for some
    initial state iff margin > 0, and for every V(0) < ``level`` = lambda_p margin^2 / (8 vartheta^2).
    ``value`` is the scenario's own L_a(0) or V(0), ``inside`` whether it is below the level.
    ``certified`` says whether every bound used reached its gap.
    """

    equation: str
    margin: float
    level: float
    value: float
    inside: bool
    certified: bool
    lhs_lower: float
    rhs_upper: float
    terms: tuple[tuple[str, float], ...]

    @property
    def ratio(self) -> float:
        """level / value (> 1: the scenario's initial state is inside)."""
        return self.level / self.value if self.value > 0 else math.inf

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {
            "equation": self.equation,
            "margin": self.margin,
            "level": self.level,
            "value": self.value,
            "inside": self.inside,
            "certified": self.certified,
            "lhs_lower": self.lhs_lower,
            "rhs_upper": self.rhs_upper,
            "terms": dict(self.terms),
        }


def admissible_level(
    equation: str,
    gamma: float,
    lambda_q: float,
    lambda_p: float,
    sup_B_d: float,
    vartheta: float,
    sup_dqd: float,
    mu: float,
    value: float,
    certified: bool = True,
) -> AdmissibleLevel:
    """The level of V(0) below which (13)/(19)/(25) holds, in ball arithmetic rounded to the safe side.

    ``lambda_q``, ``lambda_p``: certified lower bounds; ``sup_B_d``, ``vartheta``, ``sup_dqd``, ``mu``:
    certified upper bounds.
    """
    lhs = _a(gamma) * _a(lambda_q)
    head = 3 * _a(sup_B_d) + _a(mu) + 2 * _a(vartheta) * _a(sup_dqd)
    margin = lower(lhs - head)
    if margin <= 0 or lambda_p <= 0:
        level = 0.0
    elif vartheta == 0:
        level = math.inf
    else:
        level = lower(_a(lambda_p) * _a(margin) ** 2 / (8 * _a(vartheta) ** 2))
    radius = upper((2 * _a(value) / _a(lambda_p)).sqrt()) if lambda_p > 0 and value >= 0 else math.inf
    rhs = upper(head + 2 * _a(vartheta) * _a(radius)) if math.isfinite(radius) else math.inf
    terms = (
        ("3 sup||B_d||", upper(3 * _a(sup_B_d))),
        ("mu", float(mu)),
        ("2 vartheta sup||qd'||", upper(2 * _a(vartheta) * _a(sup_dqd))),
        (
            "2 vartheta sqrt(2 V(0)/lambda_p)",
            upper(2 * _a(vartheta) * _a(radius)) if math.isfinite(radius) else math.inf,
        ),
    )
    # the scenario's V(0) is a double evaluation: count it inside only with a margin beyond its rounding
    inside = bool(value < level * (1 - 1e-9))
    return AdmissibleLevel(equation, margin, level, float(value), inside, bool(certified), lower(lhs), rhs, terms)


def actuator_mu(
    R: np.ndarray, Ke: np.ndarray, L: np.ndarray, sigma: float, rho: float, varrho: float, norm_alpha_hat: float
) -> tuple[float, float]:
    """Upper bounds of mu of (19) and mu_1 of (25) from upper bounds of rho, varrho (ball arithmetic)."""
    lam_r = _a(float(np.min(R)))
    a_k, a_l = _a(float(np.max(np.abs(Ke)))), _a(float(np.max(np.abs(L))))
    beta = 3 + a_k
    zeta2 = a_l * _a(varrho) * _a(norm_alpha_hat)
    zeta1 = zeta2 + 3 * a_l * _a(sigma) * _a(rho) ** 2
    beta1 = 3 + zeta1 + a_k
    return upper(beta**2 / (4 * lam_r)), upper(beta1**2 / (4 * lam_r))


@dataclass(frozen=True)
class Certificate:
    """Everything ``rled verify --certify`` proves for one robot, gain set and scenario.

    ``positivity``: P, Q, lambda_p, lambda_q, gamma_min over the joint box; ``bounds``: the suprema
    along the reference; ``mu``, ``mu1``: upper bounds of mu of (19) and mu_1 of (25);
    ``levels``: the admissible level of L_a(0) / V(0) per condition (13), (19), (25);
    ``certified``: every enclosure reached the gap (otherwise the levels are still sound lower
    bounds, but the gaps are wider than asked).
    """

    gap: float
    budget: int
    positivity: CertifiedPositivity
    bounds: CertifiedBounds
    mu: float
    mu1: float
    levels: tuple[AdmissibleLevel, ...]
    seconds: float

    @property
    def enclosures(self) -> tuple[bb.Extremum, ...]:
        """Every enclosure the certificate uses."""
        p = self.positivity
        return (
            p.M_range.lambda_min,
            p.M_range.lambda_max,
            p.generalised.lambda_min,
            p.generalised.lambda_max,
            p.lambda_p,
            p.lambda_q,
            *(e for _, e in self.bounds.items()),
        )

    @property
    def certified(self) -> bool:
        """All enclosures reached the gap."""
        return all(e.certified for e in self.enclosures)

    @property
    def boxes(self) -> int:
        """Boxes evaluated in total."""
        p = self.positivity
        return sum(e.boxes for e in self.enclosures) + p.P_definite.boxes + p.Q_definite.boxes

    def level(self, equation: str) -> AdmissibleLevel:
        """The level of (13), (19) or (25)."""
        for lv in self.levels:
            if lv.equation == equation:
                return lv
        raise KeyError(f"no condition ({equation}); have {[lv.equation for lv in self.levels]}")

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {
            "gap": self.gap,
            "budget": self.budget,
            "certified": self.certified,
            "boxes": self.boxes,
            "seconds": self.seconds,
            "positivity": self.positivity.as_dict(),
            "bounds": self.bounds.as_dict(),
            "mu_upper": self.mu,
            "mu1_upper": self.mu1,
            "conditions": {lv.equation: lv.as_dict() for lv in self.levels},
        }


def levels_for(
    positivity: CertifiedPositivity, bounds: CertifiedBounds, mu: float, mu1: float, values: dict[str, float]
) -> tuple[AdmissibleLevel, ...]:
    """The admissible levels of (13), (19), (25) from certified enclosures; ``values`` the scenario's
    L_a(0) ("13"), V(0) ("19") and V(0) of (40) ("25"). Each level is a sound bound from the outer
    ends whatever the gaps; it is called certified when the enclosures it uses reached their gap:
    lambda_p, lambda_q, sup||B_d||, vartheta and sup||qd'|| for all three, and rho and varrho for
    (25) only, whose mu_1 takes them (:func:`actuator_mu`; mu of (19) does not)."""
    p, b = positivity, bounds
    ok = p.lambda_p.certified and p.lambda_q.certified
    ok = ok and all(e.certified for e in (b.sup_norm_B_d, b.vartheta, b.sup_norm_dqd))
    ok_25 = ok and b.rho.certified and b.varrho.certified
    common = dict(
        gamma=p.gamma,
        lambda_q=p.lambda_q.lower,
        lambda_p=p.lambda_p.lower,
        sup_B_d=b.sup_norm_B_d.upper,
        vartheta=b.vartheta.upper,
        sup_dqd=b.sup_norm_dqd.upper,
    )
    return (
        admissible_level("13", mu=0.0, value=values["13"], certified=ok, **common),
        admissible_level("19", mu=mu, value=values["19"], certified=ok, **common),
        admissible_level("25", mu=mu1, value=values["25"], certified=ok_25, **common),
    )


def certify(
    dynamics: Dynamics,
    KN: np.ndarray,
    Gamma: np.ndarray,
    gamma: float,
    kappa: float,
    sigma: float,
    reference: Reference,
    horizon: float,
    R: np.ndarray,
    Ke: np.ndarray,
    L: np.ndarray,
    norm_alpha_hat0: float,
    values: dict[str, float],
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    progress: Progress | None = None,
    bounds: CertifiedBounds | None = None,
    mass: MassMatrixBoxes | None = None,
) -> Certificate:
    """Certified positivity, bounds and admissible levels for one gain set (``bounds`` reused if given:
    they do not depend on the gains)."""
    import time

    start = time.perf_counter()
    pos = certified_positivity(dynamics, KN, Gamma, gamma, kappa, gap, budget, mass, progress)
    if bounds is None:
        bounds = certified_bounds(dynamics, reference, horizon, gap, budget, progress)
    mu, mu1 = actuator_mu(R, Ke, L, sigma, bounds.rho.upper, bounds.varrho.upper, norm_alpha_hat0)
    levels = levels_for(pos, bounds, mu, mu1, values)
    return Certificate(float(gap), int(budget), pos, bounds, mu, mu1, levels, time.perf_counter() - start)


__all__ = [
    "AdmissibleLevel",
    "Certificate",
    "certify",
    "levels_for",
    "CertifiedBounds",
    "CertifiedPositivity",
    "Domain",
    "EigenRange",
    "MassMatrixBoxes",
    "P_balls",
    "Q_balls",
    "actuator_mu",
    "admissible_level",
    "certified_bounds",
    "certified_positivity",
    "cholesky_positive",
    "combine_sup",
    "eig_min_point",
    "eig_range_family",
    "eigen_range",
    "gamma_thresholds",
    "generalised",
    "inertia_floor",
    "joint_box",
    "spectral_norm_family",
    "symmetric_centre",
]
