"""Spatial algebra in CasADi over a ``pinocchio.Model``: joint transforms, RNEA and ABA.

Motions and forces use Pinocchio's ordering, linear part first: v = [v_lin; omega],
f = [force; moment]. Each body's inertia enters through its 10 standard parameters
pi = [m, m c, I_o] (I_o about the joint frame origin), so the same recursion serves the
numeric model (pi constant) and the regressor (pi symbolic).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np
import pinocchio as pin

_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC_AXES = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0), "JointModelPZ": (0.0, 0.0, 1.0)}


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
    rotation: np.ndarray  # jointPlacements[i].rotation
    translation: np.ndarray  # jointPlacements[i].translation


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
        infos.append(
            JointInfo(
                name=name,
                index=i,
                parent=int(model.parents[i]),
                idx_v=int(jmodel.idx_v),
                revolute=revolute,
                axis=axis,
                rotation=np.array(placement.rotation),
                translation=np.array(placement.translation),
            )
        )
    return infos


def skew(x: ca.SX) -> ca.SX:
    """The cross-product matrix of a 3-vector."""
    return ca.vertcat(
        ca.horzcat(0, -x[2], x[1]),
        ca.horzcat(x[2], 0, -x[0]),
        ca.horzcat(-x[1], x[0], 0),
    )


def _rodrigues(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    k = ca.DM(axis)
    K = skew(k)
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def joint_transform(joint: JointInfo, qi: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(R, p) of the joint frame in its parent frame: placement composed with the joint motion."""
    R_p = ca.DM(joint.rotation)
    p_p = ca.DM(joint.translation)
    if joint.revolute:
        return R_p @ _rodrigues(joint.axis, qi), p_p
    return R_p, p_p + R_p @ (ca.DM(joint.axis) * qi)


def motion_subspace(joint: JointInfo) -> ca.DM:
    """The 6x1 motion subspace S of the joint, linear part first."""
    axis = ca.DM(joint.axis)
    zero = ca.DM.zeros(3, 1)
    return ca.vertcat(zero, axis) if joint.revolute else ca.vertcat(axis, zero)


def motion_inv(R: ca.SX, p: ca.SX, m: ca.SX) -> ca.SX:
    """Express in the child frame a motion given in the parent frame (Pinocchio's actInv)."""
    lin, ang = m[:3], m[3:]
    return ca.vertcat(R.T @ (lin - ca.cross(p, ang)), R.T @ ang)


def force_act(R: ca.SX, p: ca.SX, f: ca.SX) -> ca.SX:
    """Express in the parent frame a force given in the child frame (Pinocchio's act)."""
    lin = R @ f[:3]
    return ca.vertcat(lin, R @ f[3:] + ca.cross(p, lin))


def motion_cross(v: ca.SX, m: ca.SX) -> ca.SX:
    """v x m for motions."""
    return ca.vertcat(ca.cross(v[3:], m[:3]) + ca.cross(v[:3], m[3:]), ca.cross(v[3:], m[3:]))


def force_cross(v: ca.SX, f: ca.SX) -> ca.SX:
    """v x* f for a force f."""
    return ca.vertcat(ca.cross(v[3:], f[:3]), ca.cross(v[3:], f[3:]) + ca.cross(v[:3], f[:3]))


def inertia_times(pi: ca.SX, m: ca.SX) -> ca.SX:
    """Spatial inertia (standard parameters pi) times a motion m: linear in pi."""
    mass, h = pi[0], pi[1:4]
    I_o = ca.vertcat(
        ca.horzcat(pi[4], pi[5], pi[7]),
        ca.horzcat(pi[5], pi[6], pi[8]),
        ca.horzcat(pi[7], pi[8], pi[9]),
    )
    lin, ang = m[:3], m[3:]
    return ca.vertcat(mass * lin - ca.cross(h, ang), I_o @ ang + ca.cross(h, lin))


def inertia_matrix(pi: Sequence[float]) -> ca.DM:
    """The 6x6 spatial inertia matrix of a body from its standard parameters."""
    cols = [inertia_times(ca.DM(pi), ca.DM(np.eye(6)[:, k])) for k in range(6)]
    return ca.horzcat(*cols)


def motion_transform_matrix(R: ca.SX, p: ca.SX) -> ca.SX:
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
    a: ca.SX,
    body_parameters: ca.SX,
    armature: ca.SX,
    with_gravity: bool = True,
) -> ca.SX:
    """Recursive Newton-Euler: joint torques for (q, v, a), linear in the body parameters."""
    n = len(joints)
    zero6 = ca.SX.zeros(6, 1)
    a0 = ca.vertcat(-ca.DM(gravity), ca.DM.zeros(3, 1)) if with_gravity else zero6
    transforms, vel, acc, forces = {}, {0: zero6}, {0: a0}, {}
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
    tau = [None] * n
    for jt in reversed(joints):
        i, j = jt.index, jt.idx_v
        tau[j] = ca.dot(motion_subspace(jt), forces[i]) + armature[j] * a[j]
        if jt.parent > 0:
            R, p = transforms[i]
            forces[jt.parent] = forces[jt.parent] + force_act(R, p, forces[i])
    return ca.vertcat(*tau)


def aba(
    joints: Sequence[JointInfo],
    gravity: np.ndarray,
    q: ca.SX,
    v: ca.SX,
    tau: ca.SX,
    body_parameters: np.ndarray,
    armature: np.ndarray,
) -> ca.SX:
    """Articulated-body algorithm: accelerations for (q, v, tau), armature on each joint."""
    n = len(joints)
    X, S, c, IA, pA, vel = {}, {}, {}, {}, {}, {0: ca.SX.zeros(6, 1)}
    for k, jt in enumerate(joints):
        i, j = jt.index, jt.idx_v
        R, p = joint_transform(jt, q[j])
        X[i] = motion_transform_matrix(R, p)
        S[i] = motion_subspace(jt)
        vj = S[i] * v[j]
        vel[i] = X[i] @ vel[jt.parent] + vj
        c[i] = motion_cross(vel[i], vj)
        I_i = inertia_matrix(body_parameters[10 * k : 10 * k + 10])
        IA[i] = ca.SX(I_i)
        pA[i] = force_cross(vel[i], I_i @ vel[i])
    U, d, u = {}, {}, {}
    for jt in reversed(joints):
        i, j = jt.index, jt.idx_v
        U[i] = IA[i] @ S[i]
        d[i] = ca.dot(S[i], U[i]) + float(armature[j])
        u[i] = tau[j] - ca.dot(S[i], pA[i])
        if jt.parent > 0:
            Ia = IA[i] - (U[i] @ U[i].T) / d[i]
            pa = pA[i] + Ia @ c[i] + U[i] * (u[i] / d[i])
            IA[jt.parent] = IA[jt.parent] + X[i].T @ Ia @ X[i]
            pA[jt.parent] = pA[jt.parent] + X[i].T @ pa
    acc = {0: ca.vertcat(-ca.DM(gravity), ca.DM.zeros(3, 1))}
    ddq = [None] * n
    for jt in joints:
        i, j = jt.index, jt.idx_v
        a_prime = X[i] @ acc[jt.parent] + c[i]
        ddq[j] = (u[i] - ca.dot(U[i], a_prime)) / d[i]
        acc[i] = a_prime + S[i] * ddq[j]
    return ca.vertcat(*ddq)
