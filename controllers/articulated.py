"""Certified inf_q lambda_min(M(q)) through a subtree whose root body is set free (the articulated floor).

Why
---
lambda_min(M) of ur5 and panda is flat (0.2158-0.2171 and 0.2047-0.2067 over their joint boxes) and
mostly the wrist's rotor inertia, so a 1 % enclosure needs a proved margin of about 0.002 on every box
of the whole joint box; with the entry-wise enclosure of M over five or six joints that takes millions
of boxes (benchmarks/README.md, "Certified verification"). The lemma below reduces the question to a
matrix that depends on the light (wrist) joints only: three coordinates instead of five or six.

Lemma (M = D(q) + J of (1)-(3), D(q) = sum_b J_b^T I_b J_b >= 0)
-------------------------------------------------------------------
Pick a joint k (``root``). Let L be the joints strictly below k, H all the others, V = J_k(q) qd_H the
twist of body k in its own frame (``robot_models.composite.root_jacobian``; it does not depend on qd_L)
and W(q_L) the kinetic-energy matrix of the bodies of k's subtree (body k included) in the coordinates
y = (V, qd_L) (``robot_models.composite.subtree_inertia``). The bodies outside the subtree move with
qd_H only, so for every x = (x_H, x_L)

    x^T D(q) x = x_H^T D_R(q) x_H + y^T W(q_L) y,    y = (J_k(q) x_H, x_L),   D_R >= 0

(D_R: the bodies outside the subtree, positive semidefinite when their spatial inertias are, which
``certified.inertia_floor`` proves). Let t < a_H := min_{i in H} J_i, s >= sup_q ||J_k(q)||_2^2 and
0 <= p <= (a_H - t) / s. Then |V|^2 <= s |x_H|^2, so

    x^T (M(q) - t I) x >= (a_H - t) |x_H|^2 + x_L^T (J_L - t I) x_L + y^T W y
                       >= y^T N_t(q_L) y,    N_t = W(q_L) + diag(p I_6, J_L - t I).

If N_t(q_L) > 0 then M(q) - t I > 0 for every q_H: for x != 0 either y != 0 (then y^T N_t y > 0) or
y = 0, i.e. x_L = 0 and x_H != 0 (then the first line is >= (a_H - t) |x_H|^2 > 0). So lambda_min(M(q))
>= t wherever N_t(q_L) > 0 is proved for the light coordinates of q, whatever the heavy ones: a proved
level on a box of q_L is a lower bound of lambda_min(M) on that box times the whole heavy box.

Everything is certified: s by ``definite.extremal_eigen`` (sup lambda_max(J_k^T J_k) over the heavy
joints' box), N_t > 0 by interval Cholesky (``definite.prove_levels``) of the entry-wise enclosure of W
on batches of boxes of q_L, searched by ``branch_bound.batch_extremum``. The inner end is the Rayleigh
quotient of M at real configurations (``definite.midpoint_rayleigh``): the sampled minimiser with its
light coordinates moved to box midpoints. The bound is useful when the heavy joints' rotor inertias
lie above lambda_min(M) (ur5, panda: 1 against 0.2); ``choose_root`` picks the deepest such k, and
``freed_lambda_min`` returns None when there is none (the two-link arm), so ``certified.eigen_range``
keeps ``definite.extremal_eigen`` there.

It is a relaxation (V ranges over all of R^6 instead of the range of J_k, and the heavy joints only
contribute the penalty p |V|^2), exact enough here: on 20,000 sampled ur5 configurations min
lambda_min(N_t) = 0.00194 at t = 0.991 r, against the margin lambda_min(M) - t = 0.00194 of M itself.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..robot_models import RLEDRobot, composite, spatial
from . import branch_bound as bb
from .definite import (
    MatrixBoxes,
    _inverse_factor,
    cholesky_definite,
    extremal_eigen,
    ladder,
    midpoint_rayleigh,
    prove_levels,
    reference_point,
)
from .interval_batch import BatchFunction, Pair, _add, _down, _mul, _sub, _up

log = logging.getLogger(__name__)

_EPS = float(np.finfo(float).eps)

GRAM_GAP = 0.02
"""Relative gap of the certified sup ||J_k||^2 (a looser s only lowers the penalty p a little)."""


@dataclass(frozen=True, eq=False)
class FreedSubtree:
    """The lemma's pieces for one root joint: W on boxes of the coordinates ``coords`` (velocity indices
    of the light joints it depends on) over [lo, hi], the heavy and light joints with their rotor
    inertias (a_H = min over the heavy ones) and the proved s >= sup ||J_root||_2^2.

    ``proves`` relies on D_R >= 0, i.e. on positive semidefinite spatial inertias of the bodies outside
    the subtree: ``certified.inertia_floor`` proves that (``freed_lambda_min`` requires its floor)."""

    root: int
    heavy: tuple[int, ...]
    light: tuple[int, ...]
    J_heavy: np.ndarray
    J_light: np.ndarray
    s_bound: float
    W: MatrixBoxes
    coords: tuple[int, ...]
    lo: np.ndarray
    hi: np.ndarray
    K_heavy: np.ndarray
    K_light: np.ndarray

    @property
    def a_heavy(self) -> float:
        """The levels' cap: J_i - t K_i > 0 for every heavy joint iff t < min J_i / K_i (min J_i
        without a metric)."""
        return float(np.min(self.J_heavy / self.K_heavy))

    @classmethod
    def build(cls, robot: RLEDRobot, root: int, budget: int = 20_000, metric: np.ndarray | None = None) -> FreedSubtree:
        """W(q_L) and the certified s over the joint box (``budget`` boxes for s). ``metric``: the
        diagonal K of a pencil (M, K) (one entry per joint), whose eigenvalues the levels then are:
        the lemma holds with J - t I replaced by J - t K."""
        model = robot.model
        joints = spatial.joint_infos(model)
        q = ca.SX.sym("q", robot.n)
        transforms = spatial.joint_transforms(joints, q)
        W, light = composite.subtree_inertia(joints, transforms, spatial.model_standard_parameters(model), root)
        if not light:
            raise ValueError(f"joint {root} has no joints below it; pick a root above the light joints")
        Jr, heavy = composite.root_jacobian(joints, transforms, root)
        J = np.asarray(model.armature, float)
        lo, hi = robot.position_limits()
        coords = [i for i in light if ca.depends_on(W, q[i])] or [light[0]]
        x = ca.SX.sym("x", len(coords))
        W_fn = ca.Function("W_free", [x], [ca.substitute(W, q[coords], x)])
        gram = Jr.T @ Jr
        g_coords = [i for i in heavy if ca.depends_on(gram, q[i])] or [heavy[0]]
        g = ca.SX.sym("g", len(g_coords))
        gram_mb = MatrixBoxes.build(ca.Function("root_gram", [g], [ca.substitute(gram, q[g_coords], g)]))
        s = extremal_eigen(gram_mb, "sup", lo[g_coords], hi[g_coords], GRAM_GAP, budget, name="||J_root||^2")
        log.info("freed subtree at joint %d: light %s, a_H %.6g, s <= %.6g", root, light, J[heavy].min(), s.upper)
        K = np.ones(robot.n) if metric is None else np.asarray(metric, float)
        return cls(
            root,
            tuple(heavy),
            tuple(light),
            J[heavy].copy(),
            J[light].copy(),
            float(s.upper),
            MatrixBoxes.build(W_fn),
            tuple(coords),
            lo[coords].copy(),
            hi[coords].copy(),
            K[heavy].copy(),
            K[light].copy(),
        )

    def offsets(self, levels: np.ndarray) -> Pair:
        """(lower, upper) ends of the diagonal diag(p(t) I_6, J_L - t K_L) added to W for each level t,
        (levels, 6 + |L|); p(t) = a_H(t) / s rounded down, a_H(t) = min_H (J_i - t K_i) (the lemma needs
        only p <= a_H(t) / s; K = I without a metric)."""
        if np.any(levels >= self.a_heavy):
            raise ValueError(f"levels must lie below a_H = {self.a_heavy} (the heavy joints' rotor inertias)")
        t = np.asarray(levels, float)[:, None]
        a_H = _down(self.J_heavy[None, :] - _up(t * self.K_heavy[None, :])).min(axis=1)
        p = np.maximum(_down(a_H / _up(np.array([self.s_bound]))), 0.0)
        pp = np.repeat(p[:, None], 6, axis=1)
        lo_ = _down(self.J_light[None, :] - _up(t * self.K_light[None, :]))
        hi_ = _up(self.J_light[None, :] - _down(t * self.K_light[None, :]))
        return np.hstack([pp, lo_]), np.hstack([pp, hi_])

    def shifted(self, Wl: np.ndarray, Wh: np.ndarray, levels: np.ndarray) -> Pair:
        """Enclosures of N_t for the boxes' enclosures [Wl, Wh] (N, m, m) and each level: (N, levels, m, m)."""
        add_lo, add_hi = self.offsets(levels)
        d = np.arange(Wl.shape[-1])
        Nl = np.repeat(Wl[:, None], levels.size, axis=1)
        Nh = np.repeat(Wh[:, None], levels.size, axis=1)
        Nl[:, :, d, d] = _down(Nl[:, :, d, d] + add_lo[None])
        Nh[:, :, d, d] = _up(Nh[:, :, d, d] + add_hi[None])
        return Nl, Nh

    def proves(self, lo: np.ndarray, hi: np.ndarray, levels: np.ndarray) -> np.ndarray:
        """(N, levels) booleans: lambda_min(M(q)) >= t proved for every q whose light coordinates lie in
        the box [lo, hi] of ``coords`` (N, |coords|), whatever the others (the lemma)."""
        Wl, Wh = self.W.enclose(lo, hi)
        Nl, Nh = self.shifted(Wl, Wh, np.asarray(levels, float))
        return prove_levels(Nl, Nh)


