"""The closed loop: the plant (1)-(2) with the TRUE parameters driven by a control law."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np

from ..robot_models import Actuators, Dynamics
from .laws import ControlLaw
from .reference import Reference
from .shared_loop import as_casadi
from .state_layout import StateLayout

OUTPUT_LAYOUT = ("u", "Id", "Itilde", "dId", "qd", "dqd")
"""The parts of the output y, n values each, in order (``ClosedLoop.split_outputs`` names them)."""

IMPERFECT_OUTPUT_LAYOUT = (*OUTPUT_LAYOUT, "u_applied", "q_measured", "I_measured")
"""The outputs of a loop with drive and sensor imperfections (``controllers.imperfections``):
also the voltage the drive applies and what the controller sees."""


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Closed-loop functions over the state x = [q, dq, I, xc].

    ``rhs(t, x) -> dx``; ``rhs_switched(t, x, s) -> dx`` with the law's switching vector as input,
    ``switching(t, x) -> s`` and the switching surface ``surface(t, x) -> I~`` (s = sgn(I~)); for sampled control ``plant(t, xp, u) -> dxp`` (xp = [q, dq, I])
    and ``controller(t, xp, xc) -> (u, dxc)``; ``outputs(t, x) -> y`` with y = [u, Id, I~, dId, qd, dqd],
    and ``outputs_switched(t, x, s)`` the same with the voltage for a given switching vector.

    A loop with run-time parameters (``n_parameters > 0``, ``controllers.parametric``) takes
    them as one more input of every function, last: ``rhs(t, x, p)``, ``plant(t, xp, u, p)``, ...
    They are numbers of the run, not state: the compiled driver passes them to every call.
    """

    law: ControlLaw
    reference: Reference
    actuators: Actuators
    n: int
    nx: int
    rhs: ca.Function
    rhs_switched: ca.Function
    switching: ca.Function
    surface: ca.Function
    plant: ca.Function
    controller: ca.Function
    outputs: ca.Function
    outputs_switched: ca.Function
    n_parameters: int = 0
    rhs_switched_unlimited: ca.Function | None = None
    output_layout: tuple[str, ...] = OUTPUT_LAYOUT

    @property
    def rhs_for_hold(self) -> ca.Function:
        """``rhs_switched`` without the drive's clamps (the structure the step-ahead sign is chosen from)."""
        return self.rhs_switched_unlimited if self.rhs_switched_unlimited is not None else self.rhs_switched

    @property
    def layout(self) -> StateLayout:
        """The rows of x = [q, dq, I, x_c]."""
        return StateLayout(self.n, self.nx - 3 * self.n)

    @property
    def n_plant(self) -> int:
        """Size of the plant state [q, dq, I]."""
        return 3 * self.n

    def initial_state(
        self,
        q0: np.ndarray,
        dq0: Sequence[float] | np.ndarray | None = None,
        I0: Sequence[float] | np.ndarray | None = None,
        parameters: np.ndarray | None = None,
        initial_parameters: np.ndarray | None = None,
    ) -> np.ndarray:
        """x(0) for the given plant state; the controller starts with w(0) = 0.

        A loop with run-time parameters (``n_parameters > 0``, ``controllers.parametric``) needs
        their values, ``parameters``, and the values only x_c(0) uses, ``initial_parameters``
        (alpha_hat(0), delta_hat(0)).
        """
        n = self.n
        q0 = np.asarray(q0, dtype=float).reshape(-1)
        if q0.size != n or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be {n} finite values, got {q0.tolist()}")
        dq0 = np.zeros(n) if dq0 is None else np.asarray(dq0, dtype=float).reshape(-1)
        I0 = np.zeros(n) if I0 is None else np.asarray(I0, dtype=float).reshape(-1)
        qd0 = self.reference(0.0)[0]
        if self.n_parameters == 0:
            return np.concatenate([q0, dq0, I0, self.law.initial_state(q0, qd0)])
        p = np.asarray(parameters, dtype=float).reshape(-1) if parameters is not None else np.zeros(0)
        if p.size != self.n_parameters:
            raise ValueError(f"this loop takes {self.n_parameters} run-time parameters, got {p.size}")
        p0 = np.asarray(initial_parameters if initial_parameters is not None else [], dtype=float).reshape(-1)
        xc0 = np.asarray(self.law.initial_state_fn(q0, qd0, p, p0), dtype=float).ravel()
        return np.concatenate([q0, dq0, I0, xc0])

    def split(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Named parts of state rows (works on a single state or a log of states)."""
        x = np.asarray(x)
        q, dq, current = self.layout.plant_parts(x)
        parts = {"q": q, "dq": dq, "I": current}
        for name, start, stop in self.law.state_layout:
            parts[name] = x[..., self.n_plant + start : self.n_plant + stop]
        return parts

    def split_outputs(self, y: np.ndarray) -> dict[str, np.ndarray]:
        """Named parts (``output_layout``) of output rows (a single output or a log of outputs)."""
        n = self.n
        y = np.asarray(y)
        return {name: y[..., k * n : (k + 1) * n] for k, name in enumerate(self.output_layout)}


def current_rates(actuators: Actuators, nx: int) -> np.ndarray:
    """R/L of ``actuators`` on the current rows 2n..3n of a closed-loop state of size nx, 0 elsewhere:
    the linear part of (2) that the exponential scheme integrates exactly (``codegen.schemes``)."""
    rates = np.zeros(nx)
    rates[StateLayout(actuators.n).I] = actuators.R / actuators.L
    return rates


class MotorConstants(Protocol):
    """What ``plant_rhs`` reads of the motors: ``Actuators``, or symbols standing in for them."""

    @property
    def L(self) -> object:
        """Inductances L, one per motor [H]."""

    @property
    def R(self) -> object:
        """Resistances R, one per motor [Ohm]."""

    @property
    def Ke(self) -> object:
        """Back-EMF constants K_e, one per motor [V s/rad]."""

    @property
    def KN(self) -> object:
        """Torque constants K_N, one per motor [N m/A]."""


def plant_rhs(
    dynamics: Dynamics,
    actuators: Actuators | MotorConstants,
    xp: ca.SX,
    u: ca.SX,
    forward: Callable[[ca.SX, ca.SX, ca.SX], ca.SX] | None = None,
) -> ca.SX:
    """(1)-(2): M(q) q'' + B q' + G = K_N I and L I' + R I + K_e q' = u, with the given (true) motors.

    ``actuators`` may hold symbols and ``forward(q, dq, tau) -> ddq`` replace
    ``dynamics.forward_dynamics`` (run-time parameters, ``controllers.parametric``).
    """
    q, dq, current = StateLayout(dynamics.n).plant_parts(xp)
    forward = forward or dynamics.forward_dynamics
    KN, R, Ke, L = (as_casadi(getattr(actuators, f)) for f in ("KN", "R", "Ke", "L"))
    ddq = forward(q, dq, KN * current)
    dI = (u - R * current - Ke * dq) / L
    return ca.vertcat(dq, ddq, dI)


def closed_loop(
    dynamics: Dynamics,
    law: ControlLaw,
    reference: Reference,
    actuators: Actuators | None = None,
    plant: ca.Function | None = None,
    drive: ca.Function | None = None,
    measure: ca.Function | None = None,
) -> ClosedLoop:
    """Connect ``law`` to the plant with the robot's TRUE motors (``dynamics.robot.actuators`` unless given).

    ``plant(xp[3n], u[n], p[np]) -> dxp[3n]`` (``controllers.parametric``) replaces the plant of
    fixed numbers by one whose parameters ``p`` are a run-time input, so one compiled loop
    serves every value: every function of the loop then takes p as its last input, and
    ``law`` must take the same p as its last input. With such a plant, ``drive(xp[3n], u, p)
    -> u_applied`` and ``measure(xp[3n], p) -> (q_m, I_m)`` add the drive's clamps and the
    sensors (``controllers.imperfections``): the plant gets ``u_applied``, the law ``q_m`` and
    ``I_m``; ``rhs_switched_unlimited`` is the loop without the clamps and y gains
    ``IMPERFECT_OUTPUT_LAYOUT``'s three parts.
    """
    n = dynamics.n
    if law.n != n or reference.n != n:
        raise ValueError(f"law has n={law.n}, reference n={reference.n}, robot n={n}; they must agree")
    if (drive is not None or measure is not None) and plant is None:
        raise ValueError("drive and measure need a plant with run-time parameters (controllers.parametric)")
    actuators = actuators or dynamics.robot.actuators
    n_par = 0 if plant is None else int(plant.numel_in(2))
    nxc = law.nxc
    t = ca.SX.sym("t")
    xp = ca.SX.sym("xp", 3 * n)
    xc = ca.SX.sym("xc", nxc)
    u_in = ca.SX.sym("u", n)
    s = ca.SX.sym("s", n)
    pv = ca.SX.sym("p", n_par)
    p = [] if plant is None else [pv]
    q, dq, current = StateLayout(n).plant_parts(xp)
    ref = reference.function(t)
    q_seen, current_seen = (q, current) if measure is None else measure(xp, pv)
    args = [q_seen, dq, current_seen, *ref, xc]
    u_sw, dxc_sw, Id, dId, Itilde = law.step_switched(*args, s, *p)
    switch = law.switching(*args, *p)
    x = ca.vertcat(xp, xc)
    u_applied = u_in if drive is None else drive(xp, u_in, pv)
    dxp_of_u = plant_rhs(dynamics, actuators, xp, u_in) if plant is None else plant(xp, u_applied, pv)
    dx_sw = ca.vertcat(ca.substitute(dxp_of_u, u_in, u_sw), dxc_sw)
    named = {
        "u": u_sw,
        "Id": Id,
        "Itilde": Itilde,
        "dId": dId,
        "qd": ref[0],
        "dqd": ref[1],
        "u_applied": ca.substitute(u_applied, u_in, u_sw),
        "q_measured": q_seen,
        "I_measured": current_seen,
    }
    layout = OUTPUT_LAYOUT if drive is None and measure is None else IMPERFECT_OUTPUT_LAYOUT
    y_sw = ca.vertcat(*(named[part] for part in layout))
    name = f"{dynamics.robot_name}_{law.name}"

    def function(label: str, inputs: list[tuple[str, ca.SX]], outputs: list[tuple[str, ca.SX]]) -> ca.Function:
        """A loop function; p its last input when the loop has run-time parameters."""
        inputs = inputs + [("p", pv)] * (plant is not None)
        return ca.Function(
            label, [v for _, v in inputs], [v for _, v in outputs], [k for k, _ in inputs], [k for k, _ in outputs]
        )

    unlimited = None
    if drive is not None:
        if plant is None:  # unreachable: checked above
            raise ValueError("drive and measure need a plant with run-time parameters (controllers.parametric)")
        ideal = ca.vertcat(ca.substitute(plant(xp, u_in, pv), u_in, u_sw), dxc_sw)
        unlimited = function(f"{name}_rhs_switched_unlimited", [("t", t), ("x", x), ("s", s)], [("dx", ideal)])
    # The law as it stands: the switching vector is the law's own sgn(I~) (or boundary layer).
    u, dxc, dx, y = ca.substitute([u_sw, dxc_sw, dx_sw, y_sw], [s], [switch])
    return ClosedLoop(
        law=law,
        reference=reference,
        actuators=actuators,
        n=n,
        nx=3 * n + nxc,
        rhs=function(f"{name}_rhs", [("t", t), ("x", x)], [("dx", dx)]),
        rhs_switched=function(f"{name}_rhs_switched", [("t", t), ("x", x), ("s", s)], [("dx", dx_sw)]),
        switching=function(f"{name}_switching", [("t", t), ("x", x)], [("s", switch)]),
        surface=function(f"{name}_surface", [("t", t), ("x", x)], [("Itilde", Itilde)]),
        plant=function(f"{dynamics.robot_name}_plant", [("t", t), ("xp", xp), ("u", u_in)], [("dxp", dxp_of_u)]),
        controller=function(f"{name}_controller", [("t", t), ("xp", xp), ("xc", xc)], [("u", u), ("dxc", dxc)]),
        outputs=function(f"{name}_outputs", [("t", t), ("x", x)], [("y", y)]),
        outputs_switched=function(f"{name}_outputs_switched", [("t", t), ("x", x), ("s", s)], [("y", y_sw)]),
        n_parameters=n_par,
        rhs_switched_unlimited=unlimited,
        output_layout=layout,
    )
