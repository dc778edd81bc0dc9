"""Composite rigid bodies: the mass matrix by the CRBA and gravity from subtree first moments.

Both work in local joint frames on the 10 standard parameters of each composite body
(mass, first moment h = m c, inertia I_o about the joint origin), which stay linear under
addition: the composite of a subtree is the plain sum of its bodies' parameters carried into
the subtree root's frame, with no division by the composite mass (Pinocchio's ``Inertia``
keeps the centre of mass and pays for it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import casadi as ca
import numpy as np

from .spatial import Expr, JointInfo, force_act, inertia_times, motion_inv, motion_subspace, skew


@dataclass(frozen=True)
class Composite:
    """One subtree's standard parameters in its root joint's frame."""

    mass: float
    first_moment: ca.SX  # h = sum of m_k c_k, 3 x 1
    inertia: ca.SX | None  # I_o about the joint origin, 3 x 3 symmetric (None when only gravity is wanted)

    def parameters(self) -> ca.SX:
        """The 10 standard parameters [m, h, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]."""
        I = self.inertia
        if I is None:  # indexing None would raise TypeError too
            raise TypeError("this composite has no inertia (built with with_inertia=False)")
        return ca.vertcat(self.mass, self.first_moment, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2])


def _carry(child: Composite, R: Expr, p: Expr, with_inertia: bool) -> tuple[Expr, ca.SX | None]:
    """(h, I_o) of a child composite in its parent's frame, the child frame being (R, p) there.

    h' = R h + m p;  I_o' = R I_o R^T - (p g^T + g p^T) + (2 g.p + m |p|^2) I - m p p^T, g = R h
    (the parallel-axis theorem written on I_o, from [a]x[b]x = b a^T - (a.b) I). With a
    constant p (revolute joints) the terms in p alone fold into constants as they are built.
    """
    g = R @ child.first_moment
    h = g + child.mass * p
    if not with_inertia:
        return h, None
    rotated = R @ cast(ca.SX, child.inertia) @ R.T  # set when with_inertia (composites)
    pg = p @ g.T
    mpp = child.mass * (p @ p.T)
    diagonal = 2 * ca.dot(g, p) + child.mass * ca.dot(p, p)
    out: list[list[Expr | None]] = [[None] * 3 for _ in range(3)]
    for r in range(3):
        for c in range(r, 3):
            entry = rotated[r, c] - (pg[r, c] + pg[c, r]) - mpp[r, c]
            out[r][c] = out[c][r] = entry + diagonal if r == c else entry
    return h, ca.vertcat(*[ca.horzcat(*cast("list[Expr]", row)) for row in out])  # every entry is set above


def _body(parameters: np.ndarray, with_inertia: bool = True) -> Composite:
    """One body's standard parameters [m, h, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] as a ``Composite``."""
    pi = np.asarray(parameters, dtype=float)
    Io = np.array([[pi[4], pi[5], pi[7]], [pi[5], pi[6], pi[8]], [pi[7], pi[8], pi[9]]])
    return Composite(float(pi[0]), ca.SX(ca.DM(pi[1:4])), ca.SX(ca.DM(Io)) if with_inertia else None)


def composites(
    joints: Sequence[JointInfo],
    transforms: dict[int, tuple[ca.SX, ca.SX]],
    body_parameters: np.ndarray,
    with_inertia: bool = True,
) -> dict[int, Composite]:
    """The composite body of every joint's subtree, leaves first (numeric parameters)."""
    acc: dict[int, Composite] = {}
    for k, jt in enumerate(joints):
        acc[jt.index] = _body(body_parameters[10 * k : 10 * k + 10], with_inertia)
    for jt in reversed(joints):
        if jt.parent > 0:
            child, parent = acc[jt.index], acc[jt.parent]
            R, p = transforms[jt.index]
            h, I = _carry(child, R, p, with_inertia)
            acc[jt.parent] = Composite(
                parent.mass + child.mass,
                parent.first_moment + h,
                cast(ca.SX, parent.inertia) + cast(ca.SX, I) if with_inertia else None,  # both set when with_inertia
            )
    return acc