def choose_root(robot: RLEDRobot, level: float, metric: np.ndarray | None = None) -> int | None:
    """The deepest joint k whose split leaves every joint outside its strict subtree with a rotor inertia
    above ``level`` (J_i > level K_i with a pencil's ``metric`` K; and at least one joint below it);
    None when there is none."""
    model = robot.model
    joints = spatial.joint_infos(model)
    by_index = {jt.index: jt for jt in joints}
    J = np.asarray(model.armature, float)
    if metric is not None:
        J = J / np.asarray(metric, float)  # J_i > t K_i iff J_i / K_i > t (K > 0)
    best: tuple[int, int] | None = None
    for jt in joints:
        below = [j for j in joints if jt.index in composite.ancestors(j, by_index)]
        heavy = [j.idx_v for j in joints if j not in below]
        if below and J[heavy].min() > level:
            depth = len(composite.ancestors(jt, by_index))
            if best is None or depth > best[0]:
                best = (depth, jt.index)
    return None if best is None else best[1]


@dataclass(frozen=True, eq=False)
class _Embedding:
    """A search over some coordinates of the active joints' box: ``point`` (the sampled extremiser)
    fills the others, ``pairs`` = ((search coordinate, active coordinate), ...) for the searched ones
    that M depends on."""

    point: np.ndarray
    pairs: tuple[tuple[int, int], ...]

    def full(self, points: np.ndarray) -> np.ndarray:
        """Active-joint points (N, |joints|) from search points (N, |coords|)."""
        out = np.repeat(self.point[None], points.shape[0], axis=0)
        for c, k in self.pairs:
            out[:, k] = points[:, c]
        return out

    def box(self, lo: np.ndarray, hi: np.ndarray, sub: bb.Box) -> bb.Box:
        """The active box [lo, hi] narrowed to the search box ``sub`` on the searched coordinates."""
        wl, wh = lo.copy(), hi.copy()
        for c, k in self.pairs:
            wl[k], wh[k] = sub.lo[c], sub.hi[c]
        return bb.Box(wl, wh)


