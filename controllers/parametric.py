"""Closed loops whose numbers are read at run time: one compiled library for every parameter set.

The constant-folded loop (``controllers.loop`` with a ``Gains`` and ``Actuators``) bakes
every number into its expressions, so each variation of a gain, a motor or a load is a new C
source. Here the same equations are built once on a symbol vector ``p`` laid out by
:class:`ParameterLayout`:

* gains of (6)-(9) and (15)-(18): kappa, gamma, Gamma, sigma, eta, delta_hat(0), epsilon (the
  boundary-layer laws only), alpha_hat_ak(0);
* the nominal motor knowledge of the law: L0, R0, Ke0;
* the true plant: L, R, Ke, KN, J per joint and the standard inertial parameters pi of every
  body (10 each, ``spatial.model_standard_parameters`` order), through the articulated-body
  algorithm on symbols (``robot_models.dynamics.parametric_forward_dynamics``). A catalogue
  override such as the two-link arm's ``load_mass`` reaches the plant through pi.

Every function of the loop takes ``p`` as its last input, and the compiled driver passes the
run's p to every call (``codegen.sim_problem.ClosedLoopProblem.parameters``): the state is
x = [q, dq, I, xc] as in the constant-folded loop, so the integrator's stages, its Jacobians and
its error norm see the same state. delta_hat(0) and alpha_hat_ak(0) only set x_c(0): they form a
second vector ``p0`` (:func:`initial_layout`) given to the initial state and are not passed to
the driver (for ur5, alpha_hat_ak(0) alone has n*m = 240 entries). :class:`ParameterSet` holds the
numbers of one run, validated, and :meth:`ParameterSet.vector` packs them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..robot_models import Actuators, Dynamics
from ..robot_models.catalogue import load_robot, robot_load
from ..robot_models.dynamics import parametric_forward_dynamics
from ..robot_models.numbers import real_vector
from ..robot_models.regressor import standard_parameter_names
from ..robot_models.spatial import model_standard_parameters
from .gains import Gains
from .imperfections import Imperfections, drive_voltage, layout_entries, measured
from .laws import ControlLaw, _initial_alpha_hat, build, law_spec
from .loop import ClosedLoop, closed_loop, current_rates, plant_rhs
from .parameter_schema import PARAMETERS, Group, names, parameter
from .reference import Reference
from .state_layout import StateLayout

GAIN_ENTRIES = names(Group.GAIN)
NOMINAL_ENTRIES = names(Group.NOMINAL)
TRUE_ENTRIES = (*names(Group.TRUE), *names(Group.INERTIAL))


@dataclass(frozen=True)
class ParameterLayout:
    """Where each named parameter sits in the run-time vector p: ``entries`` = ((name, size), ...)."""

    entries: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        """Length of p."""
        return sum(size for _, size in self.entries)

    def slices(self) -> dict[str, slice]:
        """name -> slice of p."""
        out, start = {}, 0
        for name, size in self.entries:
            out[name] = slice(start, start + size)
            start += size
        return out

    def split(self, p: ca.SX) -> dict[str, ca.SX]:
        """The named parts of a symbol vector p."""
        return {name: p[sl] for name, sl in self.slices().items()}

    def pack(self, values: Mapping[str, np.ndarray | float]) -> np.ndarray:
        """p from named values (names outside the layout are not used); ValueError naming a
        missing or wrongly sized entry."""
        names = [name for name, _ in self.entries]
        missing = [k for k in names if k not in values]
        if missing:
            raise ValueError(f"parameter values miss {missing}; the layout is {names}")
        parts = []
        for name, size in self.entries:
            v = np.asarray(values[name], dtype=float).reshape(-1)
            if v.size != size:
                raise ValueError(f"parameter {name!r} has {v.size} values, the compiled loop takes {size}")
            parts.append(v)
        return np.concatenate(parts) if parts else np.zeros(0)


INITIAL_ONLY = names(Group.GAIN, carried=False)
"""Parameters only x_c(0) uses: passed to the initial state, not carried through the run."""


def _entries(group: Group, n: int, m: int = 0, n_inertial: int = 0, **roles: bool) -> tuple[tuple[str, int], ...]:
    return tuple((name, parameter(name).count(n, m, n_inertial)) for name in names(group, **roles))


def initial_layout(n: int, m: int) -> ParameterLayout:
    """The layout of p0, the values only the initial state x_c(0) uses (``INITIAL_ONLY``)."""
    return ParameterLayout(_entries(Group.GAIN, n, m, carried=False))


def law_parameter_layout(n: int, epsilon: bool) -> ParameterLayout:
    """The layout of the law's own run-time parameters: the gains (without the ``INITIAL_ONLY``
    ones) and the nominal motors L0, R0, Ke0; ``epsilon`` for a boundary-layer law."""
    gains = tuple(e for e in _entries(Group.GAIN, n, carried=True) if epsilon or not parameter(e[0]).boundary_layer)
    return ParameterLayout(gains + _entries(Group.NOMINAL, n))


def parameter_layout(n: int, m: int, n_inertial: int, epsilon: bool, imperfections: bool = False) -> ParameterLayout:
    """The layout of p, carried in the state, for n joints and n_inertial standard parameters:
    the law's (:func:`law_parameter_layout`; ``epsilon`` for a boundary-layer law), then the true
    plant's; ``imperfections`` appends the drive and sensor levels (``controllers.imperfections``)."""
    true = _entries(Group.TRUE, n) + _entries(Group.INERTIAL, n, n_inertial=n_inertial)
    extra = tuple(layout_entries(n)) if imperfections else ()
    return ParameterLayout(law_parameter_layout(n, epsilon).entries + true + extra)


