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
    extremal_eigen,
    ladder,
    midpoint_rayleigh,
    prove_levels,
    reference_point,
)
from .interval_batch import Pair, _down, _up

log = logging.getLogger(__name__)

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
    a_heavy: float
    J_light: np.ndarray
    s_bound: float
    W: MatrixBoxes
    coords: tuple[int, ...]
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def build(cls, robot: RLEDRobot, root: int, budget: int = 4096) -> FreedSubtree:
        """W(q_L) and the certified s over the joint box (``budget`` boxes for s)."""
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
        return cls(
            root,
            tuple(heavy),
            tuple(light),
            float(J[heavy].min()),
            J[light].copy(),
            float(s.upper),
            MatrixBoxes.build(W_fn),
            tuple(coords),
            lo[coords].copy(),
            hi[coords].copy(),
        )

    def offsets(self, levels: np.ndarray) -> Pair:
        """(lower, upper) ends of the diagonal diag(p(t) I_6, J_L - t) added to W for each level t,
        (levels, 6 + |L|); p(t) = (a_H - t) / s rounded down (the lemma needs only p <= (a_H - t) / s)."""
        if np.any(levels >= self.a_heavy):
            raise ValueError(f"levels must lie below a_H = {self.a_heavy} (the heavy joints' rotor inertias)")
        p = np.maximum(_down(_down(self.a_heavy - levels) / _up(np.array([self.s_bound]))), 0.0)
        pp = np.repeat(p[:, None], 6, axis=1)
        shift = self.J_light[None, :] - levels[:, None]
        return np.hstack([pp, _down(shift)]), np.hstack([pp, _up(shift)])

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


def choose_root(robot: RLEDRobot, level: float) -> int | None:
    """The deepest joint k whose split leaves every joint outside its strict subtree with a rotor inertia
    above ``level`` (and at least one joint below it); None when there is none."""
    model = robot.model
    joints = spatial.joint_infos(model)
    by_index = {jt.index: jt for jt in joints}
    J = np.asarray(model.armature, float)
    best: tuple[int, int] | None = None
    for jt in joints:
        below = [j for j in joints if jt.index in composite.ancestors(j, by_index)]
        heavy = [j.idx_v for j in joints if j not in below]
        if below and J[heavy].min() > level:
            depth = len(composite.ancestors(jt, by_index))
            if best is None or depth > best[0]:
                best = (depth, jt.index)
    return None if best is None else best[1]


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
    root = choose_root(robot, float(levels.max()))
    if root is None:
        return None
    fs = FreedSubtree.build(robot, root)
    active = {j: k for k, j in enumerate(joints)}
    to_active = [(c, active[j]) for c, j in enumerate(fs.coords) if j in active]  # M ignores the others
    eye = np.eye(fs.W.n)
    mid_add = 0.5 * np.add(*fs.offsets(levels[1:2]))[0]

    def full(points: np.ndarray) -> np.ndarray:
        """The sampled minimiser with its light coordinates set to ``points`` (N, |coords|)."""
        out = np.repeat(x_star[None], points.shape[0], axis=0)
        for c, k in to_active:
            out[:, k] = points[:, c]
        return out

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
    wl, wh = lo.copy(), hi.copy()
    for c, k in to_active:
        wl[k], wh[k] = r.worst_box.lo[c], r.worst_box.hi[c]
    return bb.Extremum(
        "inf",
        r.lower,
        r.upper,
        r.gap,
        r.target_gap,
        r.boxes,
        r.certified,
        full(np.asarray(r.argbest)[None])[0],
        bb.Box(wl, wh),
        name,
    )