def freed_lambda_min(
    robot: RLEDRobot,
    mb: MatrixBoxes,
    joints: tuple[int, ...],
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
) -> bb.Extremum | None:
    """Certified inf_q lambda_min(M(q)) over the box [lo, hi] of the active joints ``joints`` (velocity
    indices; ``mb`` encloses M as a function of them) by the lemma of the module doc, or None when no
    root joint suits (``choose_root``) or ``floor`` is -inf (D >= 0, so D_R >= 0, is then not proved).
    ``floor`` is also the bound of a box where no level is proved. The result's ``argbest`` and
    ``worst_box`` are in the active coordinates."""
    bb._check_search("inf", gap, budget)
    lo, hi = bb._check_box(lo, hi)
    if not math.isfinite(floor):
        return None
    x_star, ref, _ = reference_point(mb, "inf", lo, hi, samples, seed)
    levels = ladder(ref, "inf", gap)
    root = choose_root(robot, float(levels.max()), mb.metric)
    if root is None:
        return None
    fs = FreedSubtree.build(robot, root, metric=mb.metric)
    active = {j: k for k, j in enumerate(joints)}
    to_active = [(c, active[j]) for c, j in enumerate(fs.coords) if j in active]  # M ignores the others
    eye = np.eye(fs.W.n)
    mid_add = 0.5 * np.add(*fs.offsets(levels[1:2]))[0]

    embedding = _Embedding(x_star, tuple(to_active))  # the sampled minimiser, its light coordinates set
    full = embedding.full

    def oracle(a: np.ndarray, b: np.ndarray) -> tuple[Pair, Pair, Pair]:
        N = a.shape[0]
        ok = fs.proves(a, b, levels)
        proved = np.where(ok, levels[None, :], -np.inf).max(axis=1)
        c = 0.5 * (a + b)
        (rl, rh), _ = midpoint_rayleigh(mb, "inf", full(c))
        Wc = 0.5 * np.add(*fs.W.enclose(c, c))
        _, X = _inverse_factor(Wc + mid_add * eye)
        sm = fs.W.smear(a, b, X)
        return (np.maximum(proved, floor), np.full(N, np.inf)), (rl, rh), (-sm, sm)

    x0 = np.array([x_star[active[j]] if j in active else 0.5 * (l_ + h_) for j, l_, h_ in zip(fs.coords, fs.lo, fs.hi)])
    x0 = np.clip(x0, fs.lo, fs.hi)
    r = bb.batch_extremum("inf", oracle, [(fs.lo, fs.hi), (x0, x0)], gap, budget, name, progress, batch)
    return bb.Extremum(
        "inf",
        r.lower,
        r.upper,
        r.gap,
        r.target_gap,
        r.boxes,
        r.certified,
        embedding.full(np.asarray(r.argbest)[None])[0],
        embedding.box(lo, hi, r.worst_box),
        name,
    )


def _leaf(robot: RLEDRobot) -> spatial.JointInfo | None:
    """The joint with the highest velocity index among those with a parent joint and no children."""
    joints = spatial.joint_infos(robot.model)
    leaves = [jt for jt in joints if jt.parent > 0 and not any(j.parent == jt.index for j in joints)]
    return max(leaves, key=lambda jt: jt.idx_v) if leaves else None


def _sym3(v: np.ndarray) -> np.ndarray:
    """(..., 6) entries (xx, xy, yy, xz, yz, zz) as (..., 3, 3) symmetric matrices."""
    i = [[0, 1, 3], [1, 2, 4], [3, 4, 5]]
    return v[..., i]


def _inertia_slack(lo: np.ndarray, hi: np.ndarray, centre: np.ndarray) -> float:
    """rho with I_o - I_c <= rho I for every I_o in any of the pieces' interval matrices [lo, hi] (P, 6),
    I_c = ``centre``: the largest eigenvalue of each piece's deviation from I_c plus its radius, proved
    by interval Cholesky of rho I - [piece - I_c]; the Gershgorin bound of the hull if that fails."""
    Ic = _sym3(centre)
    Pl, Ph = _sym3(lo) - Ic, _sym3(hi) - Ic  # the subtraction's rounding is covered by the widening below
    Pm = 0.5 * (Pl + Ph)
    r = np.maximum(Ph - Pm, Pm - Pl).sum(axis=-1).max(axis=-1)
    guess = float(np.max(np.linalg.eigvalsh(Pm)[:, -1] + r))
    rho = guess * (1 + 1e-9) + 1e-15 + 4 * _EPS * float(np.abs(Ic).max())
    eye = np.eye(3)
    slack = 4 * _EPS * (np.abs(Ic) + np.abs(_sym3(lo)) + np.abs(_sym3(hi)) + rho)
    if np.all(cholesky_definite(_down(rho * eye - Ph - slack), _up(rho * eye - Pl + slack))):
        return rho
    hull = np.maximum(np.abs(Pl), np.abs(Ph)).max(axis=0) + slack.max(axis=0)
    return float(_up(hull.sum(axis=1)).max())


def _dominating(pl: np.ndarray, ph: np.ndarray) -> tuple[np.ndarray, float, float] | None:
    """(pi_bar, |rad h|, rho): standard parameters whose spatial inertia dominates that of every
    parameter vector in any of the pieces' enclosures [pl, ph] (P, 10): pi_bar = (m_hi + mu, mid h,
    mid I_o + (rho + |rad h|^2 / mu) I_3), rho from ``_inertia_slack``, mu = |rad h| (the difference is
    >= 0 by its Schur complement, ``folded_lambda_max``). None when an enclosure is not finite."""
    p_lo, p_hi = pl.min(axis=0), ph.max(axis=0)
    if not (np.all(np.isfinite(p_lo)) and np.all(np.isfinite(p_hi))):
        return None
    mid = 0.5 * (p_lo + p_hi)
    rad = _up(np.maximum(p_hi - mid, mid - p_lo))
    dh = float(_up(np.sqrt(_up(np.sum(_up(rad[1:4] ** 2))))))
    rho = _inertia_slack(pl[:, 4:10], ph[:, 4:10], mid[4:10])
    mu = dh  # kg, for a metre of lever: balances mu |v|^2 against |dh|^2 / mu |omega|^2
    extra = float(_up(np.array([dh * dh / mu]))[0]) if mu > 0 else 0.0
    bar = mid.copy()
    bar[0] = float(_up(_up(p_hi[:1]) + mu)[0])
    for i in (4, 6, 9):  # the diagonal of I_o
        bar[i] = float(_up(_up(mid[i : i + 1] + rho) + extra)[0])
    return bar, dh, rho


FOLD_PIECES = 256
"""Sub-intervals of the leaf's range over which its carried parameters are enclosed (their hull)."""


