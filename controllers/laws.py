"""The control laws: full (15)-(18), simplified (20)-(24), torque-level baseline, boundary layer.

Every law is a ``ControlLaw`` whose ``step`` maps measurements, the reference and the
controller state to the voltage and the state derivative. Only nominal motor knowledge
(L0, R0, Ke0) enters a law; the true K_N, L, R, K_e never do (K_N is absorbed in alpha_ak).

Where to check the gains: P and Q of (11)-(12) may be indefinite for a given gain set (the
paper's own may be); ``rled verify`` / ``controllers.lyapunov`` evaluate them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from robot_models import Actuators, Dynamics, alpha_ak

from .gains import Gains
from .manipulator_loop import ControllerSymbols, manipulator_loop

LAW_NAMES = ("full", "simplified", "torque_level")
TORQUE_LEVEL_VOLTAGES = ("velocity", "desired_velocity", "resistive")
OUTPUT_NAMES = ("u", "dxc", "Id", "dId", "Itilde")


@dataclass(frozen=True, eq=False)
class ControlLaw:
    """A control law as CasADi functions with explicit controller state ``xc``.

    ``step(q, dq, I, qd, dqd, ddqd, dddqd, xc) -> (u, dxc, Id, dId, Itilde)``;
    ``step_switched`` takes one more input ``s``, the switching vector used in place of
    sgn(I~) (so a simulator can hold it over an integration step), and ``switching`` gives
    the value ``step`` uses: step(x) = step_switched(x, switching(x)).
    ``initial_state_fn(q0, qd0) -> xc0`` gives w(0) = 0 and the gains' alpha_hat(0), delta_hat(0).
    """

    name: str
    robot_name: str
    n: int
    m: int
    gains: Gains
    nominal: Actuators
    step: ca.Function
    step_switched: ca.Function
    switching: ca.Function
    initial_state_fn: ca.Function
    state_layout: tuple[tuple[str, int, int], ...]
    build_seconds: float

    @property
    def nxc(self) -> int:
        """Size of the controller state."""
        return self.state_layout[-1][2]

    def state_slice(self, name: str) -> slice:
        """Where a named part (nu, alpha_hat, delta_hat) sits in xc."""
        for part, start, stop in self.state_layout:
            if part == name:
                return slice(start, stop)
        raise KeyError(f"controller state has no part {name!r}; parts are {[p for p, _, _ in self.state_layout]}")

    def initial_state(self, q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        """x_c(0) for w(0) = 0 (numeric)."""
        return np.array(self.initial_state_fn(np.asarray(q0, float), np.asarray(qd0, float))).ravel()


def _robust_switch(Itilde: ca.SX, epsilon: float | None) -> ca.SX:
    """sgn(I~) of (15), or the boundary-layer pi(I~) of Remark 4 when epsilon is given."""
    if epsilon is None:
        return ca.sign(Itilde)
    return ca.fmin(ca.fmax(Itilde / epsilon, -1.0), 1.0)


def _layout(n: int, m: int, with_delta: bool) -> tuple[tuple[str, int, int], ...]:
    parts = [("nu", 0, n), ("alpha_hat", n, n + n * m)]
    if with_delta:
        parts.append(("delta_hat", n + n * m, n + n * m + 3))
    return tuple(parts)


def _initial_alpha_hat(dynamics: Dynamics, gains: Gains, nominal: Actuators) -> np.ndarray:
    if gains.alpha_hat0 is not None:
        return np.asarray(gains.alpha_hat0, dtype=float)
    robot = dynamics.robot
    reg = dynamics.regressor
    if robot.nominal_model is not None:
        from robot_models.spatial import model_standard_parameters

        pi = np.concatenate([model_standard_parameters(robot.nominal_model), nominal.J])
        alpha = reg.parameters_of(pi)
    else:
        alpha = reg.alpha  # no nominal inertial data: the designer's CAD model is the model
    return alpha_ak(nominal.KN, alpha)


def _build(
    name: str,
    dynamics: Dynamics,
    gains: Gains,
    nominal: Actuators | None,
    kind: Literal["full", "simplified", "torque_level"],
    voltage: str = "velocity",
) -> ControlLaw:
    start = time.perf_counter()
    n, m = dynamics.n, dynamics.regressor.m
    nominal = nominal or dynamics.robot.nominal_actuators
    if not isinstance(nominal, Actuators):
        raise TypeError(f"nominal must be robot_models.Actuators, got {type(nominal).__name__}")
    if nominal.n != n:
        raise ValueError(f"nominal actuators describe {nominal.n} joints, the robot has {n}")
    gains.check_sizes(n, m)
    with_delta = kind != "torque_level"
    layout = _layout(n, m, with_delta)
    nxc = layout[-1][2]
    x = ControllerSymbols.create(n, nxc)
    nu = x.xc[0:n]
    alpha_hat = x.xc[n : n + n * m]
    loop = manipulator_loop(dynamics, gains, x, nu, alpha_hat, with_feedforward_derivative=(kind == "full"))
    Itilde = x.I - loop.Id
    s = ca.SX.sym("s", n)
    L0, R0, Ke0 = (ca.diag(ca.DM(getattr(nominal, f))) for f in ("L", "R", "Ke"))
    if kind == "torque_level":
        # PAPER_NOTES: the motor as a static current source, inductance neglected.
        back_emf = {"velocity": Ke0 @ x.dq, "desired_velocity": Ke0 @ x.dqd, "resistive": ca.DM.zeros(n, 1)}
        if voltage not in back_emf:
            raise ValueError(f"torque_level voltage must be one of {TORQUE_LEVEL_VOLTAGES}, got {voltage!r}")
        u = R0 @ loop.Id + back_emf[voltage]
        dId = ca.DM.zeros(n, 1)  # this law uses no current derivative
        dxc = ca.vertcat(loop.dnu, loop.dalpha_hat)
        switch = ca.SX.zeros(n, 1)
    else:
        delta_hat = x.xc[n + n * m : n + n * m + 3]
        # (15) uses the exact I_d'; (21) its feedback part I_m' of (20).
        dId = loop.dIm + loop.dId_feedforward if kind == "full" else loop.dIm
        norms = ca.vertcat(ca.norm_2(dId), ca.norm_2(loop.Id), ca.norm_2(x.dqd))
        robust_gain = ca.dot(delta_hat, norms)
        u = L0 @ dId + R0 @ loop.Id + Ke0 @ x.dqd - robust_gain * s  # (15) / (21)
        ddelta = ca.DM(np.asarray(gains.eta)) * norms * ca.norm_2(Itilde)  # (16)-(18) / (22)-(24)
        dxc = ca.vertcat(loop.dnu, loop.dalpha_hat, ddelta)
        switch = _robust_switch(Itilde, gains.epsilon)
    outputs = [u, dxc, loop.Id, dId, Itilde]
    inputs = x.inputs()
    step_switched = ca.Function(
        f"{name}_step_switched", inputs + [s], outputs, list(ControllerSymbols.NAMES) + ["s"], list(OUTPUT_NAMES)
    )
    switching = ca.Function(f"{name}_switching", inputs, [switch], list(ControllerSymbols.NAMES), ["s"])
    step_outputs = [ca.substitute(o, s, switch) for o in outputs]
    step = ca.Function(f"{name}_step", inputs, step_outputs, list(ControllerSymbols.NAMES), list(OUTPUT_NAMES))
    q0, qd0 = ca.SX.sym("q0", n), ca.SX.sym("qd0", n)
    parts = [-(gains.gamma**2) * (q0 - qd0), ca.DM(_initial_alpha_hat(dynamics, gains, nominal))]
    if with_delta:
        parts.append(ca.DM(np.asarray(gains.delta_hat0)))
    initial = ca.Function(f"{name}_initial_state", [q0, qd0], [ca.vertcat(*parts)], ["q0", "qd0"], ["xc0"])
    return ControlLaw(
        name=name,
        robot_name=dynamics.robot_name,
        n=n,
        m=m,
        gains=gains,
        nominal=nominal,
        step=step,
        step_switched=step_switched,
        switching=switching,
        initial_state_fn=initial,
        state_layout=layout,
        build_seconds=time.perf_counter() - start,
    )


def _suffix(gains: Gains) -> str:
    return "" if gains.epsilon is None else "_bl"


def full(dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> ControlLaw:
    """The hybrid law (15)-(18) with the exact I_d' from Phi_a_dot; boundary layer if gains.epsilon.

    ``nominal`` carries L0, R0, Ke0 (the robot's nominal_actuators when omitted). Check P and Q
    of (11)-(12) for the gains with ``rled verify``: this law accepts gains that make them indefinite.
    """
    return _build("full" + _suffix(gains), dynamics, gains, nominal, "full")


def simplified(dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> ControlLaw:
    """The simplified law (20)-(24): I_m' replaces I_d' in u and in delta_hat_1'; R0 I_d and I~ unchanged.

    Check P and Q of (11)-(12) for the gains with ``rled verify``.
    """
    return _build("simplified" + _suffix(gains), dynamics, gains, nominal, "simplified")


def torque_level(
    dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None, voltage: str = "velocity"
) -> ControlLaw:
    """The comparison law that neglects the motors: I_d, w, alpha_hat of (6)-(9), then a static voltage.

    ``voltage``: "velocity" u = R0 I_d + Ke0 q' (main reading), "desired_velocity" u = R0 I_d + Ke0 qd',
    "resistive" u = R0 I_d. epsilon and eta are unused.
    """
    suffix = "" if voltage == "velocity" else f"_{voltage}"
    return _build("torque_level" + suffix, dynamics, gains, nominal, "torque_level", voltage)


def build_law(name: str, dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> ControlLaw:
    """A law by name: "full", "simplified", "torque_level" (or "torque_level_<voltage>")."""
    if name == "full":
        return full(dynamics, gains, nominal)
    if name == "simplified":
        return simplified(dynamics, gains, nominal)
    if name == "torque_level":
        return torque_level(dynamics, gains, nominal)
    for voltage in TORQUE_LEVEL_VOLTAGES:
        if name == f"torque_level_{voltage}":
            return torque_level(dynamics, gains, nominal, voltage)
    valid = list(LAW_NAMES) + [f"torque_level_{v}" for v in TORQUE_LEVEL_VOLTAGES[1:]]
    raise ValueError(f"unknown law {name!r}; valid laws are {valid}")
