"""Certified eigenvalue range of M(q) by proving candidate bounds: M(q) - t I > 0 (or t I - M(q) > 0)
for every q of a box, on batches of boxes (interval Cholesky, NumPy).

Why not enclose the eigenvalues
-------------------------------
Weyl's inequality turns an entry-wise enclosure of M over a box into an eigenvalue enclosure that is
as wide as the norm of the entries' radii, a first-order loss in every entry. The smallest eigenvalue
of ur5's M (about 0.216, the wrist's rotor inertia 0.2 plus its link) moves by about 0.001 over the
whole joint box, so a 1 % enclosure needs a perturbation bound below 0.002 that Weyl reaches only on
boxes of a few hundredths of a radian in five coordinates (benchmarks/README.md, "Certified
verification"). Here a candidate t is *proved*: lambda_min(M(q)) >= t for all q in a box X iff
M(q) - t I > 0 for all q in X, and that holds if the Cholesky factorisation of the interval matrix
``[M](X)`` - t I succeeds in interval arithmetic (every pivot an interval > 0; inclusion isotonicity:
every symmetric matrix in ``[M](X)`` - t I then has positive pivots, so is positive definite), or if the
same succeeds for X_c (``[M](X)`` - t I) X_c^T, X_c = inv(chol(M(c) - t I)) a numeric congruence at the
midpoint (``congruence_definite``; its two products are bounded with Higham's gamma_k, the one
floating-point assumption here besides the libm one of ``controllers.interval_batch``). The pivots are
Schur complements: the weak direction (the wrist) is tested through d - b^T A^-1 b, not through a
norm of every entry's radius. Same for lambda_max(M(q)) <= t through t I - M(q). The pivots are
taken in a fixed order, the largest diagonal margin first, so that the weakest is eliminated last.

Each box gets as bound the best level t of a ladder of candidates near a reference value (for the
infimum the largest t proved, for the supremum the smallest; if none, the floor or Gershgorin's
bound), and the boxes with the worst bounds are split (``branch_bound.batch_extremum``). The inner
end is the Rayleigh quotient v^T M(c) v / v^T v at box midpoints c (v the computed eigenvector)
in interval arithmetic, a certified upper bound of lambda_min(M(c)) (lower bound of lambda_max).

The entry-wise enclosure ``[M](X)`` is the intersection of the natural interval extension and the range
of the affine form of M's SX algorithm (``controllers.interval_batch``, the same rounding), and, when
D = M - J is proved positive semidefinite, of M_ii >= J_i and |M_ij| <= sqrt((M_ii - J_i)(M_jj - J_j)).
What limits it (benchmarks/README.md, "Certified verification"): that enclosure, not the test. On
ur5 boxes of 0.5 rad the first pivot M_11 - t (the base joint's inertia, a long expression in the
other joints) is enclosed in [-0.01, 2.85] where its values lie in [1.31, 1.94]; the pivot order,
the congruence and the clamps change the fraction of boxes proved only a little, and the infimum
of lambda_min, flat to 0.001 over the whole box, needs boxes of about 0.25-0.35 rad in all five
joints.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import branch_bound as bb
from .interval_batch import AffineBatchFunction, BatchFunction, Pair, _add, _div, _down, _mul, _sq, _sqrt, _sub, _up

log = logging.getLogger(__name__)

LADDER = (0.5, 0.9, 1.5, 2.5, 4.0, 7.0, 12.0, 20.0, 35.0, 60.0, 100.0)
"""Candidate levels per box, as multiples of the target gap away from the reference value."""


def cholesky_definite(al: np.ndarray, ah: np.ndarray, order: Sequence[int] | None = None) -> np.ndarray:
    """True where every symmetric matrix in the interval matrix [al, ah] (shape (..., n, n), only the
    lower triangle in pivot order is read) is proved positive definite: interval Cholesky with every
    pivot an interval > 0 (False: not proved, not disproved). ``order``: the pivot order."""
    n = al.shape[-1]
    perm = list(range(n)) if order is None else list(order)
    lo = al[..., perm, :][..., :, perm]
    hi = ah[..., perm, :][..., :, perm]
    ok = np.ones(al.shape[:-2], dtype=bool)
    Ll: list[list[np.ndarray]] = [[] for _ in range(n)]
    Lh: list[list[np.ndarray]] = [[] for _ in range(n)]
    for j in range(n):
        sl, sh = lo[..., j, j], hi[..., j, j]
        for k in range(j):
            ql, qh = _sq(Ll[j][k], Lh[j][k])
            sl, sh = _sub(sl, sh, ql, qh)
        ok &= sl > 0
        dl, dh = _sqrt(np.where(sl > 0, sl, 1.0), np.where(sl > 0, sh, 1.0))
        Ll[j].append(dl)
        Lh[j].append(dh)
        for i in range(j + 1, n):
            tl, th = lo[..., i, j], hi[..., i, j]
            for k in range(j):
                pl, ph = _mul(Ll[i][k], Lh[i][k], Ll[j][k], Lh[j][k])
                tl, th = _sub(tl, th, pl, ph)
            ql, qh = _div(tl, th, dl, dh)
            Ll[i].append(ql)
            Lh[i].append(qh)
    return ok


def _shift(al: np.ndarray, ah: np.ndarray, t: np.ndarray, sign: float, metric: np.ndarray | None = None) -> Pair:
    """sign * ([al, ah] - t K) for levels t broadcast over a new axis -2 of the batch: (N, L, n, n);
    K = diag(``metric``), the identity by default."""
    n = al.shape[-1]
    eye = np.eye(n, dtype=bool)
    bl, bh = al[:, None, :, :], ah[:, None, :, :]
    w = np.ones(n) if metric is None else metric
    tt = t[:, :, None, None] * np.diag(w)
    sl, sh = _down(bl - _up(tt)), _up(bh - _down(tt))  # t K rounded outward (exact without a metric)
    sl = np.where(eye, sl, bl)
    sh = np.where(eye, sh, bh)
    sl, sh = np.broadcast_to(sl, tt.shape), np.broadcast_to(sh, tt.shape)
    return (sl, sh) if sign > 0 else (-sh, -sl)


def _gershgorin(al: np.ndarray, ah: np.ndarray, metric: np.ndarray | None = None) -> Pair:
    """Certified (lower bound of lambda_min, upper bound of lambda_max) for the interval matrices, or
    of the pencils (A, diag(metric)): lambda(K^-1/2 A K^-1/2) lies in [l / K_i, h / K_j] for the
    Gershgorin bounds [l, h] of A, divided by the extreme K that is on the safe side for the sign."""
    n = al.shape[-1]
    mag = np.maximum(np.abs(al), np.abs(ah))
    off = _up(np.sum(np.where(np.eye(n, dtype=bool), 0.0, mag), axis=-1) * (1 + 4 * n * np.finfo(float).eps))
    g_lo = _down(np.diagonal(al, axis1=-2, axis2=-1) - off).min(axis=-1)
    g_hi = _up(np.diagonal(ah, axis1=-2, axis2=-1) + off).max(axis=-1)
    if metric is None:
        return g_lo, g_hi
    k_lo, k_hi = float(metric.min()), float(metric.max())
    return _down(g_lo / np.where(g_lo >= 0, k_hi, k_lo)), _up(g_hi / np.where(g_hi >= 0, k_lo, k_hi))


def rayleigh(al: np.ndarray, ah: np.ndarray, v: np.ndarray, metric: np.ndarray | None = None) -> Pair:
    """Enclosure of v^T A v / v^T K v for every A in [al, ah] (batched: A (N, n, n), v (N, n); K =
    diag(``metric``), I by default): contains a value >= lambda_min and <= lambda_max of the pencil
    (A, K) for each A, so its upper end bounds lambda_min from above and its lower end lambda_max
    from below."""
    n = v.shape[-1]
    nl = np.zeros(v.shape[0])
    nh = np.zeros(v.shape[0])
    ql, qh = np.zeros(v.shape[0]), np.zeros(v.shape[0])
    w = np.ones(n) if metric is None else metric
    for i in range(n):
        sl, sh = _sq(v[:, i], v[:, i])
        if metric is not None:
            sl, sh = _down(sl * w[i]), _up(sh * w[i])
        nl, nh = _add(nl, nh, sl, sh)
        for j in range(n):
            vl, vh = _mul(v[:, i], v[:, i], v[:, j], v[:, j])
            pl, ph = _mul(al[:, i, j], ah[:, i, j], vl, vh)
            ql, qh = _add(ql, qh, pl, ph)
    return _div(ql, qh, nl, nh)


@dataclass(frozen=True, eq=False)
class MatrixBoxes:
    """A symmetric matrix function A(x) (n x n) enclosed entry-wise on batches of boxes of x."""

    n: int
    natural: BatchFunction
    affine: AffineBatchFunction
    point: Callable[[np.ndarray], np.ndarray]
    jac_norm: BatchFunction
    psd_offset: np.ndarray | None = None
    metric: np.ndarray | None = None

    def pencil(self, K: np.ndarray) -> MatrixBoxes:
        """The same enclosures for the pencil (A(x), diag(K)), K > 0: every eigenvalue below is then a
        generalised eigenvalue, lambda(K^-1/2 A K^-1/2), proved through A - t K (no rounded K^-1/2)."""
        K = np.asarray(K, float).reshape(-1)
        if K.size != self.n or not np.all(np.isfinite(K)) or not np.all(K > 0):
            raise ValueError(f"the pencil's metric must be {self.n} finite positive numbers, got {K!r}")
        return dataclasses.replace(self, metric=K.copy())

    @property
    def weights(self) -> np.ndarray:
        """The metric's diagonal (ones without a pencil)."""
        return np.ones(self.n) if self.metric is None else self.metric

    def eigh(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Numeric eigenvalues (ascending) and K-orthonormal eigenvectors of the pencil (A, K), batched."""
        ev, W = np.linalg.eigh(self._scaled(A))
        return ev, W if self.metric is None else W * (1.0 / np.sqrt(self.metric))[:, None]

    def eigvalsh(self, A: np.ndarray) -> np.ndarray:
        """Numeric eigenvalues of the pencil (A, K), batched, ascending."""
        return np.linalg.eigvalsh(self._scaled(A))

    def _scaled(self, A: np.ndarray) -> np.ndarray:
        """K^-1/2 A K^-1/2 (numeric; A itself without a metric)."""
        if self.metric is None:
            return A
        r = 1.0 / np.sqrt(self.metric)
        return A * r[:, None] * r[None, :]

    @classmethod
    def build(cls, fn: ca.Function, psd_offset: np.ndarray | None = None) -> MatrixBoxes:
        """From a CasADi function of one vector input with a square matrix output. ``psd_offset``: a
        vector J with A(x) - diag(J) positive semidefinite for every x (for M: the rotor inertias, when
        every body inertia is proved PSD, ``certified.inertia_floor``); the enclosures then use
        A_ii >= J_i and |A_ij| <= sqrt((A_ii - J_i)(A_jj - J_j)) (2 x 2 minors of a PSD matrix)."""
        n = int(fn.size1_out(0))
        x = ca.SX.sym("x", int(fn.nnz_in(0)))
        A = ca.densify(fn(x))
        flat = ca.Function(f"{fn.name()}_dense", [x], [ca.vec(A)])
        jac = ca.Function(f"{fn.name()}_jac", [x], [ca.densify(ca.jacobian(ca.vec(A), x))])
        num = ca.Function(f"{fn.name()}_num", [x], [A])

        def point(xs: np.ndarray) -> np.ndarray:
            out = np.asarray(num.map(xs.shape[0])(xs.T).full())  # n x (N n)
            return out.reshape(n, xs.shape[0], n).transpose(1, 0, 2)

        offset = None if psd_offset is None else np.asarray(psd_offset, float).reshape(n)
        return cls(n, BatchFunction(flat), AffineBatchFunction(flat), point, BatchFunction(jac), offset)

    def enclose(self, lo: np.ndarray, hi: np.ndarray) -> Pair:
        """``[A](X)`` for boxes X = [lo, hi], each (N, n, n): the natural extension intersected with the
        range of the affine form."""
        nl, nh = self.natural(lo, hi)
        al_, ah_ = self.affine(lo, hi)
        l_, h_ = np.maximum(nl, al_), np.minimum(nh, ah_)
        l_ = l_.reshape(-1, self.n, self.n).transpose(0, 2, 1)  # vec is column-major
        h_ = h_.reshape(-1, self.n, self.n).transpose(0, 2, 1)
        # symmetric: both triangles enclose the same entries
        l_ = np.maximum(l_, l_.transpose(0, 2, 1))
        h_ = np.minimum(h_, h_.transpose(0, 2, 1))
        if self.psd_offset is not None:
            d = np.arange(self.n)
            l_[:, d, d] = np.maximum(l_[:, d, d], self.psd_offset)
            e = np.maximum(_up(h_[:, d, d] - self.psd_offset), 0.0)
            cap = _up(np.sqrt(_up(e[:, :, None] * e[:, None, :])))
            off = ~np.eye(self.n, dtype=bool)
            l_ = np.where(off, np.maximum(l_, -cap), l_)
            h_ = np.where(off, np.minimum(h_, cap), h_)
        return l_, h_

    def smear(self, lo: np.ndarray, hi: np.ndarray, X: np.ndarray | None = None) -> np.ndarray:
        """Per box and coordinate k (N, K): (hi_k - lo_k) times the Frobenius norm of |X| G_k |X|^T, G_k
        the entry-wise sup |dA/dx_k| over the box and X a congruence (the inverse Cholesky factor of the
        shifted midpoint matrix), i.e. how much coordinate k can move the tested matrix in its own scale."""
        gl, gh = self.jac_norm(lo, hi)
        N, K = lo.shape
        G = np.maximum(np.abs(gl), np.abs(gh)).reshape(N, K, self.n, self.n)  # column k: d vec(A) / dx_k
        G = np.where(np.isfinite(G), G, 1e300)  # (N, K, n, n), symmetric in the last two
        if X is not None:
            Xa = np.abs(X)[:, None]
            G = Xa @ G @ Xa.transpose(0, 1, 3, 2)
        return np.sqrt((G * G).sum(axis=(-1, -2))) * (hi - lo)


def _inverse_factor(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ok, X) for symmetric matrices C (N, n, n): X = inv(chol(C)) where C is numerically positive
    definite (ok), the identity elsewhere. Numeric: X is only a preconditioner."""
    n = C.shape[-1]
    X = np.broadcast_to(np.eye(n), C.shape).copy()
    with np.errstate(invalid="ignore"):
        ev = np.linalg.eigvalsh(np.where(np.isfinite(C), C, 0.0))
    scale = np.maximum(np.abs(ev).max(axis=-1), np.finfo(float).tiny)
    ok = (ev[:, 0] > 1e-12 * scale) & np.all(np.isfinite(C), axis=(1, 2))
    if ok.any():
        try:
            X[ok] = np.linalg.inv(np.linalg.cholesky(C[ok]))
        except np.linalg.LinAlgError:  # a pivot lost to rounding: leave those boxes unconditioned
            ok[:] = False
            X = np.broadcast_to(np.eye(n), C.shape).copy()
    return ok, X


def extremal_eigen(
    mb: MatrixBoxes,
    sense: str,
    lo: np.ndarray,
    hi: np.ndarray,
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    floor: float = -math.inf,
    name: str = "",
    progress: Callable[[int], None] | None = None,
    samples: int = 4096,
    seed: int = 0,
    batch: int = bb.DEFAULT_BATCH,
    probe: Callable[[np.ndarray], Pair] | None = None,
    reference: tuple[np.ndarray, float] | None = None,
) -> bb.Extremum:
    """Certified inf_x lambda_min(A(x)) (``sense="inf"``) or sup_x lambda_max(A(x)) (``"sup"``) over the
    box [lo, hi] by proved levels (module doc), searched by ``branch_bound.batch_extremum``.

    The reference value r (levels r (1 -+ gap f), f in ``LADDER``) is the best of ``samples`` random
    configurations refined by a local optimiser; it is only a guess, every number reported is proved.
    ``floor``: a certified lower bound of lambda_min valid on the whole box (e.g.
    ``certified.inertia_floor``), the bound of a box where no level is proved (inf only; otherwise
    Gershgorin's bound of the interval matrix).

    When A bounds another matrix function B (``articulated.folded_lambda_max``: lambda_max(B) <=
    lambda_max(A)), ``probe(c)`` gives B's certified Rayleigh enclosures at points for the boxes'
    midpoints c (values of B, the inner end) and ``reference`` = (x*, r) B's reference point and value
    in A's coordinates.

    With a pencil (``MatrixBoxes.pencil``) every eigenvalue here is one of the pencil (A, K)."""
    bb._check_search(sense, gap, budget)
    lo, hi = bb._check_box(lo, hi)
    if reference is None:
        x_star, ref, xs = reference_point(mb, sense, lo, hi, samples, seed)
    else:
        x_star, ref = reference
        xs = np.random.default_rng(seed).uniform(lo, hi, (256, lo.size))
    diag = np.diagonal(np.mean(mb.point(xs[:256]), axis=0)) / mb.weights
    sign = 1.0 if sense == "inf" else -1.0
    levels = ladder(ref, sense, gap)
    order = list(np.argsort(-(sign * (diag - ref))))  # the largest margin first, the weakest pivot last
    metric = np.diag(mb.weights)

    def oracle(a: np.ndarray, b: np.ndarray) -> tuple[Pair, Pair, Pair]:
        N = a.shape[0]
        c = 0.5 * (a + b)
        if probe is None:
            (rl, rh), Cm = midpoint_rayleigh(mb, sense, c)
        else:
            (rl, rh), Cm = probe(c), mb.point(c)
        ok, (g_lo, g_hi) = proved_levels(mb, a, b, levels, sense, order)
        _, X = _inverse_factor(sign * (Cm - levels[1] * metric))
        sm = mb.smear(a, b, X)
        if sense == "inf":
            proved = np.where(ok, levels[None, :], -np.inf).max(axis=1)
            return (np.maximum(np.maximum(g_lo, floor), proved), np.full(N, np.inf)), (rl, rh), (-sm, sm)
        proved = np.where(ok, levels[None, :], np.inf).min(axis=1)
        return (np.full(N, -np.inf), np.minimum(g_hi, proved)), (rl, rh), (-sm, sm)

    roots = [(lo, hi), (x_star, x_star)]  # the refined point is probed as a degenerate box of its own
    return bb.batch_extremum(sense, oracle, roots, gap, budget, name, progress, batch)


def proved_levels(
    mb: MatrixBoxes,
    a: np.ndarray,
    b: np.ndarray,
    levels: np.ndarray,
    sense: str,
    order: Sequence[int] | None,
) -> tuple[np.ndarray, Pair]:
    """((N, L) booleans: each level proved on each box, Gershgorin's bounds of the boxes): interval
    Cholesky of the entry-wise enclosure shifted by t K, and the congruence on the level before the
    first one proved (``prove_levels``). Levels run from the target outwards (for an infimum below
    the reference, for a supremum above)."""
    N = a.shape[0]
    sign = 1.0 if sense == "inf" else -1.0
    Al, Ah = mb.enclose(a, b)
    Sl, Sh = _shift(Al, Ah, np.broadcast_to(levels, (N, levels.size)), sign, mb.metric)
    return prove_levels(Sl, Sh, order), _gershgorin(Al, Ah, mb.metric)


DECISION_MARGINS = (0.1, 1e-2, 1e-3, 1e-5, 1e-8, 1e-12)
"""Relative distances below the threshold at which ``decide_below`` tries to prove lambda_max."""


def decide_below(
    mb: MatrixBoxes,
    threshold: float,
    lo: np.ndarray,
    hi: np.ndarray,
    budget: int = bb.DEFAULT_BUDGET,
    name: str = "",
    progress: Callable[[int], None] | None = None,
) -> bb.Decision:
    """Prove lambda_max(A(x)) < ``threshold`` for every x of the box [lo, hi] (of the pencil, if ``mb``
    is one) or refute it with a point where a certified Rayleigh quotient reaches it, by
    ``branch_bound.decide`` on f = threshold - lambda_max: a box's bound is threshold - t for the
    lowest proved level t = threshold - |threshold| m (m in ``DECISION_MARGINS``, so a proved box has
    f > 0), Gershgorin's if that is better; a point's, threshold minus the lower end of its Rayleigh quotient."""
    scale = abs(threshold) if threshold != 0 else 1.0
    levels = np.array([threshold - scale * m for m in DECISION_MARGINS])  # ascending: outwards for a sup

    def bound(a: np.ndarray, b: np.ndarray) -> float:
        ok, (_, g_hi) = proved_levels(mb, a[None], b[None], levels, "sup", None)
        best = float(_down(threshold - g_hi)[0])
        proved = levels[ok[0]]
        if proved.size:
            best = max(best, float(_down(np.array([threshold - proved.min()]))[0]))
        return best

    def probe(x: np.ndarray) -> float:
        (rl, _), _ = midpoint_rayleigh(mb, "sup", x[None], top=None)
        return float(_up(np.array([threshold - rl[0]]))[0])

    return bb.decide(bound, probe, lo, hi, budget, name, progress)


def ladder(ref: float, sense: str, gap: float) -> np.ndarray:
    """The candidate levels r (1 -+ gap f), f in ``LADDER``, from the target outwards (below r for an
    infimum, above for a supremum)."""
    sign = 1.0 if sense == "inf" else -1.0
    return np.array([ref - sign * abs(ref) * gap * f for f in LADDER])


def reference_point(
    mb: MatrixBoxes, sense: str, lo: np.ndarray, hi: np.ndarray, samples: int = 4096, seed: int = 0
) -> tuple[np.ndarray, float, np.ndarray]:
    """(x*, r, samples): the best of ``samples`` random points of the box for lambda_min (``"inf"``) or
    lambda_max (``"sup"``) of A, refined by a local optimiser, and its eigenvalue r (numeric: only a
    guess that places the levels; every number reported is proved)."""
    rng = np.random.default_rng(seed)
    xs = rng.uniform(lo, hi, (samples, lo.size))
    ev = mb.eigvalsh(mb.point(xs))
    k = int(np.argmin(ev[:, 0])) if sense == "inf" else int(np.argmax(ev[:, -1]))
    x_star = _refine(mb, sense, xs[k], lo, hi)
    ref = float(mb.eigvalsh(mb.point(x_star[None]))[0, 0 if sense == "inf" else -1])
    return x_star, ref, xs


def prove_levels(Sl: np.ndarray, Sh: np.ndarray, order: Sequence[int] | None = None) -> np.ndarray:
    """(N, L) booleans: the interval matrices [Sl, Sh] (N, L, n, n) proved positive definite, level by
    level; levels run from the target outwards (proving one proves every later one), so the congruence
    test is tried only on the level just before the first one interval Cholesky proves."""
    ok = cholesky_definite(Sl, Sh, order)
    first = np.where(ok.any(axis=1), ok.argmax(axis=1), Sl.shape[1])
    rows = np.flatnonzero(first > 0)
    if rows.size:
        j = first[rows] - 1
        ok[rows, j] = congruence_definite(Sl[rows, j], Sh[rows, j])
    return ok


PROBES = 64
"""Boxes per batch whose midpoints get a certified Rayleigh quotient (the most extreme by their numeric
eigenvalue); the others' probes are left open, which is sound (a probe only has to be attained)."""


def midpoint_rayleigh(mb: MatrixBoxes, sense: str, c: np.ndarray, top: int | None = PROBES) -> tuple[Pair, np.ndarray]:
    """(enclosures of the Rayleigh quotients, numeric A) at the points c (N, K), with the computed
    eigenvector of the smallest (``"inf"``) or largest eigenvalue: the upper end bounds lambda_min(A(c))
    from above, the lower end lambda_max(A(c)) from below (``rayleigh``). Only the ``top`` points with
    the most extreme numeric eigenvalue are enclosed (all if None); the others get (-inf, inf)."""
    A = mb.point(c)
    ev, V = mb.eigh(A)
    col = 0 if sense == "inf" else -1
    N = c.shape[0]
    if top is None or top >= N:
        rows = np.arange(N)
    else:
        key = ev[:, col] if sense == "inf" else -ev[:, col]
        rows = np.argpartition(np.where(np.isfinite(key), key, np.inf), top - 1)[:top]
    rl, rh = np.full(N, -np.inf), np.full(N, np.inf)
    Cl, Ch = mb.enclose(c[rows], c[rows])
    rl[rows], rh[rows] = rayleigh(Cl, Ch, V[rows, :, col], mb.metric)
    return (rl, rh), A


def _refine(mb: MatrixBoxes, sense: str, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A local improvement of the sampled extremiser (numeric; only its certified value is used)."""
    from scipy.optimize import minimize

    col = 0 if sense == "inf" else -1
    s = 1.0 if sense == "inf" else -1.0

    def f(x: np.ndarray) -> float:
        return s * float(mb.eigvalsh(mb.point(x[None]))[0, col])

    r = minimize(f, x0, method="L-BFGS-B", bounds=list(zip(lo, hi)))
    return np.clip(r.x, lo, hi) if r.fun <= f(x0) else x0


_U = np.finfo(float).eps


def congruence_definite(sl: np.ndarray, sh: np.ndarray) -> np.ndarray:
    """True where every symmetric matrix in [sl, sh] (shape (..., n, n)) is proved positive definite by
    congruence: S_c = mid, X = inv(chol(S_c)) (numeric, any nonsingular X will do: X S X^T > 0 iff
    S > 0), then the interval Cholesky of X [S] X^T = [F_c - R, F_c + R], F_c = X S_c X^T and
    R = |X| rad(S) |X|^T plus a bound of the rounding errors of both products (Higham's gamma_k)."""
    n = sl.shape[-1]
    Sc = 0.5 * (sl + sh)
    Sr = _up(np.maximum(sh - Sc, Sc - sl))
    shape = Sc.shape[:-2]
    flat_c = Sc.reshape(-1, n, n)
    ok = np.zeros(flat_c.shape[0], dtype=bool)
    good, X = _inverse_factor(flat_c)
    good &= np.all(np.isfinite(Sr.reshape(-1, n, n)), axis=(1, 2))
    if not good.any():
        return ok.reshape(shape)
    X = X[good]
    R = Sr.reshape(-1, n, n)[good]
    C = flat_c[good]
    Fc = X @ C @ X.transpose(0, 2, 1)
    Xa = np.abs(X)
    gamma = 2 * (2 * n + 2) * _U / (1 - (2 * n + 2) * _U)
    Fr = Xa @ R @ Xa.transpose(0, 2, 1) + gamma * (Xa @ (np.abs(C) + R) @ Xa.transpose(0, 2, 1))
    Fr = _up(Fr * (1 + 4 * n * _U))
    Fc = 0.5 * (Fc + Fc.transpose(0, 2, 1))  # the exact product is symmetric; the gamma term covers the rest
    ok[good] = cholesky_definite(_down(Fc - Fr), _up(Fc + Fr))
    return ok.reshape(shape)
