"""The control laws: full (15)-(18), simplified (20)-(24), torque-level baseline, boundary layer.

Every law is a ``ControlLaw`` whose ``step`` maps measurements, the reference and the
controller state to the voltage and the state derivative. Only nominal motor knowledge
(L0, R0, Ke0) enters a law; the true K_N, L, R, K_e never do (K_N is absorbed in alpha_ak).

Where to check the gains: P and Q of (11)-(12) may be indefinite for a given gain set (the
paper's own may be); ``rled verify`` / ``controllers.lyapunov`` evaluate them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..robot_models import Actuators, Dynamics, alpha_ak
from .gains import Gains
from .shared_loop import ControllerSymbols, ManipulatorLoop, as_casadi, manipulator_loop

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
    spec: LawSpec
    build_seconds: float

    @property
    def discontinuous(self) -> bool:
        """The voltage has sgn(I~) (a switching law without boundary layer): simulators must hold it."""
        return self.spec.discontinuous_with(self.gains.epsilon)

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


# ---------------------------------------------------------------------------------------------
# What a law's own function is given and what it returns
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LawInputs:
    """The symbols a law's voltage function works on, all in terms of ``x`` (``ControllerSymbols``).

    ``state``: the named parts of x_c (the law's state layout); ``loop``: the shared (6)-(9);
    ``Itilde`` = I - I_d; ``s``: the switching vector standing for sgn(I~) (``step_switched``'s
    input); ``L0``, ``R0``, ``Ke0``: the nominal motor matrices.
    """

    x: ControllerSymbols
    state: Mapping[str, ca.SX]
    loop: ManipulatorLoop
    Itilde: ca.SX
    s: ca.SX
    L0: ca.SX | ca.DM  # constants, or symbols read at run time (controllers.parametric)
    R0: ca.SX | ca.DM
    Ke0: ca.SX | ca.DM
    gains: Gains


@dataclass(frozen=True, eq=False)
class LawTerms:
    """What a law's voltage function returns: the voltage u, the current derivative it uses
    (zero when none) and the derivatives of its own state parts (beyond nu and alpha_hat)."""

    u: ca.SX
    dId: ca.SX | ca.DM  # a constant zero for laws without a current derivative
    rates: Mapping[str, ca.SX] = field(default_factory=dict)


def _robust_voltage(c: LawInputs, dId: ca.SX) -> LawTerms:
    """u = L0 I_d' + R0 I_d + Ke0 qd' - delta_hat^T (||I_d'||, ||I_d||, ||qd'||) s, and delta_hat'."""
    norms = ca.vertcat(ca.norm_2(dId), ca.norm_2(c.loop.Id), ca.norm_2(c.x.dqd))
    robust_gain = ca.dot(c.state["delta_hat"], norms)
    u = c.L0 @ dId + c.R0 @ c.loop.Id + c.Ke0 @ c.x.dqd - robust_gain * c.s  # (15) / (21)
    ddelta = as_casadi(c.gains.eta) * norms * ca.norm_2(c.Itilde)  # (16)-(18) / (22)-(24)
    return LawTerms(u=u, dId=dId, rates={"delta_hat": ddelta})


def full_voltage(c: LawInputs) -> LawTerms:
    """(15)-(18): the exact I_d' = I_m' + d/dt(Phi_a alpha_hat)."""
    return _robust_voltage(c, c.loop.dIm + c.loop.dId_feedforward)


def simplified_voltage(c: LawInputs) -> LawTerms:
    """(21)-(24): the feedback part I_m' of (20) replaces I_d'."""
    return _robust_voltage(c, c.loop.dIm)


def _torque_level_voltage(back_emf: Callable[[LawInputs], ca.SX | ca.DM]) -> Callable[[LawInputs], LawTerms]:
    """u = R0 I_d + a back-EMF compensation: the motor as a static current source (PAPER_NOTES)."""

    def voltage(c: LawInputs) -> LawTerms:
        n = c.x.q.shape[0]
        return LawTerms(u=c.R0 @ c.loop.Id + back_emf(c), dId=ca.DM.zeros(n, 1))  # no current derivative

    return voltage


_BACK_EMF: dict[str, Callable[[LawInputs], ca.SX | ca.DM]] = {
    "velocity": lambda c: c.Ke0 @ c.x.dq,
    "desired_velocity": lambda c: c.Ke0 @ c.x.dqd,
    "resistive": lambda c: ca.DM.zeros(c.x.q.shape[0], 1),
}
"""The torque-level law's readings of its back-EMF term."""
TORQUE_LEVEL_VOLTAGES = tuple(_BACK_EMF)


# ---------------------------------------------------------------------------------------------
# The registry: every consumer reads the laws and their properties from here
# ---------------------------------------------------------------------------------------------

SHARED_STATE = ("nu", "alpha_hat")
"""Parts of x_c every law has: the filter state nu of (7) and alpha_hat of (8)."""


@dataclass(frozen=True)
class StatePart:
    """A part of x_c a law may add after the shared ones: its size and its value at t = 0."""

    size: int
    initial: Callable[[Gains], np.ndarray]


STATE_PARTS: dict[str, StatePart] = {
    "delta_hat": StatePart(3, lambda gains: gains.delta_hat0),
}
"""The law-specific parts of x_c, by name (the shared ones are ``SHARED_STATE``)."""


@dataclass(frozen=True)
class LawSpec:
    """A control law's identity: its voltage function and the properties its consumers read.

    ``state_parts``: the parts of x_c after ``SHARED_STATE`` (names in ``STATE_PARTS``);
    ``switches``: u has the robust term with sgn(I~) (a boundary layer when ``gains.epsilon``
    is set), which a simulator must treat; ``exact_dId``: u uses the exact I_d' (Phi_a_dot,
    and so the reference's third derivative); ``paper``: one of the paper's laws or readings
    (Section IV compares them all); ``main_reading``: False for an alternative reading of a
    paper law (``generated/`` and the other robots' default studies hold main readings only).
    """

    name: str
    voltage: Callable[[LawInputs], LawTerms]
    label: str
    state_parts: tuple[str, ...] = ()
    switches: bool = False
    exact_dId: bool = False
    paper: bool = False
    main_reading: bool = True

    def discontinuous_with(self, epsilon: float | None) -> bool:
        """u has sgn(I~) with these gains (a switching law without boundary layer)."""
        return self.switches and epsilon is None

    def __post_init__(self) -> None:
        unknown = [p for p in self.state_parts if p not in STATE_PARTS]
        if unknown:
            raise ValueError(f"law {self.name!r}: unknown state parts {unknown}; known are {list(STATE_PARTS)}")


LAWS: dict[str, LawSpec] = {}
"""The registry: law name -> ``LawSpec``. Add a law with ``register_law``."""


def register_law(spec: LawSpec) -> LawSpec:
    """Add ``spec`` to the registry (names are unique)."""
    if spec.name in LAWS:
        raise ValueError(f"a law named {spec.name!r} is already registered")
    LAWS[spec.name] = spec
    return spec


def law_spec(name: str) -> LawSpec:
    """The registered law ``name``; ValueError naming the valid laws otherwise."""
    try:
        return LAWS[name]
    except KeyError:
        raise ValueError(f"unknown law {name!r}; valid laws are {list(law_names())}") from None


def law_names(**properties: object) -> tuple[str, ...]:
    """Names of the registered laws whose ``LawSpec`` fields equal ``properties`` (all when none)."""
    return tuple(name for name, spec in LAWS.items() if all(getattr(spec, k) == v for k, v in properties.items()))


register_law(
    LawSpec(
        "full", full_voltage, "motor-aware law (15)-(18)", ("delta_hat",), switches=True, exact_dId=True, paper=True
    )
)
register_law(
    LawSpec("simplified", simplified_voltage, "simplified law (20)-(24)", ("delta_hat",), switches=True, paper=True)
)
register_law(
    LawSpec(
        "torque_level", _torque_level_voltage(_BACK_EMF["velocity"]), "torque-level law (motors neglected)", paper=True
    )
)
register_law(
    LawSpec(
        "torque_level_desired_velocity",
        _torque_level_voltage(_BACK_EMF["desired_velocity"]),
        "torque-level law, u = R0 I_d + Ke0 qd'",
        paper=True,
        main_reading=False,
    )
)
register_law(
    LawSpec(
        "torque_level_resistive",
        _torque_level_voltage(_BACK_EMF["resistive"]),
        "torque-level law, u = R0 I_d",
        paper=True,
        main_reading=False,
    )
)


# ---------------------------------------------------------------------------------------------
# Building a registered law
# ---------------------------------------------------------------------------------------------


def _layout(parts: tuple[str, ...], n: int, m: int) -> tuple[tuple[str, int, int], ...]:
    sizes = {"nu": n, "alpha_hat": n * m, **{p: STATE_PARTS[p].size for p in parts}}
    layout, start = [], 0
    for part in (*SHARED_STATE, *parts):
        layout.append((part, start, start + sizes[part]))
        start += sizes[part]
    return tuple(layout)


def _initial_alpha_hat(dynamics: Dynamics, gains: Gains, nominal: Actuators) -> np.ndarray:
    if gains.alpha_hat0 is not None:
        return np.asarray(gains.alpha_hat0, dtype=float)
    robot = dynamics.robot
    reg = dynamics.regressor
    if robot.nominal_model is not None:
        from ..robot_models.spatial import model_standard_parameters

        pi = np.concatenate([model_standard_parameters(robot.nominal_model), nominal.J])
        alpha = reg.parameters_of(pi)
    else:
        alpha = reg.alpha  # no nominal inertial data: the designer's CAD model is the model
    return alpha_ak(nominal.KN, alpha)


def build(
    spec: LawSpec,
    dynamics: Dynamics,
    gains: Gains,
    nominal: Actuators | None = None,
    parameters: ca.SX | None = None,
    initial_parameters: ca.SX | None = None,
) -> ControlLaw:
    """The ``ControlLaw`` of a law description; ``nominal`` defaults to the robot's nominal motors.

    With ``parameters`` (a symbol vector), ``gains`` and ``nominal`` may hold symbols taken from
    it (``controllers.parametric``) and every function takes it as one more, last input
    (``step(..., xc, p)``, ``step_switched(..., xc, s, p)``, ``switching(..., xc, p)``,
    ``initial_state_fn(q0, qd0, p, p0)``, ``initial_parameters`` = p0 holding the symbols only the
    initial state uses); without it the numbers are folded into the functions.
    """
    start = time.perf_counter()
    n, m = dynamics.n, dynamics.regressor.m
    nominal = nominal or dynamics.robot.nominal_actuators
    extra = [] if parameters is None else [parameters]
    extra_names = [] if parameters is None else ["p"]
    if parameters is None and not isinstance(nominal, Actuators):
        raise TypeError(f"nominal must be robot_models.Actuators, got {type(nominal).__name__}")
    if nominal.n != n:
        raise ValueError(f"nominal actuators describe {nominal.n} joints, the robot has {n}")
    gains.check_sizes(n, m)
    name = spec.name + ("_bl" if spec.switches and gains.epsilon is not None else "")
    layout = _layout(spec.state_parts, n, m)
    x = ControllerSymbols.create(n, layout[-1][2])
    state = {part: x.xc[a:b] for part, a, b in layout}
    loop = manipulator_loop(
        dynamics, gains, x, state["nu"], state["alpha_hat"], with_feedforward_derivative=spec.exact_dId
    )
    Itilde = x.I - loop.Id
    s = ca.SX.sym("s", n)
    L0, R0, Ke0 = (ca.diag(as_casadi(getattr(nominal, f))) for f in ("L", "R", "Ke"))
    terms = spec.voltage(LawInputs(x, state, loop, Itilde, s, L0, R0, Ke0, gains))
    rates = {"nu": loop.dnu, "alpha_hat": loop.dalpha_hat, **terms.rates}
    missing = [part for part, _, _ in layout if part not in rates]
    if missing:
        raise ValueError(f"law {spec.name!r} returns no rates for its state parts {missing}")
    dxc = ca.vertcat(*(rates[part] for part, _, _ in layout))
    switch = _robust_switch(Itilde, gains.epsilon) if spec.switches else ca.SX.zeros(n, 1)
    outputs = [terms.u, dxc, loop.Id, terms.dId, Itilde]
    inputs = x.inputs()
    names = list(ControllerSymbols.NAMES)
    step_switched = ca.Function(
        f"{name}_step_switched", inputs + [s] + extra, outputs, names + ["s"] + extra_names, list(OUTPUT_NAMES)
    )
    switching = ca.Function(f"{name}_switching", inputs + extra, [switch], names + extra_names, ["s"])
    step_outputs = [ca.substitute(o, s, switch) for o in outputs]
    step = ca.Function(f"{name}_step", inputs + extra, step_outputs, names + extra_names, list(OUTPUT_NAMES))
    q0, qd0 = ca.SX.sym("q0", n), ca.SX.sym("qd0", n)
    alpha_hat0 = gains.alpha_hat0 if parameters is not None else _initial_alpha_hat(dynamics, gains, nominal)
    initial_parts = [-(gains.gamma**2) * (q0 - qd0), as_casadi(alpha_hat0)]
    initial_parts += [as_casadi(STATE_PARTS[p].initial(gains)) for p in spec.state_parts]
    if initial_parameters is not None:
        extra, extra_names = extra + [initial_parameters], extra_names + ["p0"]
    initial = ca.Function(
        f"{name}_initial_state", [q0, qd0] + extra, [ca.vertcat(*initial_parts)], ["q0", "qd0"] + extra_names, ["xc0"]
    )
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
        spec=spec,
        build_seconds=time.perf_counter() - start,
    )


