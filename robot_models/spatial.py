"""Spatial algebra in CasADi over a ``pinocchio.Model``: joint transforms, RNEA and ABA.

Motions and forces use Pinocchio's ordering, linear part first: v = [v_lin; omega],
f = [force; moment]. Each body's inertia enters through its 10 standard parameters
pi = [m, m c, I_o] (I_o about the joint frame origin), so the same recursion serves the
numeric model (pi constant) and the regressor (pi symbolic).

Every quantity is expressed in the local frame of its joint (Pinocchio's LOCAL convention), and
the expression graphs are kept lean by construction: joint placements are cleaned of round-off
(``clean_placement``), a joint rotation about a coordinate axis is written with its exact zeros
and ones, and symmetric 6 x 6 articulated inertias are computed on their upper triangle only.
CasADi's SX drops products with exact 0 and 1 as they are built, so structure costs nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeAlias, cast

import casadi as ca
import numpy as np
import pinocchio as pin

Expr: TypeAlias = ca.SX | ca.DM
"""A CasADi matrix, symbolic or numeric: the recursions mix constant placements, subspaces and
parameters (DM) with expressions in q (SX); CasADi's stub types an SX-DM mix as SX."""

_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC_AXES = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0), "JointModelPZ": (0.0, 0.0, 1.0)}


PLACEMENT_TOLERANCE = 1e-10
"""Placement entries (rotation entries, translations in metres) closer than this to 0, +1 or -1 are
taken as exactly that value: rpy = +-pi/2 in a URDF leaves cos(pi/2) = 6e-17 (4.9e-12 in ur5's
URDF, which writes pi/2 to 12 digits), which would stay in the graph as real multiplications. The
change of the model is below 1e-10 per entry, far below the 1e-9 relative agreement with Pinocchio."""


def clean_placement(
    rotation: np.ndarray, translation: np.ndarray, tol: float = PLACEMENT_TOLERANCE
) -> tuple[np.ndarray, np.ndarray]:
    """The placement with entries within ``tol`` of 0, +1 or -1 set to that exact value.

    The rotation is kept as given when the cleaned one would not be orthonormal to 1e-12 (a
    rotation whose entries only look like a permutation).
    """

    def snap(values: np.ndarray) -> np.ndarray:
        out = np.array(values, dtype=float, copy=True)
        for target in (0.0, 1.0, -1.0):
            out[np.abs(out - target) <= tol] = target
        return out

    R = snap(rotation)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-12:
        R = np.array(rotation, dtype=float)
    return R, snap(translation)


class UnsupportedJointError(ValueError):
    """The model has a joint the symbolic recursion does not handle."""


@dataclass(frozen=True)
class JointInfo:
    """One 1-DoF joint: its parent, placement in the parent frame, type and unit axis."""

    name: str
    index: int  # Pinocchio joint id (1..njoints-1)
    parent: int  # Pinocchio joint id of the parent (0 = universe)
    idx_v: int
    revolute: bool
    axis: np.ndarray
    rotation: np.ndarray  # jointPlacements[i].rotation, cleaned (clean_placement)
    translation: np.ndarray  # jointPlacements[i].translation, cleaned


def joint_infos(model: pin.Model) -> list[JointInfo]:
    """Parse the joints of a fixed-base model, rejecting any that are not 1-DoF revolute/prismatic."""
    infos: list[JointInfo] = []
    for i in range(1, model.njoints):
        jmodel = model.joints[i]
        kind = jmodel.shortname()
        name = model.names[i]
        if kind in _REVOLUTE_AXES:
            revolute, axis = True, np.array(_REVOLUTE_AXES[kind])
        elif kind in _PRISMATIC_AXES:
            revolute, axis = False, np.array(_PRISMATIC_AXES[kind])
        elif kind == "JointModelRevoluteUnaligned":
            revolute, axis = True, np.array(jmodel.extract().axis, dtype=float)
        elif kind == "JointModelPrismaticUnaligned":
            revolute, axis = False, np.array(jmodel.extract().axis, dtype=float)
        else:
            hint = {
                "JointModelFreeFlyer": "a floating base; fix the base (load the URDF without a root joint)",
                "JointModelSpherical": "a spherical joint; replace it by three revolute joints",
                "JointModelSphericalZYX": "a spherical joint; replace it by three revolute joints",
                "JointModelPlanar": "a planar joint; replace it by two prismatic and one revolute joint",
                "JointModelTranslation": "a 3-DoF translation; replace it by three prismatic joints",
            }.get(kind)
            if hint is None and kind.startswith("JointModelRUB"):
                hint = "a continuous (unbounded) revolute joint; give it position limits in the URDF (type revolute)"
            raise UnsupportedJointError(
                f"joint {name!r} (id {i}) has type {kind}: {hint or 'not a 1-DoF revolute or prismatic joint'}; "
                "only revolute and prismatic joints (any axis) are supported"
            )
        if jmodel.nq != 1 or jmodel.nv != 1:
            raise UnsupportedJointError(f"joint {name!r} has nq={jmodel.nq}, nv={jmodel.nv}; expected 1-DoF")
        axis = axis / np.linalg.norm(axis)
        placement = model.jointPlacements[i]
        rotation, translation = clean_placement(placement.rotation, placement.translation)
        infos.append(
            JointInfo(
                name=name,
                index=i,
                parent=int(model.parents[i]),
                idx_v=int(jmodel.idx_v),
                revolute=revolute,
                axis=axis,
                rotation=rotation,
                translation=translation,
            )
        )
    return infos


