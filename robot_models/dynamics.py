"""Symbolic dynamics of (1): D(q), M(q) = D + J, B(q, v), G(q), forward dynamics, regressor.

Which algorithm builds each quantity (all in local joint frames, on the cleaned placements of
``spatial.clean_placement``; chosen by instruction count against Pinocchio's own algorithms on
``casadi::SX``, see benchmarks/README.md, case 6):

- ``D``, ``M``: the composite-rigid-body algorithm (``composite.crba``) on 10-parameter composite
  bodies. (The Jacobian of the RNEA with respect to a, used before, is 1.9-2.8x larger on ur5/panda.)
- ``G``: subtree first moments (``composite.gravity``): G_i = S_i^T (m^c a_i, h^c x a_i), a_i the
  gravity acceleration in joint frame i. (The RNEA at v = a = 0 is 1.8-2.9x larger.)
- ``D_dot``: forward-mode AD of D along dq (``jtimes``), exact.
- ``B``: the Christoffel symbols of the first kind from D, B = 1/2 (D_dot + d(Dv)/dq - d(Dv)/dq^T),
  which makes D_dot - 2B skew-symmetric by construction, exactly. The alternative
  B = 1/2 dh/dv with h = RNEA(q, v, 0) without gravity (``coriolis_from_velocity_product``) is the
  same matrix and kept as the independent second method of the tests; it is 45-60 % larger here
  because the CRBA's D is small.
- ``inverse_dynamics``: the RNEA (``spatial.rnea``).
- ``forward_dynamics``: the articulated-body algorithm with symmetric articulated inertias
  (``spatial.aba``).
- ``regressor``: the Jacobian of the RNEA with symbolic parameters (``regressor.build_regressor``).

Every output goes through CasADi's common-subexpression elimination (``ca.cse``), which changes no
value (the same operations on the same operands) and carries over to every expression that calls
these functions, such as the control laws.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import composite, spatial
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

    transforms = spatial.joint_transforms(joints, q)
    tau_id = ca.cse(spatial.rnea(joints, gravity, q, v, a, ca.DM(body_params), ca.DM(armature)))
    D = ca.cse(composite.crba(joints, transforms, body_params, np.zeros(n)))
    M = D + ca.diag(ca.DM(armature))
    G = ca.cse(composite.gravity(joints, transforms, body_params, gravity))
    D_dot = ca.cse(ca.jtimes(D, q, v))
    # Christoffel symbols of the first kind: B = 1/2 (D_dot + d(Dv)/dq - d(Dv)/dq^T).
    dDv = ca.jacobian(D @ v, q)
    B = ca.cse(0.5 * (D_dot + dDv - dDv.T))
    ddq = ca.cse(spatial.aba(joints, gravity, q, v, tau, body_params, armature))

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


def parametric_forward_dynamics(robot: RLEDRobot) -> ca.Function:
    """``forward_dynamics(q, v, tau, pi, J) -> ddq`` with the inertial parameters as inputs.

    ``pi`` holds the 10 standard parameters of every body (``spatial.model_standard_parameters``
    order) and ``J`` the rotor inertias (armature) per joint: the same articulated-body
    algorithm as ``Dynamics.forward_dynamics``, for one robot structure and any parameter values
    (a simulator compiled once serves every load, see ``studies.simulate.parametric_simulator``).
    """
    model = robot.model
    joints = spatial.joint_infos(model)
    n = robot.n
    gravity = np.array(model.gravity.linear, dtype=float)
    q, v, tau = (ca.SX.sym(name, n) for name in ("q", "v", "tau"))
    pi = ca.SX.sym("pi", spatial.model_standard_parameters(model).size)
    armature = ca.SX.sym("J", n)
    ddq = ca.cse(spatial.aba(joints, gravity, q, v, tau, pi, armature))
    return ca.Function(
        "forward_dynamics_of_parameters", [q, v, tau, pi, armature], [ddq], ["q", "v", "tau", "pi", "J"], ["ddq"]
    )


def coriolis_from_velocity_product(robot: RLEDRobot, q: ca.SX, v: ca.SX) -> ca.SX:
    """B(q, v) = 1/2 dh/dv with h(q, v) = C(q, v) v the RNEA at zero acceleration without gravity.

    Exact: h is quadratic in v with Christoffel symbols symmetric in their two velocity indices.
    The second method for B (the tests compare it with ``Dynamics.B``).
    """
    model = robot.model
    n = robot.n
    zero = ca.DM.zeros(n, 1)
    body_params = ca.DM(spatial.model_standard_parameters(model))
    gravity = np.array(model.gravity.linear, dtype=float)
    h = spatial.rnea(spatial.joint_infos(model), gravity, q, v, zero, body_params, zero, with_gravity=False)
    return ca.jacobian(0.5 * h, v)


__all__ = [
    "Dynamics",
    "coriolis_from_velocity_product",
    "derive",
    "parametric_forward_dynamics",
    "standard_parameter_names",
]