def build_law(name: str, dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> ControlLaw:
    """A registered law by name (``law_names()`` lists them)."""
    return build(law_spec(name), dynamics, gains, nominal)


def full(dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> ControlLaw:
    """The hybrid law (15)-(18) with the exact I_d' from Phi_a_dot; boundary layer if gains.epsilon.

    ``nominal`` carries L0, R0, Ke0 (the robot's nominal_actuators when omitted). Check P and Q
    of (11)-(12) for the gains with ``rled verify``: this law accepts gains that make them indefinite.
    """
    return build(LAWS["full"], dynamics, gains, nominal)


def simplified(dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> ControlLaw:
    """The simplified law (20)-(24): I_m' replaces I_d' in u and in delta_hat_1'; R0 I_d and I~ unchanged.

    Check P and Q of (11)-(12) for the gains with ``rled verify``.
    """
    return build(LAWS["simplified"], dynamics, gains, nominal)


def torque_level(
    dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None, voltage: str = "velocity"
) -> ControlLaw:
    """The comparison law that neglects the motors: I_d, w, alpha_hat of (6)-(9), then a static voltage.

    ``voltage``: "velocity" u = R0 I_d + Ke0 q' (main reading), "desired_velocity" u = R0 I_d + Ke0 qd',
    "resistive" u = R0 I_d. epsilon and eta are unused.
    """
    if voltage not in TORQUE_LEVEL_VOLTAGES:
        raise ValueError(f"torque_level voltage must be one of {TORQUE_LEVEL_VOLTAGES}, got {voltage!r}")
    suffix = "" if voltage == "velocity" else f"_{voltage}"
    return build(LAWS["torque_level" + suffix], dynamics, gains, nominal)
