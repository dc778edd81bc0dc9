"""The shared manipulator loop: fictitious current (6), lead filter (7), adaptation (8)-(9).

Written once and used by every law. The filter is realised without velocity feedback
through nu = w - gamma^2 q~, whose dynamics nu' = -2 gamma (nu + gamma^2 q~) follow from (7).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import overload

import casadi as ca
import numpy as np

from ..robot_models import Dynamics
from .gains import Gains

Value = ca.SX | np.ndarray
"""A CasADi expression or a NumPy array."""


@dataclass(frozen=True, eq=False)
class ControllerSymbols:
    """The symbolic inputs every control step takes, in the order of ``ControlLaw.step``."""

    q: ca.SX
    dq: ca.SX
    I: ca.SX
    qd: ca.SX
    dqd: ca.SX
    ddqd: ca.SX
    dddqd: ca.SX
    xc: ca.SX

    NAMES = ("q", "dq", "I", "qd", "dqd", "ddqd", "dddqd", "xc")

    @classmethod
    def create(cls, n: int, nxc: int) -> ControllerSymbols:
        """Fresh symbols for an n-joint robot and a controller state of size nxc."""
        joint_symbols = {name: ca.SX.sym(name, n) for name in cls.NAMES[:-1]}
        return cls(**joint_symbols, xc=ca.SX.sym("xc", nxc))

    def inputs(self) -> list[ca.SX]:
        """The inputs in step order."""
        return [getattr(self, name) for name in self.NAMES]


@dataclass(frozen=True, eq=False)
class ManipulatorLoop:
    """Expressions of the manipulator loop at one instant, all in terms of ``ControllerSymbols``."""

    Id: ca.SX  # (6)
    dnu: ca.SX  # filter state derivative, from (7)
    dalpha_hat: ca.SX  # (8)
    w: ca.SX
    z: ca.SX  # (9)
    dId_feedforward: ca.SX  # d/dt(Phi_a alpha_hat) = Phi_a_dot alpha_hat + Phi_a alpha_hat'
    dIm: ca.SX  # (20): -gamma^2 Gamma (w' + kappa q~')


def as_casadi(value: object) -> ca.SX | ca.DM:
    """A gain or motor parameter as a CasADi value: a symbol as it is (a parameter read at run
    time, ``controllers.parametric``), numbers as constants folded into the expression."""
    return value if isinstance(value, ca.SX) else ca.DM(np.asarray(value))


@overload
def filter_rate(w: ca.SX, dq_err: ca.SX, gamma: float | ca.SX) -> ca.SX: ...
@overload
def filter_rate(w: np.ndarray, dq_err: np.ndarray, gamma: float) -> np.ndarray: ...
def filter_rate(w: Value, dq_err: Value, gamma: float | ca.SX) -> Value:
    """w' = -2 gamma w + gamma^2 q~' of the lead filter (7) (CasADi or NumPy values)."""
    return -2.0 * gamma * w + gamma**2 * dq_err


@overload
def sliding_variable(dq_err: ca.SX, w: ca.SX, q_err: ca.SX, gamma: float | ca.SX, kappa: float | ca.SX) -> ca.SX: ...
@overload
def sliding_variable(
    dq_err: np.ndarray, w: np.ndarray, q_err: np.ndarray, gamma: float, kappa: float
) -> np.ndarray: ...
def sliding_variable(dq_err: Value, w: Value, q_err: Value, gamma: float | ca.SX, kappa: float | ca.SX) -> Value:
    """z = q~' - w / gamma + (kappa / gamma) q~ of (9) (CasADi or NumPy values)."""
    return dq_err - w / gamma + (kappa / gamma) * q_err


def manipulator_loop(
    dynamics: Dynamics,
    gains: Gains,
    x: ControllerSymbols,
    nu: ca.SX,
    alpha_hat: ca.SX,
    with_feedforward_derivative: bool,
) -> ManipulatorLoop:
    """Build (6)-(9) and the pieces of the current derivative.

    The exact feedforward derivative needs Phi_a_dot; laws that do not use it pass
    ``with_feedforward_derivative=False`` so that Phi_a_dot never enters their expression graph.
    """
    reg = dynamics.regressor
    gamma, kappa, sigma = gains.gamma, gains.kappa, gains.sigma
    Gamma = ca.diag(as_casadi(gains.Gamma))
    q_err = x.q - x.qd
    dq_err = x.dq - x.dqd
    w = nu + gamma**2 * q_err
    Phi_a = reg.Phi_a(x.q, x.dqd, x.ddqd)
    Id = Phi_a @ alpha_hat - gamma**2 * Gamma @ (w + kappa * q_err)
    dw = filter_rate(w, dq_err, gamma)
    dnu = -2.0 * gamma * (nu + gamma**2 * q_err)
    z = sliding_variable(dq_err, w, q_err, gamma, kappa)
    dalpha_hat = -sigma * (Phi_a.T @ z)
    dIm = -(gamma**2) * Gamma @ (dw + kappa * dq_err)
    if with_feedforward_derivative:
        Phi_a_dot = reg.Phi_a_dot(x.q, x.dq, x.dqd, x.ddqd, x.dddqd)
        dIf = Phi_a_dot @ alpha_hat + Phi_a @ dalpha_hat
    else:
        dIf = ca.SX.zeros(dynamics.n, 1)
    return ManipulatorLoop(Id=Id, dnu=dnu, dalpha_hat=dalpha_hat, w=w, z=z, dId_feedforward=dIf, dIm=dIm)