def crba(
    joints: Sequence[JointInfo],
    transforms: dict[int, tuple[ca.SX, ca.SX]],
    body_parameters: np.ndarray,
    armature: np.ndarray,
) -> ca.SX:
    """Composite-rigid-body algorithm in local frames: M(q) = D(q) + diag(armature), symmetric.

    Column i: F = I^c_i S_i, M_ii = S_i^T F + J_i, then F is carried to each ancestor j
    (force transform) and M_ji = S_j^T F.
    """
    n = len(joints)
    by_index = {jt.index: jt for jt in joints}
    comp = composites(joints, transforms, body_parameters)
    M: list[list[Expr | None]] = [[None] * n for _ in range(n)]
    for jt in joints:
        F = inertia_times(comp[jt.index].parameters(), motion_subspace(jt))
        M[jt.idx_v][jt.idx_v] = ca.dot(motion_subspace(jt), F) + float(armature[jt.idx_v])
        for ancestor, F_there in _carried(jt, F, transforms, by_index, 0):
            M[ancestor.idx_v][jt.idx_v] = M[jt.idx_v][ancestor.idx_v] = ca.dot(motion_subspace(ancestor), F_there)
    zero = ca.SX(1, 1)
    return ca.vertcat(*[ca.horzcat(*[zero if e is None else e for e in row]) for row in M])


def _carried(
    jt: JointInfo, F: Expr, transforms: dict[int, tuple[ca.SX, ca.SX]], by_index: dict[int, JointInfo], stop: int
) -> list[tuple[JointInfo, Expr]]:
    """The force F of joint ``jt``'s frame carried to each ancestor up to joint ``stop`` (0: the base):
    [(ancestor, F in its frame), ...], nearest first."""
    out: list[tuple[JointInfo, Expr]] = []
    child = jt
    while child.parent > 0 and child.index != stop:
        R, p = transforms[child.index]
        F = force_act(R, p, F)
        child = by_index[child.parent]
        out.append((child, F))
    return out


def ancestors(jt: JointInfo, by_index: dict[int, JointInfo]) -> list[int]:
    """The joint ids above ``jt``, its parent first."""
    out: list[int] = []
    while jt.parent > 0:
        out.append(jt.parent)
        jt = by_index[jt.parent]
    return out


def subtree_inertia(
    joints: Sequence[JointInfo],
    transforms: dict[int, tuple[ca.SX, ca.SX]],
    body_parameters: np.ndarray,
    root: int,
) -> tuple[ca.SX, list[int]]:
    """The inertia of joint ``root``'s subtree with its root body set free: (W, L).

    L lists the velocity indices of the joints strictly below ``root``; W is the (6 + |L|) square
    matrix of the kinetic energy 1/2 y^T W y of the subtree's bodies (``root``'s own body included) in
    the coordinates y = (V, qd_L), V the twist of ``root``'s body in its own frame (linear part first):
    W = [[I^c, F_L], [F_L^T, D_LL]], I^c the composite spatial inertia of the subtree in ``root``'s
    frame, column j of F_L the CRBA force I^c_j S_j carried up to that frame and D_LL the CRBA block.
    W depends only on q_L. With T(q) = blockdiag(J_root(q), I), J_root the Jacobian of V in the other
    joints' velocities, D(q) = T^T W T + D_R(q), D_R the inertia of the bodies outside the subtree
    (which moves only the other joints). Used by ``controllers.articulated``.
    """
    by_index = {jt.index: jt for jt in joints}
    if root not in by_index:
        raise ValueError(f"root must be a joint id of the model ({sorted(by_index)}), got {root!r}")
    below = [jt for jt in joints if root in ancestors(jt, by_index)]
    comp = composites(joints, transforms, body_parameters)
    eye = np.eye(6)
    Ic = ca.horzcat(*[inertia_times(comp[root].parameters(), ca.DM(eye[:, k])) for k in range(6)])
    cols: list[Expr] = []
    for jt in below:
        F = inertia_times(comp[jt.index].parameters(), motion_subspace(jt))
        cols.append(_carried(jt, F, transforms, by_index, root)[-1][1])
    D = crba(joints, transforms, body_parameters, np.zeros(len(joints)))
    L = [jt.idx_v for jt in below]
    if not L:
        return ca.SX(Ic), L
    FL = ca.horzcat(*cols)
    return ca.vertcat(ca.horzcat(Ic, FL), ca.horzcat(FL.T, D[L, L])), L


