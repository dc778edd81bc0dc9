"""Symbolic dynamics of (1): D(q), M(q) = D + J, B(q, v), G(q), forward dynamics, regressor."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import spatial
from .regressor import Regressor, build_regressor, standard_parameter_names
from .robot import RLEDRobot

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Dynamics:
    """CasADi functions of one robot's rigid-body dynamics, with named inputs and outputs.

    ``D(q)`` link mass matrix, ``M(q) = D + J``, ``D_dot(q, v)`` its exact time derivative along q' = v,
    ``B(q, v)`` the Christoffel-consistent Coriolis matrix (D_dot - 2B skew-symmetric),
    ``G(q)``, ``inverse_dynamics(q, v, a) -> tau`` and ``forward_dynamics(q, v, tau) -> a``.
    """

    robot: RLEDRobot
    n: int
    D: ca.Function
    M: ca.Function
    D_dot: ca.Function
    B: ca.Function
    G: ca.Function
    inverse_dynamics: ca.Function
    forward_dynamics: ca.Function
    regressor: Regressor
    derive_seconds: float

    @property
    def robot_name(self) -> str:
        """Name of the robot these dynamics belong to."""
        return self.robot.name


def derive(robot: RLEDRobot, seed: int = 0) -> Dynamics:
    """Derive the symbolic dynamics and regressor of ``robot`` by spatial recursions over its model."""
    start = time.perf_counter()
    model = robot.model
    joints = spatial.joint_infos(model)
    n = robot.n
    gravity = np.array(model.gravity.linear, dtype=float)
    q, v, a, tau = (ca.SX.sym(name, n) for name in ("q", "v", "a", "tau"))
    body_params = spatial.model_standard_parameters(model)
    armature = np.array(model.armature, dtype=float)

    tau_id = spatial.rnea(joints, gravity, q, v, a, ca.DM(body_params), ca.DM(armature))
    zero = ca.DM.zeros(n, 1)
    G = ca.substitute(tau_id, ca.vertcat(v, a), ca.vertcat(zero, zero))
    M = ca.jacobian(tau_id, a)  # exact: rnea is linear in a
    M = ca.substitute(M, v, zero)
    D = M - ca.diag(ca.DM(armature))
    D_dot = ca.jtimes(D, q, v)
    # Christoffel symbols of the first kind: B = 1/2 (D_dot + d(Dv)/dq - d(Dv)/dq^T).
    dDv = ca.jacobian(D @ v, q)
    B = 0.5 * (D_dot + dDv - dDv.T)
    ddq = spatial.aba(joints, gravity, q, v, tau, body_params, armature)

    symbolic = ca.SX.sym("pi", body_params.size)
    symbolic_armature = ca.SX.sym("J", n)
    tau_pi = spatial.rnea(joints, gravity, q, v, a, symbolic, symbolic_armature)
    regressor = build_regressor(
        robot.joint_names,
        q,
        v,
        a,
        tau_pi,
        ca.vertcat(symbolic, symbolic_armature),
        np.concatenate([body_params, armature]),
        robot.parameter_definition,
        seed=seed,
    )
    elapsed = time.perf_counter() - start
    log.info("derived %s (n=%d, m=%d) in %.2f s", robot.name, n, regressor.m, elapsed)
    return Dynamics(
        robot=robot,
        n=n,
        D=ca.Function("D", [q], [D], ["q"], ["D"]),
        M=ca.Function("M", [q], [M], ["q"], ["M"]),
        D_dot=ca.Function("D_dot", [q, v], [D_dot], ["q", "v"], ["D_dot"]),
        B=ca.Function("B", [q, v], [B], ["q", "v"], ["B"]),
        G=ca.Function("G", [q], [G], ["q"], ["G"]),
        inverse_dynamics=ca.Function("inverse_dynamics", [q, v, a], [tau_id], ["q", "v", "a"], ["tau"]),
        forward_dynamics=ca.Function("forward_dynamics", [q, v, tau], [ddq], ["q", "v", "tau"], ["ddq"]),
        regressor=regressor,
        derive_seconds=elapsed,
    )


__all__ = ["Dynamics", "derive", "standard_parameter_names"]