@dataclass(frozen=True, eq=False)
class FoldedLeaf:
    """The fold of ``folded_lambda_max``'s lemma: the leaf joint, eps, the second term
    J_n + (1 + 1/eps) D_nn (rounded up) and M~ on boxes of the coordinates ``coords`` it depends on."""

    leaf: int
    eps: float
    second: float
    M_folded: MatrixBoxes
    coords: tuple[int, ...]
    rho: float
    dh: float
    rest: tuple[spatial.JointInfo, ...]
    rest_params: np.ndarray
    rest_armature: np.ndarray

    @classmethod
    def build(cls, robot: RLEDRobot, target: float) -> FoldedLeaf | None:
        """The fold with eps such that the second term is ``target`` (None when the robot has no leaf
        joint with a parent, or its own inertia J_n + D_nn reaches ``target``, or M~ is constant)."""
        leaf = _leaf(robot)
        if leaf is None:
            return None
        model = robot.model
        specs = spatial.joint_infos(model)
        q = ca.SX.sym("q", robot.n)
        transforms = spatial.joint_transforms(specs, q)
        params = spatial.model_standard_parameters(model)
        J = np.asarray(model.armature, float)
        k_leaf = next(k for k, jt in enumerate(specs) if jt.index == leaf.index)
        S = np.asarray(spatial.motion_subspace(leaf)).ravel()
        I_n = np.asarray(spatial.inertia_matrix(params[10 * k_leaf : 10 * k_leaf + 10]))
        D_up = float(S @ I_n @ S) * (1 + 64 * _EPS) + 64 * _EPS * float(np.abs(I_n).max())
        J_n = float(J[leaf.idx_v])
        if not target > J_n + D_up:
            return None
        weight = 1.0 + 1.0 / ((target - J_n) / D_up - 1.0)  # 1 + eps
        eps = weight - 1.0  # exact (Sterbenz): the same eps in both terms
        second = float(_up(np.array([J_n + float(_up(_up(1.0 + _up(np.array([1.0 / eps]))) * D_up)[0])]))[0])
        pf = composite.folded_leaf(specs, transforms, params, leaf.index, weight)
        t = ca.SX.sym("t", 1)
        pieces = BatchFunction(ca.Function("folded", [t], [ca.substitute(pf, q[leaf.idx_v], t)]))
        lo_q, hi_q = robot.position_limits()
        edges = np.linspace(lo_q[leaf.idx_v], hi_q[leaf.idx_v], FOLD_PIECES + 1)
        edges[-1] = hi_q[leaf.idx_v]
        pl, ph = pieces(edges[:-1, None], edges[1:, None])
        dominated = _dominating(pl, ph)
        if dominated is None:
            return None
        bar, dh, rho = dominated
        k_parent = next(k for k, jt in enumerate(specs) if jt.index == leaf.parent)
        rest = [jt for jt in specs if jt.index != leaf.index]
        rest_params = np.concatenate(
            [
                bar if k == k_parent else params[10 * k : 10 * k + 10]
                for k, jt in enumerate(specs)
                if jt.index != leaf.index
            ]
        )
        keep = [jt.idx_v for jt in rest]
        M_t = composite.crba(rest, transforms, rest_params, J[keep])
        coords = [i for i in keep if ca.depends_on(M_t, q[i])]
        if not coords:
            return None
        x = ca.SX.sym("x", len(coords))
        mt = MatrixBoxes.build(ca.Function("M_folded", [x], [ca.substitute(M_t, q[coords], x)]))
        log.info(
            "folded joint %d into %d: eps %.3g, second term %.6g, |rad h| %.3g, rho %.3g",
            leaf.index,
            leaf.parent,
            eps,
            second,
            dh,
            rho,
        )
        return cls(leaf.idx_v, eps, second, mt, tuple(coords), rho, dh, tuple(rest), rest_params, J[keep].copy())