def gravity(
    joints: Sequence[JointInfo],
    transforms: dict[int, tuple[ca.SX, ca.SX]],
    body_parameters: np.ndarray,
    gravity_vector: np.ndarray,
) -> ca.SX:
    """G(q) from subtree first moments: G_i = S_i^T (m^c_i a_i, h^c_i x a_i).

    a_i = R_i^T a_parent is the base's upward acceleration -g in joint i's frame; every body of
    the subtree feels the same a_i, so its wrench on joint i is that of the composite body.
    """
    comp = composites(joints, transforms, body_parameters, with_inertia=False)
    acc = {0: ca.SX(ca.DM(-np.asarray(gravity_vector, dtype=float)))}
    G: list[Expr | None] = [None] * len(joints)
    for jt in joints:
        R, _ = transforms[jt.index]
        a = R.T @ acc[jt.parent]
        acc[jt.index] = a
        c = comp[jt.index]
        wrench = ca.vertcat(c.mass * a, skew(c.first_moment) @ a)
        G[jt.idx_v] = ca.dot(motion_subspace(jt), wrench)
    return ca.vertcat(*cast("list[Expr]", G))  # every joint's entry is set above


def root_jacobian(
    joints: Sequence[JointInfo], transforms: dict[int, tuple[ca.SX, ca.SX]], root: int
) -> tuple[ca.SX, list[int]]:
    """(J_root, H): the twist V of joint ``root``'s body in its own frame (linear part first) is
    V = J_root qd_H, H the velocity indices of every joint not strictly below ``root`` (columns of
    joints on other branches are zero). Column a is S_a carried down from joint a's frame to ``root``'s.
    """
    by_index = {jt.index: jt for jt in joints}
    if root not in by_index:
        raise ValueError(f"root must be a joint id of the model ({sorted(by_index)}), got {root!r}")
    path = [root] + ancestors(by_index[root], by_index)  # root, its parent, ..., the first joint
    H = [jt for jt in joints if root not in ancestors(jt, by_index)]
    cols: list[Expr] = []
    for jt in H:
        if jt.index not in path:
            cols.append(ca.SX.zeros(6, 1))
            continue
        m: Expr = motion_subspace(jt)
        for j in reversed(path[: path.index(jt.index)]):  # the joints below jt, down to root
            R, p = transforms[j]
            m = motion_inv(R, p, m)
        cols.append(ca.SX(m))
    return ca.horzcat(*cols), [jt.idx_v for jt in H]


def folded_leaf(
    joints: Sequence[JointInfo],
    transforms: dict[int, tuple[ca.SX, ca.SX]],
    body_parameters: np.ndarray,
    leaf: int,
    weight: float = 1.0,
) -> ca.SX:
    """The 10 standard parameters (``Composite.parameters`` order) of the leaf joint's parent body with
    ``weight`` times the leaf's body rigidly attached at the leaf's angle, in the parent's frame:
    pi_parent + weight * (the leaf's parameters carried by ``_carry``), linear in them; depends on
    q_leaf only. ``leaf`` must be a joint without children."""
    by_index = {jt.index: jt for jt in joints}
    if leaf not in by_index or any(jt.parent == leaf for jt in joints) or by_index[leaf].parent <= 0:
        raise ValueError(f"leaf must be the id of a joint with a parent joint and no children, got {leaf!r}")
    k_leaf = next(k for k, jt in enumerate(joints) if jt.index == leaf)
    k_parent = next(k for k, jt in enumerate(joints) if jt.index == by_index[leaf].parent)
    own = _body(body_parameters[10 * k_leaf : 10 * k_leaf + 10])
    R, p = transforms[leaf]
    h, I = _carry(own, R, p, True)
    carried = Composite(own.mass, cast(ca.SX, h), cast(ca.SX, I)).parameters()
    return ca.DM(body_parameters[10 * k_parent : 10 * k_parent + 10]) + weight * carried