def skew(x: Expr) -> Expr:
    """The cross-product matrix of a 3-vector."""
    return ca.vertcat(
        ca.horzcat(0, -x[2], x[1]),
        ca.horzcat(x[2], 0, -x[0]),
        ca.horzcat(-x[1], x[0], 0),
    )


def _rodrigues(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    # R = k k^T + cos (I - k k^T) + sin [k]x: for a coordinate axis k k^T and I - k k^T hold exact
    # zeros and ones, so the rotation has its two trigonometric entries and nothing else.
    kk = np.outer(axis, axis)
    return ca.DM(kk) + ca.cos(angle) * ca.DM(np.eye(3) - kk) + ca.sin(angle) * skew(ca.DM(axis))


def joint_transform(joint: JointInfo, qi: ca.SX) -> tuple[Expr, Expr]:
    """(R, p) of the joint frame in its parent frame: placement composed with the joint motion
    (a revolute joint's p and a prismatic joint's R are the placement's constants)."""
    R_p = ca.DM(joint.rotation)
    p_p = ca.DM(joint.translation)
    if joint.revolute:
        return R_p @ _rodrigues(joint.axis, qi), p_p
    return R_p, p_p + R_p @ (ca.DM(joint.axis) * qi)


def joint_transforms(joints: Sequence[JointInfo], q: ca.SX) -> dict[int, tuple[ca.SX, ca.SX]]:
    """(R, p) of every joint frame in its parent's frame, by Pinocchio joint id."""
    out: dict[int, tuple[ca.SX, ca.SX]] = {}
    for jt in joints:
        R, p = joint_transform(jt, q[jt.idx_v])
        out[jt.index] = (ca.SX(R), ca.SX(p))
    return out


def motion_subspace(joint: JointInfo) -> ca.DM:
    """The 6x1 motion subspace S of the joint, linear part first."""
    axis = ca.DM(joint.axis)
    zero = ca.DM.zeros(3, 1)
    return ca.vertcat(zero, axis) if joint.revolute else ca.vertcat(axis, zero)


def motion_inv(R: Expr, p: Expr, m: Expr) -> Expr:
    """Express in the child frame a motion given in the parent frame (Pinocchio's actInv)."""
    lin, ang = m[:3], m[3:]
    return ca.vertcat(R.T @ (lin - ca.cross(p, ang)), R.T @ ang)


def force_act(R: Expr, p: Expr, f: Expr) -> Expr:
    """Express in the parent frame a force given in the child frame (Pinocchio's act)."""
    lin = R @ f[:3]
    return ca.vertcat(lin, R @ f[3:] + ca.cross(p, lin))


def motion_cross(v: Expr, m: Expr) -> Expr:
    """v x m for motions."""
    return ca.vertcat(ca.cross(v[3:], m[:3]) + ca.cross(v[:3], m[3:]), ca.cross(v[3:], m[3:]))


def force_cross(v: Expr, f: Expr) -> Expr:
    """v x* f for a force f."""
    return ca.vertcat(ca.cross(v[3:], f[:3]), ca.cross(v[3:], f[3:]) + ca.cross(v[:3], f[:3]))


def inertia_times(pi: Expr, m: Expr) -> Expr:
    """Spatial inertia (standard parameters pi) times a motion m: linear in pi."""
    mass, h = pi[0], pi[1:4]
    I_o = ca.vertcat(
        ca.horzcat(pi[4], pi[5], pi[7]),
        ca.horzcat(pi[5], pi[6], pi[8]),
        ca.horzcat(pi[7], pi[8], pi[9]),
    )
    lin, ang = m[:3], m[3:]
    return ca.vertcat(mass * lin - ca.cross(h, ang), I_o @ ang + ca.cross(h, lin))


def inertia_matrix(pi: Sequence[float] | np.ndarray | ca.DM) -> ca.DM:
    """The 6x6 spatial inertia matrix of a body from its standard parameters."""
    cols = [inertia_times(ca.DM(pi), ca.DM(np.eye(6)[:, k])) for k in range(6)]
    return cast(ca.DM, ca.horzcat(*cols))  # numeric columns (DM in, DM out)


def motion_transform_matrix(R: Expr, p: Expr) -> ca.SX:
    """6x6 matrix X with X m = motion_inv(R, p, m); X^T maps child forces to the parent."""
    Rt = R.T
    return ca.vertcat(ca.horzcat(Rt, -Rt @ skew(p)), ca.horzcat(ca.SX.zeros(3, 3), Rt))


def model_standard_parameters(model: pin.Model) -> np.ndarray:
    """The 10 standard parameters of every body, stacked (10 * (njoints - 1))."""
    return np.concatenate([np.array(model.inertias[i].toDynamicParameters()) for i in range(1, model.njoints)])


def rnea(
    joints: Sequence[JointInfo],
    gravity: np.ndarray,
    q: ca.SX,
    v: ca.SX,
    a: Expr,
    body_parameters: Expr,
    armature: Expr,
    with_gravity: bool = True,
) -> ca.SX:
    """Recursive Newton-Euler: joint torques for (q, v, a), linear in the body parameters."""
    n = len(joints)
    zero6 = ca.SX.zeros(6, 1)
    a0 = ca.vertcat(-ca.DM(gravity), ca.DM.zeros(3, 1)) if with_gravity else zero6
    transforms: dict[int, tuple[Expr, Expr]] = {}
    vel: dict[int, Expr] = {0: zero6}
    acc: dict[int, Expr] = {0: a0}
    forces: dict[int, Expr] = {}
    for k, jt in enumerate(joints):
        i, j = jt.index, jt.idx_v
        R, p = joint_transform(jt, q[j])
        S = motion_subspace(jt)
        transforms[i] = (R, p)
        vj = S * v[j]
        vel[i] = motion_inv(R, p, vel[jt.parent]) + vj
        acc[i] = motion_inv(R, p, acc[jt.parent]) + S * a[j] + motion_cross(vel[i], vj)
        pi = body_parameters[10 * k : 10 * k + 10]
        forces[i] = inertia_times(pi, acc[i]) + force_cross(vel[i], inertia_times(pi, vel[i]))
    tau: list[Expr | None] = [None] * n
    for jt in reversed(joints):
        i, j = jt.index, jt.idx_v
        tau[j] = ca.dot(motion_subspace(jt), forces[i]) + armature[j] * a[j]
        if jt.parent > 0:
            R, p = transforms[i]
            forces[jt.parent] = forces[jt.parent] + force_act(R, p, forces[i])
    return ca.vertcat(*cast("list[Expr]", tau))  # every joint's entry is set above


def symmetric(entry: Callable[[int, int], Expr]) -> ca.SX:
    """The 6 x 6 symmetric matrix whose upper-triangle entries (r <= c) are ``entry(r, c)``."""
    rows: list[list[Expr | None]] = [[None] * 6 for _ in range(6)]
    for r in range(6):
        for c in range(r, 6):
            rows[r][c] = rows[c][r] = entry(r, c)
    return ca.vertcat(*[ca.horzcat(*cast("list[Expr]", row)) for row in rows])  # every entry is set above


def inertia_to_parent(I: Expr, R: Expr, p: Expr) -> ca.SX:
    """X^T I X for a symmetric 6 x 6 inertia I in the child frame, X = motion_transform_matrix(R, p).

    By blocks, I = [[A, B], [B^T, C]]: rotate each (A' = R A R^T, ...), then shift by P = [p]x:
    [[A', E], [E^T, C' + P B' - E^T P]] with E = B' - A' P. Symmetric blocks are built on their
    upper triangle only (CasADi would otherwise compute both halves).
    """

    def rotate(block: Expr, sym: bool) -> ca.SX:
        left = R @ block
        out: list[list[Expr | None]] = [[None] * 3 for _ in range(3)]
        for r in range(3):
            for c in range(r if sym else 0, 3):
                out[r][c] = ca.dot(left[r, :].T, R[c, :].T)
                if sym:
                    out[c][r] = out[r][c]
        return ca.vertcat(*[ca.horzcat(*cast("list[Expr]", row)) for row in out])  # every entry is set above

    A, B, C = rotate(I[:3, :3], True), rotate(I[:3, 3:], False), rotate(I[3:, 3:], True)
    P = skew(p)
    E = B - A @ P
    PB, EtP = P @ B, E.T @ P

    def entry(r: int, c: int) -> Expr:
        if c < 3:
            return A[r, c]
        if r < 3:
            return E[r, c - 3]
        r, c = r - 3, c - 3
        return C[r, c] + PB[r, c] - EtP[r, c]

    return symmetric(entry)


def aba(
    joints: Sequence[JointInfo],
    gravity: np.ndarray,
    q: ca.SX,
    v: ca.SX,
    tau: ca.SX,
    body_parameters: np.ndarray | ca.SX,
    armature: np.ndarray | ca.SX,
) -> ca.SX:
    """Articulated-body algorithm in local frames: accelerations for (q, v, tau), armature on each joint.

    The articulated inertias are symmetric and are built on their upper triangle only
    (``inertia_to_parent``, and the rank-one update I^a = I^A - U U^T / d). The parameters are
    numbers (folded into the expression) or symbols (a dynamics with run-time parameters).
    """
    symbolic = isinstance(body_parameters, ca.SX) or isinstance(armature, ca.SX)
    n = len(joints)
    T: dict[int, tuple[ca.SX, ca.SX]] = {}
    S: dict[int, ca.DM] = {}
    c: dict[int, Expr] = {}
    IA: dict[int, ca.SX] = {}
    pA: dict[int, Expr] = {}
    vel: dict[int, Expr] = {0: ca.SX.zeros(6, 1)}
    for k, jt in enumerate(joints):
        i, j = jt.index, jt.idx_v
        R, p = joint_transform(jt, q[j])
        T[i] = (ca.SX(R), ca.SX(p))
        S[i] = motion_subspace(jt)
        vj = S[i] * v[j]
        vel[i] = motion_inv(R, p, vel[jt.parent]) + vj
        c[i] = motion_cross(vel[i], vj)
        pi: Expr
        if symbolic:
            pi = ca.SX(body_parameters[10 * k : 10 * k + 10])
            IA[i] = ca.horzcat(*(inertia_times(pi, ca.DM(np.eye(6)[:, col])) for col in range(6)))
        else:
            pi = ca.DM(body_parameters[10 * k : 10 * k + 10])
            IA[i] = ca.SX(inertia_matrix(pi))
        pA[i] = force_cross(vel[i], inertia_times(pi, vel[i]))
    U: dict[int, ca.SX] = {}
    inv_d: dict[int, Expr] = {}
    u: dict[int, Expr] = {}
    for jt in reversed(joints):
        i, j = jt.index, jt.idx_v
        U[i] = IA[i] @ S[i]
        inv_d[i] = 1 / (ca.dot(S[i], U[i]) + (armature[j] if symbolic else float(armature[j])))
        u[i] = tau[j] - ca.dot(S[i], pA[i])
        if jt.parent > 0:
            Ud = U[i] * inv_d[i]
            Ia = symmetric(lambda r, col: IA[i][r, col] - U[i][r] * Ud[col])  # noqa: B023 - called here
            pa = pA[i] + Ia @ c[i] + Ud * u[i]
            R, p = T[i]
            IA[jt.parent] = IA[jt.parent] + inertia_to_parent(Ia, R, p)
            pA[jt.parent] = pA[jt.parent] + force_act(R, p, pa)
    acc: dict[int, Expr] = {0: ca.vertcat(-ca.DM(gravity), ca.DM.zeros(3, 1))}
    ddq: list[Expr | None] = [None] * n
    for jt in joints:
        i, j = jt.index, jt.idx_v
        R, p = T[i]
        a_prime = motion_inv(R, p, acc[jt.parent]) + c[i]
        ddq_j = (u[i] - ca.dot(U[i], a_prime)) * inv_d[i]
        ddq[j] = ddq_j
        acc[i] = a_prime + S[i] * ddq_j
    return ca.vertcat(*cast("list[Expr]", ddq))  # every joint's entry is set above