def structural_zeros(dynamics: Dynamics) -> tuple[int, ...]:
    """The standard parameters pi (their indices) that the robot's structure keeps at zero: zero in
    its model and, for a catalogue robot with a payload (``robot_models.catalogue.robot_load``),
    also without the payload and with it at half its mass limit (so every ``--load-mass`` keeps
    them zero). For
    the planar two-link arm these are the out-of-plane terms (my, mz, Ixy, Ixz, Iyz of each
    link); for ur5 and panda the entries their URDF inertias leave at zero. Like a joint axis, they
    are part of the structure a library with run-time parameters is compiled for: its plant
    folds them in, and :func:`check_structure` refuses a run that sets one."""
    pi = model_standard_parameters(dynamics.robot.model)
    zero = pi == 0.0
    load = robot_load(dynamics.robot.name)
    if load is not None:  # without the payload and with a heavy one, as --load-mass may set it
        for mass in (0.0, 0.5 * load.limit):
            zero &= model_standard_parameters(load_robot(dynamics.robot.name, **{load.override: mass}).model) == 0.0
    return tuple(int(i) for i in np.flatnonzero(zero))


def inertial_names(dynamics: Dynamics, indices: tuple[int, ...] | list[int]) -> list[str]:
    """``joint.parameter`` names (``robot_models.regressor.standard_parameter_names``) of entries
    of pi, for messages."""
    names = standard_parameter_names(tuple(dynamics.robot.model.names)[1:])
    return [names[i] for i in indices]


@dataclass(frozen=True, eq=False)
class ParametricLoop:
    """A closed loop with run-time parameters: ``loop`` (x = [q, dq, I, xc], every function
    taking p last), the ``layout`` of p, the ``initial`` layout of p0 (values only x_c(0) uses)
    and ``rates(p) -> lambda``, R/L of the true motors on the current rows of x (the
    exponential scheme); ``fixed_zeros``: the entries of pi the plant keeps at zero
    (:func:`structural_zeros`, empty when every entry is a run-time value)."""

    loop: ClosedLoop
    layout: ParameterLayout
    initial: ParameterLayout
    rates: ca.Function
    fixed_zeros: tuple[int, ...] = ()

    def index(self, name: str) -> int:
        """The first entry of parameter ``name`` in p (KeyError if the layout lacks it)."""
        return self.layout.slices()[name].start

    def check_structure(self, parameters: ParameterSet, dynamics: Dynamics) -> None:
        """ValueError naming the entries and the fix when ``parameters`` sets an entry of pi that
        this loop keeps at zero (:func:`structural_zeros`)."""
        pi = parameters.inertial
        bad = [i for i in self.fixed_zeros if i < pi.size and pi[i] != 0.0]
        if bad:
            values = {name: float(pi[i]) for name, i in zip(inertial_names(dynamics, bad), bad, strict=True)}
            raise ValueError(
                f"the inertial parameters {values} are non-zero, but this library was compiled for a structure that keeps "
                "them at zero (the robot model's zeros); build it with every inertial parameter at run time: "
                "ParametricSimulator.build(..., structure=False)"
            )