def folded_lambda_max(
    robot: RLEDRobot,
    mb: MatrixBoxes,
    joints: tuple[int, ...],
    lo: np.ndarray,
    hi: np.ndarray,
    gap: float = bb.DEFAULT_GAP,
    budget: int = bb.DEFAULT_BUDGET,
    name: str = "",
    progress: Callable[[int], None] | None = None,
    samples: int = 4096,
    seed: int = 0,
    batch: int = bb.DEFAULT_BATCH,
) -> bb.Extremum | None:
    """Certified sup_q lambda_max(M(q)) over the box [lo, hi] of the active joints ``joints`` with the
    last leaf joint's body folded into its parent (one coordinate fewer), or None when that does not
    apply (no leaf, M independent of it, fewer than two coordinates left, or the leaf's own inertia
    too large).

    Lemma (M = D + J of (1)-(3)). Let n be a leaf joint (no children) with parent body P, I_n >= 0 its
    body's spatial inertia and v_n = X(q_n) V_P + S_n qd_n its twist. For every eps > 0,
    v_n^T I_n v_n <= (1 + eps) (X V_P)^T I_n (X V_P) + (1 + 1/eps) D_nn qd_n^2, D_nn = S_n^T I_n S_n
    ((a + b)^T I (a + b) <= (1 + eps) a^T I a + (1 + 1/eps) b^T I b for I >= 0). The first term is the
    kinetic energy of body n rigidly attached to P at the angle q_n, with its parameters scaled by
    1 + eps: P's standard parameters become pi(q_n) = pi_P + (1 + eps) pi_n->P(q_n)
    (``robot_models.composite.folded_leaf``). Take a single spatial inertia I(pi_bar) >= I(pi(q_n)) for
    every q_n of its range: from the enclosure [pi] over the range, pi_bar = (m_hi + mu, mid h,
    mid I_o + (rho + |rad h|^2 / mu) I_3), rho >= ||rad I_o||_2 (Gershgorin), mu = |rad h|; the
    difference [[(m_bar - m) I, -[dh]x], [[dh]x, I_bar - I_o]] is then >= 0 by its Schur complement. So
    x^T M(q) x <= x_H^T M~(q_H) x_H + (J_n + (1 + 1/eps) D_nn) qd_n^2, M~ the mass matrix (with rotor
    inertias) of the robot without joint n whose body P has the parameters pi_bar, a function of the
    other joints only, and

        lambda_max(M(q)) <= max(sup_{q_H} lambda_max(M~(q_H)), J_n + (1 + 1/eps) D_nn).

    eps is chosen so that the second term is r (1 + gap / 2), r the sampled and refined sup; the first
    is enclosed by ``definite.extremal_eigen`` on M~'s boxes (one coordinate fewer), with the inner end
    from M itself: certified Rayleigh quotients of M at the boxes' midpoints completed by the sampled
    maximiser's q_n. On ur5 and panda the last body turns about its own axis with its centre of mass on
    or near it, so pi(q_n) barely moves and the fold costs little.

    M~ is then searched through ``ShoulderRelaxation`` (no first two joints) and, where it applies,
    ``RollRelaxation`` (no third joint either), whose bounds ``widen`` turns back into M~'s; their
    probes set the shoulder angle their top eigenvector names. With a pencil (``mb.pencil(K)``) every
    term is in units of K: the second one is (J_n + (1 + 1/eps) D_nn) / K_n and the searched matrix is
    the pencil with K at its rows.
    """
    bb._check_search("sup", gap, budget)
    lo, hi = bb._check_box(lo, hi)
    leaf = _leaf(robot)
    if leaf is None or leaf.idx_v not in joints:
        return None
    x_star, ref, _ = reference_point(mb, "sup", lo, hi, samples, seed)
    K = mb.weights  # a pencil (M, K): the lemma's terms in units of K
    K_n = float(K[leaf.idx_v])
    fold = FoldedLeaf.build(robot, ref * (1 + gap / 2) * K_n)
    if fold is None or len(fold.coords) < 2:
        return None
    second = float(_up(np.array([fold.second / K_n]))[0])
    lo_q, hi_q = robot.position_limits()
    shoulder = ShoulderRelaxation.build(robot, fold.rest, fold.rest_params, fold.rest_armature)
    roll = RollRelaxation.build(robot, shoulder) if shoulder is not None else None
    if roll is not None and shoulder is not None and K[roll.rows[0]] != K[shoulder.shoulder]:
        roll = None  # a pencil whose first two joints' K differ: the rotated zeta mixes them
    if roll is not None:
        searched, coords, rows = roll.N, roll.coords, roll.rows
    elif shoulder is not None:
        searched, coords, rows = shoulder.N, shoulder.coords, shoulder.rows
    else:
        searched, coords, rows = fold.M_folded, fold.coords, tuple(jt.idx_v for jt in fold.rest)
    if mb.metric is not None:
        searched = searched.pencil(K[list(rows)])
    active = {j: k for k, j in enumerate(joints)}
    box_lo = np.array([lo[active[j]] if j in active else lo_q[j] for j in coords])
    box_hi = np.array([hi[active[j]] if j in active else hi_q[j] for j in coords])
    to_active = [(c, active[j]) for c, j in enumerate(coords) if j in active]

    embedding = _Embedding(x_star, tuple(to_active))  # the sampled maximiser, the folded robot's coordinates set

    def full(c: np.ndarray) -> np.ndarray:
        pts = embedding.full(c)
        if shoulder is not None and shoulder.shoulder in active:  # the angle at which M reaches N's value
            k = active[shoulder.shoulder]
            top = searched.eigh(searched.point(c))[1][:, :, -1]
            if roll is None:
                z = top[:, :2]
            else:  # zeta = O(q3) xi at the roll angle the point has
                q3 = pts[:, active[roll.roll]] if roll.roll in active else np.zeros(pts.shape[0])
                z = roll.shoulder_z(top[:, :3], q3)
            pts[:, k] = shoulder.shoulder_angle(z, lo[k], hi[k])
        return pts

    def probe(c: np.ndarray) -> Pair:
        return midpoint_rayleigh(mb, "sup", full(c))[0]

    x0 = np.clip(np.array([x_star[active[j]] if j in active else 0.0 for j in coords]), box_lo, box_hi)
    r = extremal_eigen(
        searched,
        "sup",
        box_lo,
        box_hi,
        gap,
        budget,
        name=name,
        progress=progress,
        samples=samples,
        seed=seed,
        batch=batch,
        probe=probe,
        reference=(x0, ref),
    )
    relaxed = r.upper if roll is None else roll.widen(r.upper, float(K.min()))
    upper = max(relaxed if shoulder is None else shoulder.widen(relaxed, float(K.min())), second)
    g = bb.relative_gap(r.lower, upper)
    best = full(np.asarray(r.argbest)[None])[0]
    return bb.Extremum(
        "sup", r.lower, upper, g, gap, r.boxes, bool(g <= gap), best, embedding.box(lo, hi, r.worst_box), name
    )


def _trig_form_bound(e: ca.Function) -> float:
    """sup_t ||e(t)||_F for a function of one angle of the form e(t) = A cos t + B sin t + C (any
    matrix built linearly from a rotation about one axis by t, as joint transforms are): the
    coefficients follow from e at 0, pi/2 and pi (enclosed, pi as [math.pi, next double]), and
    ||e(t)|| <= ||A|| + ||B|| + ||C||."""
    t_lo = np.array([[0.0], [math.pi / 2], [math.pi]])
    t_hi = np.nextafter(t_lo, np.inf)
    t_hi[0] = 0.0
    el, eh = BatchFunction(e)(t_lo, t_hi)
    (e0l, e0h), (e1l, e1h), (e2l, e2h) = ((el[k], eh[k]) for k in range(3))
    half = np.full(el.shape[1], 0.5)
    cl, ch = _mul(*_add(e0l, e0h, e2l, e2h), half, half)  # C
    al, ah = _mul(*_sub(e0l, e0h, e2l, e2h), half, half)  # A
    bl, bh = _sub(e1l, e1h, cl, ch)  # B
    total = 0.0
    for lo_, hi_ in ((al, ah), (bl, bh), (cl, ch)):
        norm = float(_up(np.sqrt(_up(np.sum(_up(np.maximum(np.abs(lo_), np.abs(hi_)) ** 2))))))
        total = float(_up(np.array([total + norm]))[0])
    return total


