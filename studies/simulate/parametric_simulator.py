"""Build once, run many: a compiled closed loop that takes its numbers at run time.

    sim = ParametricSimulator.build(paper_scenario(horizon=0.1), "full")   # compiles (or loads) once
    for mass in np.linspace(0.0, 60.0, 100):
        result = sim.run(sim.parameters(load_mass=mass))                   # simulation only

One library per (robot structure, law, boundary layer or not, switching, scheme): its C source
holds no gain, motor or inertial value (``controllers.parametric``), so its cache key is the same
for every parameter set and no run compiles; the driver passes the run's numbers to every call
(``codegen.sim_problem.ClosedLoopProblem.parameters``). Every host run takes this path
(``studies.simulate.run.build_simulators``). The constant-folded loop
(``studies.simulate.run.folded_simulators``, ``generated/``) stays the firmware's form and the
oracle these runs are tested against.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from dataclasses import dataclass
from typing import cast

import numpy as np

from ... import robot_models
from ...codegen.schemes import Scheme
from ...codegen.sim_problem import DriverRows, Mode
from ...codegen.simulator import CompiledSimulator, SimulationResult, compile_simulator
from ...controllers import ClosedLoop, Gains
from ...controllers.imperfections import Imperfections
from ...controllers.laws import law_spec
from ...controllers.parameter_schema import Group, names, parameter
from ...controllers.parametric import ParameterSet, ParametricLoop, parametric_closed_loop, structural_zeros
from ...robot_models import Actuators
from ..scenario.model import Scenario, adaptive_grid
from .law_simulator import build_key, problem_of

log = logging.getLogger(__name__)

GAIN_FIELDS = names(Group.GAIN)
TRUE_MOTOR_FIELDS = names(Group.TRUE)
NOMINAL_MOTOR_FIELDS = {name: parameter(name).motor_field for name in names(Group.NOMINAL)}
WHOLE = ("gains", "actuators", "nominal", "inertial")
IMPERFECTION_FIELDS = ("imperfections", *(f.name for f in dataclasses.fields(Imperfections)))


def parameter_set(scenario: Scenario, dynamics: robot_models.Dynamics, **overrides: object) -> ParameterSet:
    """The numbers of ``scenario`` with ``overrides``, validated (errors name the bad value).

    Overrides: a gain field (``kappa``, ``gamma``, ``Gamma``, ``sigma``, ``eta``, ``delta_hat0``,
    ``epsilon``, ``alpha_hat0``) or ``gains``; a true motor field (``L``, ``R``, ``Ke``, ``KN``,
    ``J``, one value per joint) or ``actuators``; a nominal one (``L0``, ``R0``, ``Ke0``) or
    ``nominal``; ``inertial`` (the true standard parameters pi); any other name is a catalogue
    override of the robot (e.g. ``load_mass`` of the two-link arm), applied on top of
    ``scenario.robot_overrides``, which sets the true model (and the nominal one it defines);
    ``imperfections`` or one of its fields (``voltage_limit``, ``current_noise_std``, ...)
    replaces ``scenario.imperfections``.
    """
    robot_changes = {
        k: v
        for k, v in overrides.items()
        if k not in (*GAIN_FIELDS, *TRUE_MOTOR_FIELDS, *NOMINAL_MOTOR_FIELDS, *WHOLE, *IMPERFECTION_FIELDS)
    }
    if robot_changes or scenario.robot_overrides:  # the scenario's own overrides hold for every set
        robot = robot_models.load_robot(scenario.robot, **{**dict(scenario.robot_overrides), **robot_changes})
        if robot.n != dynamics.n:
            raise ValueError(
                f"the overrides {robot_changes} give a robot with {robot.n} joints; "
                f"the compiled structure has {dynamics.n}"
            )
        dynamics = dataclasses.replace(dynamics, robot=robot)  # the same structure, other numbers
    robot = dynamics.robot
    gains = overrides.get("gains", scenario.gains)
    if not isinstance(gains, Gains):
        raise TypeError(f"gains must be controllers.Gains, got {type(gains).__name__}")
    gain_changes = {k: overrides[k] for k in GAIN_FIELDS if k in overrides}
    if gain_changes:
        gains = gains.replace(**gain_changes)
    actuators = overrides.get("actuators", robot.actuators)
    nominal = overrides.get("nominal", robot.nominal_actuators)
    for label, value in (("actuators", actuators), ("nominal", nominal)):
        if not isinstance(value, Actuators):
            raise TypeError(f"{label} must be robot_models.Actuators, got {type(value).__name__}")
    actuators = _motors(actuators, {k: k for k in TRUE_MOTOR_FIELDS}, overrides, "true motors")  # type: ignore[arg-type]  # Actuators: checked above
    nominal = _motors(nominal, NOMINAL_MOTOR_FIELDS, overrides, "nominal motors")  # type: ignore[arg-type]  # Actuators: checked above
    inertial = overrides.get("inertial")
    imperfections = overrides.get("imperfections", scenario.imperfections)
    if not isinstance(imperfections, Imperfections):
        raise TypeError(
            f"imperfections must be controllers.imperfections.Imperfections, got {type(imperfections).__name__}"
        )
    changes = {k: overrides[k] for k in IMPERFECTION_FIELDS if k in overrides and k != "imperfections"}
    if changes:
        imperfections = imperfections.replace(**changes)
    return ParameterSet.of(
        dynamics,
        gains,
        nominal,
        actuators,
        None if inertial is None else np.asarray(inertial, dtype=float),
        imperfections,
    )


def _motors(base: Actuators, fields: dict[str, str], overrides: dict[str, object], label: str) -> Actuators:
    """``base`` with the overridden fields (override name -> Actuators field); errors name the override."""
    changes = {}
    for key, field in fields.items():
        if key not in overrides:
            continue
        size = np.size(np.asarray(overrides[key], dtype=object))
        if size != base.n:
            raise ValueError(f"{key}={overrides[key]!r} ({label}) must have one value per joint, {base.n}")
        changes[field] = overrides[key]
    try:
        return base.replace(**changes) if changes else base
    except ValueError as exc:
        raise ValueError(f"{label} ({', '.join(k for k in fields if k in overrides)}): {exc}") from exc


@dataclass(frozen=True, eq=False)
class ParametricSimulator:
    """One law of a scenario compiled with run-time parameters; :meth:`run` takes a
    :class:`ParameterSet` (``parameters(**overrides)`` makes one) and compiles nothing."""

    scenario: Scenario
    law: str
    dynamics: robot_models.Dynamics
    parametric: ParametricLoop
    simulator: CompiledSimulator
    build_seconds: float
    key: str = ""  # the scenario fields the build depends on (law_simulator.build_key), when bound
    bound: ParameterSet | None = None  # the numbers a run takes by default (the scenario's when None)

    @classmethod
    def build(
        cls,
        scenario: Scenario,
        law: str,
        dynamics: robot_models.Dynamics | None = None,
        compiler: str | None = None,
        imperfections: bool | None = None,
        structure: bool = True,
    ) -> ParametricSimulator:
        """Derive (unless ``dynamics`` is given), build the parametric loop of ``law`` and compile
        it (or load it from the cache). The boundary-layer variant is chosen by
        ``scenario.gains.epsilon``; everything else in the scenario's gains is a run-time value.
        ``compiler``: the compiler path of a library shipped into the cache (``studies.sweep``).
        ``imperfections`` compiles the drive's clamps and the sensors in (their levels run-time
        values, ``controllers.imperfections``); None: when the scenario has any. ``structure`` folds
        in the inertial parameters the robot's structure keeps at zero
        (``controllers.parametric.structural_zeros``; a run that sets one is refused); False takes
        every one at run time."""
        start = time.perf_counter()
        if dynamics is None:
            robot = robot_models.load_robot(scenario.robot, **dict(scenario.robot_overrides))
            dynamics = robot_models.derive(robot)
        boundary_layer = scenario.gains.epsilon is not None
        if imperfections is None:
            imperfections = scenario.imperfections.active
        parametric = parametric_closed_loop(
            dynamics,
            law,
            scenario.build_reference(dynamics.n),
            boundary_layer,
            imperfections=imperfections,
            fixed_zeros=structural_zeros(dynamics) if structure else (),
        )
        loop = parametric.loop
        rates = parametric.rates if scenario.scheme == Scheme.EXPONENTIAL else None
        rows = None
        if imperfections:
            at = parametric.index
            rows = DriverRows(
                noise=at("noise"),
                noise_count=dynamics.n,
                seed=at("noise_seed"),
                every=at("noise_every"),
                delay=at("delay"),
            )
        problem = problem_of(
            loop, scenario.switching, cast(str, scenario.scheme), rates=rates, rows=rows
        )  # set by __post_init__
        suffix = "_imperfect" if imperfections else ""
        name = f"{dynamics.robot_name}_{loop.law.name}_{scenario.switching}_{scenario.scheme}_parametric{suffix}_sim"
        simulator = compile_simulator(problem, name=name, compiler=compiler)
        return cls(
            scenario=scenario,
            law=law,
            dynamics=dynamics,
            parametric=parametric,
            simulator=simulator,
            build_seconds=time.perf_counter() - start,
        )

    @property
    def loop(self) -> ClosedLoop:
        """The closed loop, x = [q, dq, I, xc] (``loop.split`` names the parts of a result's x)."""
        return self.parametric.loop

    def parameters(self, **overrides: object) -> ParameterSet:
        """The scenario's numbers with ``overrides`` (see :func:`parameter_set`)."""
        return parameter_set(self.scenario, self.dynamics, **overrides)

    def run(
        self,
        parameters: ParameterSet | None = None,
        *,
        horizon: float | None = None,
        progress: bool | None = False,
        scenario: Scenario | None = None,
        cancel: threading.Event | None = None,
    ) -> SimulationResult:
        """Simulate the scenario (its initial state, step, log, mode) with ``parameters`` (the
        bound set, else the scenario's own, when None) over ``horizon`` (the scenario's when None). ``scenario``: take
        the initial state, horizon, step, log and mode from this one instead (the same structure,
        e.g. the build's scenario at dt/2); ``cancel`` as in ``CompiledSimulator.run``."""
        s = self.scenario if scenario is None else scenario
        if parameters is None:
            parameters = self.bound if self.bound is not None else self.parameters()
        if not isinstance(parameters, ParameterSet):
            raise TypeError(
                f"parameters must be a controllers.parametric.ParameterSet, got {type(parameters).__name__}"
            )
        loop = self.loop
        if parameters.imperfections.delay and s.mode != Mode.SAMPLED:
            raise ValueError(
                "a computation delay of one sample needs the sampled mode (Scenario.mode='sampled', rled: --sampled TS)"
            )
        # the noise level is a run-time value: the adaptive grid follows this run's sensor
        step = cast(float, s.dt)  # set by Scenario.__post_init__
        dt = adaptive_grid(step, parameters.imperfections, s.mode) if s.scheme == Scheme.ADAPTIVE else step
        p = parameters.vector(self.parametric.layout, switches=law_spec(self.law).switches, dt=dt, mode=s.mode)
        p0 = self.parametric.initial.pack(parameters.values())
        self.parametric.check_structure(parameters, self.dynamics)  # after the sizes are checked
        x0 = loop.initial_state(np.asarray(s.q0), s.dq0, s.I0, parameters=p, initial_parameters=p0)
        decay = parameters.decay(loop.nx) if s.scheme != Scheme.RK4 else None
        return self.simulator.run(
            x0,
            horizon=s.horizon if horizon is None else horizon,
            dt=dt,
            log_dt=s.log_dt,
            mode=s.mode,
            sample_dt=s.sample_dt,
            bound=s.bound,
            progress=progress,
            decay=decay,
            cancel=cancel,
            rtol=s.run_rtol,
            parameters=p,
        )


def parametric_simulators(scenario: Scenario, dynamics: robot_models.Dynamics) -> dict[str, ParametricSimulator]:
    """Every law of ``scenario`` on its library with run-time parameters, bound to
    ``scenario.parameters`` (validated here: an error names the bad value). Nothing is compiled
    once a library of the same structure is in the cache, whatever the numbers."""
    out: dict[str, ParametricSimulator] = {}
    for name in scenario.laws:
        sim = ParametricSimulator.build(scenario, name, dynamics)
        out[name] = dataclasses.replace(
            sim, key=build_key(scenario, name), bound=sim.parameters(**dict(scenario.parameters))
        )
    return out