def parametric_closed_loop(
    dynamics: Dynamics,
    law: str,
    reference: Reference,
    boundary_layer: bool,
    imperfections: bool = False,
    fixed_zeros: tuple[int, ...] = (),
) -> ParametricLoop:
    """The registered law ``law`` on ``dynamics``' structure with every number a parameter.

    ``boundary_layer`` selects the law's boundary-layer variant (epsilon a parameter) for the
    switching laws; it has no effect on laws without a robust term. ``imperfections`` adds the
    drive's clamps and the sensors of ``controllers.imperfections``, their levels parameters too.
    ``fixed_zeros``: entries of pi the plant keeps at zero (:func:`structural_zeros`; their
    entries of p stay in the layout and are not read).
    """
    spec = law_spec(law)
    n, m = dynamics.n, dynamics.regressor.m
    n_inertial = model_standard_parameters(dynamics.robot.model).size
    layout = parameter_layout(n, m, n_inertial, epsilon=spec.switches and boundary_layer, imperfections=imperfections)
    initial = initial_layout(n, m)
    control = _law_on(spec, dynamics, layout)

    xp, u, pp = ca.SX.sym("xp", 3 * n), ca.SX.sym("u", n), ca.SX.sym("p", layout.size)
    true = layout.split(pp)
    forward = parametric_forward_dynamics(dynamics.robot)
    motors = _motors(true, names(Group.TRUE))
    pi = ca.SX(true["pi"])
    for i in fixed_zeros:  # folded: the structure's zeros cost nothing in the articulated-body algorithm
        pi[i] = 0.0
    dxp = plant_rhs(
        dynamics,
        motors,
        xp,
        u,
        forward=lambda q, dq, tau: forward(q, dq, tau, pi, true["J"]),
    )
    plant = ca.Function(f"{dynamics.robot_name}_parametric_plant", [xp, u, pp], [dxp], ["xp", "u", "p"], ["dxp"])
    drive = measure = None
    if imperfections:
        q, dq, current = StateLayout(n).plant_parts(xp)
        applied = drive_voltage(u, current, dq, true["R"], true["Ke"], true["voltage_limit"], true["current_limit"])
        drive = ca.Function(f"{dynamics.robot_name}_drive", [xp, u, pp], [applied], ["xp", "u", "p"], ["u_applied"])
        q_m, current_m = measured(q, current, true["encoder_step"], true["noise_std"], true["noise"])
        measure = ca.Function(f"{dynamics.robot_name}_sensors", [xp, pp], [q_m, current_m], ["xp", "p"], ["q_m", "I_m"])
    loop = closed_loop(dynamics, control, reference, plant=plant, drive=drive, measure=measure)

    lam = ca.SX.zeros(loop.nx, 1)
    lam[loop.layout.I] = true["R"] / true["L"]
    rates = ca.Function(f"{loop.rhs.name()}_current_rates", [pp], [lam], ["p"], ["lam"])
    return ParametricLoop(loop=loop, layout=layout, initial=initial, rates=rates, fixed_zeros=tuple(fixed_zeros))


def _motors(part: Mapping[str, ca.SX], entries: tuple[str, ...]) -> Actuators:
    """Symbolic motors from the schema's entries of p (each names its ``Actuators`` field)."""
    fields = {parameter(name).motor_field: part[name] for name in entries}
    return Actuators.symbolic(**{field: value for field, value in fields.items() if field is not None})