def _relaxed_form(
    W: ca.SX,
    T: np.ndarray,
    offset: np.ndarray,
    q: ca.SX,
    below: list[int],
    lo_q: np.ndarray,
    hi_q: np.ndarray,
    err: float,
    eta: float,
    name: str,
) -> tuple[MatrixBoxes, list[int], float] | None:
    """What ``ShoulderRelaxation`` and ``RollRelaxation`` search: (N on boxes of the coordinates it
    depends on, those velocity indices, (1 + 1/eta) s_W err^2) for N = T^T W T + diag(offset), s_W
    Gershgorin's bound of lambda_max(W) over the whole box of the joints ``below``; None when N is
    constant."""
    N = ca.mtimes([ca.DM(T.T), W, ca.DM(T)]) + ca.diag(ca.DM(offset))
    coords = [i for i in below if ca.depends_on(N, q[i])]
    if not coords:
        return None
    w_coords = [i for i in below if ca.depends_on(W, q[i])] or coords
    xw = ca.SX.sym("xw", len(w_coords))
    W_fn = BatchFunction(ca.Function(f"{name}_W", [xw], [ca.densify(ca.substitute(ca.vec(W), q[w_coords], xw))]))
    wl, wh = W_fn(lo_q[w_coords][None], hi_q[w_coords][None])
    m = W.shape[0]
    s_W = float(_up(np.maximum(np.abs(wl), np.abs(wh)).reshape(m, m).sum(axis=1)).max())  # >= lambda_max(W)
    extra = float(_up(np.array([(1 + 1 / eta) * s_W * err * err]))[0])
    x = ca.SX.sym("x", len(coords))
    return MatrixBoxes.build(ca.Function(name, [x], [ca.substitute(N, q[coords], x)])), coords, extra


def _widened(upper: float, factor: float, extra: float, metric_min: float) -> float:
    """factor * upper + extra / metric_min rounded up: a relaxation's sup back to the matrix it bounds
    (of the pencils, with metric_min = min K)."""
    e = float(_up(np.array([extra / metric_min]))[0])
    return float(_up(np.array([float(_up(np.array([upper * factor]))[0]) + e]))[0])


SHOULDER_ETA = 1e-9
"""The weight eta of ``ShoulderRelaxation``'s perturbation bound: the relaxed sup is widened by a
relative eta plus (1 + 1/eta) sup lambda_max(W) |e|^2, |e| a few ulps."""


@dataclass(frozen=True, eq=False)
class ShoulderRelaxation:
    """sup over the second joint of lambda_max(M) as one eigenvalue problem without it.

    Lemma (a chain whose first joint j1 has a single child j2, both revolute; D = sum_b J_b^T I_b J_b,
    I_b >= 0). In j2's body frame the twist of j1 is V(q2) = blockdiag(R, R)(q2) V0, R the rotation
    about j2's axis a (through that frame's origin), so V(q2) = C + cos q2 P1 + sin q2 P2 with
    P1 = blockdiag(I - a a^T) V0, P2 = blockdiag([a]x) V0 and C = blockdiag(a a^T) V0, the part the
    rotation leaves fixed. When C = 0 (the shoulder axes cross at right angles, or j2's axis meets
    j1's with an offset along it: ur5 and panda), body j2 moves with V2 = P1 z_1 + P2 z_2 + S2 qd_2,
    z = qd_1 (cos q2, sin q2), |z| = |qd_1|, and the rest of the robot is the subtree of j2, whose
    kinetic energy y^T W(q_L) y, y = (V2, qd_L), does not depend on q1 or q2 (``subtree_inertia``).
    With body j1's own c1 qd_1^2 (c1 = S1^T I_1 S1) and the rotor inertias,

        x^T M(q) x = xi^T N(q_L) xi,  xi = (z, qd_2, qd_L), |xi| = |x|,
        N = T^T W T + diag(c1 + J_1, c1 + J_1, J_2, J_L),  T = blockdiag([P1 P2 S2], I),

    so lambda_max(M(q)) <= lambda_max(N(q_L)) for every q2, with equality at the q2 whose (cos, sin)
    is the direction of z in N's top eigenvector when j2's range covers at least pi (z or -z is then
    reached): the search loses the first two joints at no cost. (With a pencil (M, K) the same holds
    for (N, K_N), K_N = K at ``rows``, since x^T K x = xi^T K_N xi.) Rounding: P1 and P2 are doubles
    and C is not exactly 0; e(q2) = V(q2) - cos q2 P1 - sin q2 P2 is again of the form
    A cos q2 + B sin q2 + C, enclosed from e at 0, pi/2 and pi, so |e| <= |A| + |B| + |C| (a few ulps).
    Then for any eta > 0, y^T W y <= (1 + eta) y0^T W y0 + (1 + 1/eta) s_W |e|^2 qd_1^2 (W >= 0, s_W
    a Gershgorin bound of lambda_max(W) over the box), hence lambda_max(M) <= (1 + eta)
    lambda_max(N) + (1 + 1/eta) s_W |e|^2 (``widen``). Fields: N on boxes of ``coords`` (velocity
    indices below j2 it depends on), j2's velocity index, [P1 P2], eta and the absolute widening, and
    the joint of each row of N.
    """

    N: MatrixBoxes
    coords: tuple[int, ...]
    shoulder: int
    P: np.ndarray
    eta: float
    extra: float
    rows: tuple[int, ...]
    specs: tuple[spatial.JointInfo, ...]
    params: np.ndarray
    armature: np.ndarray
    weights: np.ndarray

    @classmethod
    def build(
        cls,
        robot: RLEDRobot,
        specs: tuple[spatial.JointInfo, ...] | list[spatial.JointInfo],
        params: np.ndarray,
        armature: np.ndarray,
    ) -> ShoulderRelaxation | None:
        """For the chain ``specs`` (standard parameters ``params``, rotor inertias ``armature``), or
        None when the lemma does not apply: the first joint must be revolute with exactly one child,
        revolute too, whose range covers at least pi and whose rotation carries the first joint's twist
        around (no component that it leaves fixed)."""
        specs = list(specs)
        firsts = [jt for jt in specs if jt.parent == 0]
        if len(firsts) != 1 or not firsts[0].revolute:
            return None
        j1 = firsts[0]
        kids = [jt for jt in specs if jt.parent == j1.index]
        if len(kids) != 1 or not kids[0].revolute:
            return None
        j2 = kids[0]
        lo_q, hi_q = robot.position_limits()
        if not hi_q[j2.idx_v] - lo_q[j2.idx_v] >= math.pi:
            return None
        n = len(specs)
        pos = {jt.idx_v: k for k, jt in enumerate(specs)}
        q = ca.SX.sym("q", max(jt.idx_v for jt in specs) + 1)
        transforms = spatial.joint_transforms(specs, q)
        Jr, H = composite.root_jacobian(specs, transforms, j2.index)
        if sorted(H) != sorted([j1.idx_v, j2.idx_v]):
            return None
        V = Jr[:, H.index(j1.idx_v)]  # the first joint's twist in the second body's frame, a function of q2
        S2 = np.asarray(spatial.motion_subspace(j2)).ravel()
        a = S2[3:]
        V_fn = ca.Function("V1", [q[j2.idx_v]], [V])
        V0 = np.asarray(V_fn(0.0)).ravel()
        blk = lambda A: np.block([[A, np.zeros((3, 3))], [np.zeros((3, 3)), A]])
        P1 = blk(np.eye(3) - np.outer(a, a)) @ V0
        P2 = blk(np.asarray(spatial.skew(ca.DM(a)))) @ V0
        t = ca.SX.sym("t")
        # the rotation's sense in this frame convention: the one whose trig form matches
        err, sgn = min(
            (
                (_trig_form_bound(ca.Function("e", [t], [V_fn(t) - ca.cos(t) * P1 - sg * ca.sin(t) * P2])), sg)
                for sg in (1.0, -1.0)
            ),
            key=lambda pair: pair[0],  # the first on a tie
        )
        P2 = P2 * sgn
        if not (math.isfinite(err) and err <= 1e-9 * max(float(np.linalg.norm(V0)), 1.0)):
            return None  # the rotation leaves part of the twist fixed (e.g. parallel axes): no relaxation
        W, L = composite.subtree_inertia(specs, transforms, params, j2.index)
        k1 = pos[j1.idx_v]
        I1 = np.asarray(spatial.inertia_matrix(params[10 * k1 : 10 * k1 + 10]))
        S1 = np.asarray(spatial.motion_subspace(j1)).ravel()
        c1 = float(S1 @ I1 @ S1) * (1 + 64 * _EPS) + 64 * _EPS * float(np.abs(I1).max())
        T = np.zeros((6 + len(L), 3 + len(L)))
        T[:6, 0], T[:6, 1], T[:6, 2] = P1, P2, S2
        T[6:, 3:] = np.eye(len(L))
        J = np.asarray(armature, float)
        offset = np.concatenate([[c1 + J[k1]] * 2, [J[pos[j2.idx_v]]], [J[pos[i]] for i in L]])
        eta = SHOULDER_ETA
        relaxed = _relaxed_form(W, T, offset, q, L, lo_q, hi_q, err, eta, "N_shoulder")
        if relaxed is None or n < 3:
            return None
        Nb, coords, extra = relaxed
        log.info("shoulder relaxation below joint %d: |e| <= %.3g, N on %s", j2.index, err, coords)
        rows = (j1.idx_v, j1.idx_v, j2.idx_v, *L)
        P = np.column_stack([P1, P2])
        return cls(Nb, tuple(coords), j2.idx_v, P, eta, extra, rows, tuple(specs), params, J.copy(), offset[:3].copy())

    def widen(self, upper: float, metric_min: float = 1.0) -> float:
        """An upper bound of sup lambda_max(M) from one of sup lambda_max(N) (of the pencils (M, K) and
        (N, K_N), K_N = K at ``rows``, when ``metric_min`` = min K: x^T K x = xi^T K_N xi)."""
        return _widened(upper, 1 + self.eta, self.extra, metric_min)

    def shoulder_angle(self, z: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """The second joint's angles (numeric, clipped into [lo, hi]) at which M's top eigenvalue
        equals N's: the first two components z (N, 2) of N's top eigenvector are x_1 (cos q2, sin q2)
        for some q2 of a range of at least pi (taking -z if needed)."""
        ang = np.arctan2(z[:, 1], z[:, 0])
        for shift in (0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi):
            cand = ang + shift
            ang = np.where((ang < lo) | (ang > hi), np.where((cand >= lo) & (cand <= hi), cand, ang), ang)
        return np.clip(ang, lo, hi)


ROLL_ETA = 1e-9
"""The weight eta of ``RollRelaxation``'s perturbation bound (as ``SHOULDER_ETA``)."""


def _gram_defect(lo: np.ndarray, hi: np.ndarray) -> float:
    """sup ||X^T X - I||_F over the interval matrix [lo, hi] (k x k), in interval arithmetic."""
    k = lo.shape[1]
    total = 0.0
    for i in range(k):
        for j in range(k):
            sl, sh = np.zeros(1), np.zeros(1)
            for r in range(lo.shape[0]):
                pl, ph = _mul(lo[r : r + 1, i], hi[r : r + 1, i], lo[r : r + 1, j], hi[r : r + 1, j])
                sl, sh = _add(sl, sh, pl, ph)
            d = float(i == j)
            mag = max(abs(float(sl[0]) - d), abs(float(sh[0]) - d))
            total = float(_up(np.array([total + float(_up(np.array([mag * mag]))[0])]))[0])
    return float(_up(np.sqrt(np.array([total])))[0])


@dataclass(frozen=True, eq=False)
class RollRelaxation:
    """After the shoulder relaxation, the third joint's rotation relaxed away when it turns about an
    axis through the point body 2 rotates about (an upper-arm roll: panda).

    Lemma. In ``ShoulderRelaxation``'s coordinates xi = (z, qd_2) body j2 moves with V2 = T0 xi,
    T0 = [P1 P2 S2]; when T0's twists are the rotations about one point (T0's linear part is
    -[c]x of its angular part A_2, as for panda, whose first two axes cross) and the third joint j3
    turns about an axis through that point, V3 = X(q3) V2 = B(q3) xi with B(q3) = B0 O(q3),
    O(q3) = A0^T A(q3), A the angular part of B and A0 = A(0) (a rotation about an axis through the
    point maps the rotations about it to themselves). With zeta = O(q3) xi, the kinetic energy of
    j3's subtree is y3^T W3(q_L') y3, y3 = (B0 zeta + S3 qd_3, qd_L'), independent of q3, and the
    rest is xi^T Omega xi, Omega = diag(c1 + J_1, c1 + J_1, J_2) + T0^T I_2 T0 (body j2 and the first
    two rotor inertias), <= lambda_max(Omega) |xi|^2. So for every q3

        xi_full^T N xi_full <= psi^T N3(q_L') psi,  psi = (zeta, qd_3, qd_L'),
        N3 = diag(w I_3, J_3, J_L') + T3^T W3 T3,  T3 = blockdiag([B0 S3], I),  w >= lambda_max(Omega),

    and |psi| = |xi_full| when O is orthogonal: lambda_max(N) <= lambda_max(N3), which loses q3 at the
    cost of w - Omega only (panda: lambda(Omega) in [1.010, 1.038]). Rounding, as in
    ``ShoulderRelaxation``: O is orthogonal up to delta = delta_2 + (1 + delta_2) delta_1 (delta_1 =
    ||A0 A0^T - I||, delta_2 = ||A(0)^T A(0) - I||, both in interval arithmetic; the joint's own
    rotation is exactly orthogonal because its axis is a coordinate axis), w is taken >= lambda_max(Omega)
    / (1 - delta), and e(q3) = B(q3) - B0 O(q3) (a trig form, ``_trig_form_bound``) enters with
    eta as there: lambda_max(N) <= (1 + eta)(1 + delta) lambda_max(N3) + (1 + 1/eta) s_W3 |e|^2.
    With a pencil the first three rows of N3 carry K_1, which needs K_1 = K_2 (``rows``).
    """

    N: MatrixBoxes
    coords: tuple[int, ...]
    roll: int
    rows: tuple[int, ...]
    factor: float
    extra: float
    B: ca.Function
    A0: np.ndarray

    @classmethod
    def build(cls, robot: RLEDRobot, shoulder: ShoulderRelaxation) -> RollRelaxation | None:
        """The relaxation below ``shoulder``'s chain, or None where the lemma does not apply."""
        specs = list(shoulder.specs)
        params, J = shoulder.params, shoulder.armature
        pos = {jt.idx_v: k for k, jt in enumerate(specs)}
        by_v = {jt.idx_v: jt for jt in specs}
        j2 = by_v[shoulder.shoulder]
        kids = [jt for jt in specs if jt.parent == j2.index]
        if len(kids) != 1 or not kids[0].revolute:
            return None
        j3 = kids[0]
        a3 = np.asarray(j3.axis, float)
        if not (np.count_nonzero(a3) == 1 and float(np.abs(a3).max()) == 1.0):
            return None  # the exact orthogonality of the joint's rotation needs a coordinate axis
        q = ca.SX.sym("q", max(jt.idx_v for jt in specs) + 1)
        transforms = spatial.joint_transforms(specs, q)
        R3, p3 = transforms[j3.index]
        S2 = np.asarray(spatial.motion_subspace(j2)).ravel()
        T0 = np.column_stack([shoulder.P, S2])
        t = ca.SX.sym("t")
        Bq = ca.horzcat(*[spatial.motion_inv(R3, p3, ca.DM(T0[:, k])) for k in range(3)])
        B_t = ca.Function("B_roll", [t], [ca.substitute(Bq, q[j3.idx_v], t)])
        B0 = np.asarray(B_t(0.0))
        A0 = B0[3:]
        al, ah = BatchFunction(ca.Function("A_roll", [t], [ca.vec(B_t(t)[3:, :])]))(np.zeros((1, 1)), np.zeros((1, 1)))
        delta_2 = _gram_defect(al.reshape(3, 3).T, ah.reshape(3, 3).T)  # vec is column-major
        delta_1 = _gram_defect(A0.T.copy(), A0.T.copy())  # ||A0 A0^T - I||
        delta = float(_up(np.array([delta_2 + (1 + delta_2) * delta_1]))[0])
        if not delta < 1e-9:
            return None
        err = _trig_form_bound(
            ca.Function("e_roll", [t], [B_t(t) - ca.mtimes([ca.DM(B0), ca.DM(A0.T), B_t(t)[3:, :]])])
        )
        if not (math.isfinite(err) and err <= 1e-9 * max(float(np.abs(B0).max()), 1.0)):
            return None  # the rotation does not keep the upstream twists (its axis misses their point)
        k2 = pos[j2.idx_v]
        I2 = np.asarray(spatial.inertia_matrix(params[10 * k2 : 10 * k2 + 10]))
        Omega = np.diag(shoulder.weights) + T0.T @ I2 @ T0
        margin = 1e-12 * (float(np.abs(Omega).sum()) + 1.0)  # covers the products' and eigvalsh's rounding
        w = float(
            _up(np.array([(float(np.linalg.eigvalsh(Omega)[-1]) + margin) / _down(np.array([1.0 - delta]))[0]]))[0]
        )
        W3, L3 = composite.subtree_inertia(specs, transforms, params, j3.index)
        T3 = np.zeros((6 + len(L3), 4 + len(L3)))
        T3[:6, :3] = B0
        T3[:6, 3] = np.asarray(spatial.motion_subspace(j3)).ravel()
        T3[6:, 4:] = np.eye(len(L3))
        offset = np.concatenate([[w] * 3, [J[pos[j3.idx_v]]], [J[pos[i]] for i in L3]])
        lo_q, hi_q = robot.position_limits()
        relaxed = _relaxed_form(W3, T3, offset, q, L3, lo_q, hi_q, err, ROLL_ETA, "N_roll")
        if relaxed is None:
            return None
        Nb, coords, extra = relaxed
        factor = float(_up(np.array([(1 + ROLL_ETA) * float(_up(np.array([1 + delta]))[0])]))[0])
        j1 = shoulder.rows[0]
        log.info(
            "roll relaxation below joint %d: delta %.3g, |e| <= %.3g, w %.6g, N3 on %s", j3.index, delta, err, w, coords
        )
        return cls(Nb, tuple(coords), j3.idx_v, (j1, j1, j1, j3.idx_v, *L3), factor, extra, B_t, A0.copy())

    def widen(self, upper: float, metric_min: float = 1.0) -> float:
        """An upper bound of sup lambda_max(N) (the shoulder's) from one of sup lambda_max(N3)."""
        return _widened(upper, self.factor, self.extra, metric_min)

    def shoulder_z(self, zeta: np.ndarray, q3: np.ndarray) -> np.ndarray:
        """The shoulder's z (N, 2) for N3's zeta (N, 3) at the roll angles q3 (numeric): xi = O^T zeta."""
        B = np.asarray(self.B.map(q3.size)(np.asarray(q3, float)[None]))  # 6 x 3N, the batch in one call
        A = B.reshape(6, q3.size, 3).transpose(1, 0, 2)[:, 3:]
        O = np.einsum("ij,njk->nik", self.A0.T, A)
        xi = np.einsum("nji,nj->ni", O, zeta)
        return xi[:, :2]