def _law_on(spec, dynamics: Dynamics, layout: ParameterLayout) -> ControlLaw:
    """The law of ``spec`` with its gains and nominal motors read from p (``layout``) and p0
    (:func:`initial_layout`): ``step(..., xc, p)``, ``initial_state_fn(q0, qd0, p, p0)``."""
    initial = initial_layout(dynamics.n, dynamics.regressor.m)
    p, p0 = ca.SX.sym("p", layout.size), ca.SX.sym("p0", initial.size)
    part = {**layout.split(p), **initial.split(p0)}
    gains = Gains.symbolic(**{name: part.get(name) for name in GAIN_ENTRIES})
    nominal = _motors(part, NOMINAL_ENTRIES)
    return build(spec, dynamics, gains, nominal, parameters=p, initial_parameters=p0)


@dataclass(frozen=True, eq=False)
class ParametricLaw:
    """A law whose gains and nominal motors are run-time inputs (``codegen`` --runtime-gains):
    ``law.step(..., xc, p)`` and ``law.initial_state_fn(q0, qd0, p, p0)`` with p laid out by
    ``layout`` (:func:`law_parameter_layout`) and p0 by ``initial`` (:func:`initial_layout`)."""

    law: ControlLaw
    layout: ParameterLayout
    initial: ParameterLayout

    def defaults(self, dynamics: Dynamics, gains: Gains, nominal: Actuators | None = None) -> dict[str, np.ndarray]:
        """Every entry of p and p0 for ``gains`` and the nominal motors (the robot's unless
        given): the values the constant-folded law of these numbers folds in."""
        values = ParameterSet.of(dynamics, gains, nominal).values()
        names = [name for name, _ in (*self.layout.entries, *self.initial.entries)]
        return {name: np.asarray(values[name], dtype=float).reshape(-1) for name in names}


def parametric_law(dynamics: Dynamics, law: str, boundary_layer: bool) -> ParametricLaw:
    """The registered law ``law`` on ``dynamics`` with its gains (kappa, gamma, Gamma, sigma, eta,
    delta_hat(0), epsilon for the boundary-layer variant, alpha_hat(0)) and nominal motors (L0,
    R0, Ke0) as run-time inputs; the robot model itself stays folded in."""
    spec = law_spec(law)
    layout = law_parameter_layout(dynamics.n, epsilon=spec.switches and boundary_layer)
    return ParametricLaw(
        law=_law_on(spec, dynamics, layout), layout=layout, initial=initial_layout(dynamics.n, dynamics.regressor.m)
    )


def _finite_vector(label: str, value: object, size: int | None = None) -> np.ndarray:
    """Finite real numbers of any sign (``robot_models.numbers``: booleans and strings refused)."""
    return real_vector(label, value, size)


@dataclass(frozen=True, eq=False)
class ParameterSet:
    """The numbers of one run of a parametric loop, validated.

    ``gains``, ``nominal`` (the law's L0, R0, Ke0), ``actuators`` (the true motors),
    ``inertial`` (the true standard parameters pi of every body) and ``alpha_hat0`` (the
    estimate's start: ``gains.alpha_hat0``, or the nominal alpha_ak when the gains leave it
    None, which may have negative entries). Build one with :meth:`of` (or
    ``studies.simulate.parametric_simulator.parameter_set`` from a scenario).
    """

    gains: Gains
    nominal: Actuators
    actuators: Actuators
    inertial: np.ndarray
    alpha_hat0: np.ndarray
    imperfections: Imperfections = Imperfections()

    def __post_init__(self) -> None:
        for label, value, kind in (
            ("gains", self.gains, Gains),
            ("nominal", self.nominal, Actuators),
            ("actuators", self.actuators, Actuators),
            ("imperfections", self.imperfections, Imperfections),
        ):
            if not isinstance(value, kind):
                raise TypeError(f"ParameterSet.{label} must be {kind.__name__}, got {type(value).__name__}")
        object.__setattr__(self, "alpha_hat0", _finite_vector("ParameterSet.alpha_hat0", self.alpha_hat0))
        if self.nominal.n != self.actuators.n or self.gains.Gamma.size != self.actuators.n:
            raise ValueError(
                f"ParameterSet: nominal motors have {self.nominal.n} joints, true motors {self.actuators.n}, "
                f"Gains.Gamma {self.gains.Gamma.size}; they must agree"
            )
        inertial = _finite_vector("ParameterSet.inertial (standard parameters pi)", self.inertial)
        masses = inertial[0::10]
        if np.any(masses < 0):
            raise ValueError(f"ParameterSet.inertial has negative body masses {masses.tolist()}")
        object.__setattr__(self, "inertial", inertial)

    @classmethod
    def of(
        cls,
        dynamics: Dynamics,
        gains: Gains,
        nominal: Actuators | None = None,
        actuators: Actuators | None = None,
        inertial: np.ndarray | None = None,
        imperfections: Imperfections | None = None,
    ) -> ParameterSet:
        """A set for ``dynamics``' robot: the robot's nominal and true motors and its model's
        standard parameters unless given; alpha_hat0 from the nominal model when the gains leave it None."""
        robot = dynamics.robot
        nominal = nominal or robot.nominal_actuators
        actuators = actuators or robot.actuators
        gains.check_sizes(dynamics.n, dynamics.regressor.m)
        pi = model_standard_parameters(robot.model) if inertial is None else inertial
        return cls(
            gains=gains,
            nominal=nominal,
            actuators=actuators,
            inertial=np.asarray(pi, dtype=float),
            alpha_hat0=_initial_alpha_hat(dynamics, gains, nominal),
            imperfections=imperfections if imperfections is not None else Imperfections(),
        )

    def values(self) -> dict[str, np.ndarray | float]:
        """Every named parameter of :func:`parameter_layout` (epsilon only when set)."""
        resolved = {"alpha_hat0": self.alpha_hat0}  # the gains' value, or the nominal model's when None
        sources = {Group.NOMINAL: self.nominal, Group.TRUE: self.actuators}
        out: dict[str, np.ndarray | float] = {}
        for p in PARAMETERS:
            if p.group == Group.GAIN:
                value = resolved.get(p.name, getattr(self.gains, p.name))
            elif p.group in sources:
                value = getattr(sources[p.group], p.motor_field or p.name)
            elif p.group == Group.INERTIAL:
                value = self.inertial
            else:
                continue  # the imperfections' levels come from Imperfections.values
            if value is not None:  # epsilon only when set
                out[p.name] = value
        return out

    def vector(
        self, layout: ParameterLayout, switches: bool = True, dt: float | None = None, mode: str = "continuous"
    ) -> np.ndarray:
        """p for ``layout``; ValueError when the set does not fit the compiled loop. ``switches``:
        the loop's law has the robust term (else a given epsilon is unused and dropped); ``dt``
        and ``mode`` of the run set the noise period of a loop with imperfections."""
        values = self.values()
        entries = dict(layout.entries)
        if "noise" in entries:
            values.update(self.imperfections.values(self.actuators.n, dt=dt, mode=mode))
        elif self.imperfections.active:
            raise ValueError(
                f"the imperfections {self.imperfections.as_dict()} need a simulator compiled with "
                "them (ParametricSimulator.build(..., imperfections=True))"
            )
        if "epsilon" in values and "epsilon" not in entries:
            if switches:
                raise ValueError(
                    f"Gains.epsilon={self.gains.epsilon!r} is set but this simulator was compiled for the sgn law; "
                    "build one for the boundary-layer law (scenario gains with epsilon) or drop epsilon"
                )
            values.pop("epsilon")
        if "epsilon" in entries and "epsilon" not in values:
            raise ValueError(
                "Gains.epsilon is None but this simulator was compiled for the boundary-layer law; "
                "give the boundary-layer width epsilon"
            )
        if values["pi"].size != entries["pi"]:  # type: ignore[union-attr]  # pi: the inertial array
            raise ValueError(
                f"ParameterSet.inertial has {values['pi'].size} standard parameters, the compiled robot "  # type: ignore[union-attr]  # as above
                f"structure takes {entries['pi']} (10 per body)"
            )
        return layout.pack(values)

    def decay(self, nx: int) -> np.ndarray:
        """R/L of the true motors on the current rows of x = [q, dq, I, xc], 0 elsewhere."""
        return current_rates(self.actuators, nx)


__all__ = [
    "INITIAL_ONLY",
    "ParameterLayout",
    "ParameterSet",
    "ParametricLaw",
    "ParametricLoop",
    "initial_layout",
    "law_parameter_layout",
    "parameter_layout",
    "inertial_names",
    "parametric_closed_loop",
    "parametric_law",
    "structural_zeros",
]
