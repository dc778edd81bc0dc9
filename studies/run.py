"""Run a scenario: derive, build each law, compile its closed loop, simulate in C."""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from concurrent.futures import Executor, Future
from dataclasses import dataclass

import casadi as ca
import numpy as np

import robot_models
from codegen.sim_problem import ClosedLoopProblem, DriverRows, stiff_rows
from codegen.schemes import SCHEMES
from codegen.sliding import exponential_switching_hold, implicit_switching_hold, switching_rates
from codegen.simulator import CompiledSimulator, SimulationDiverged, SimulationResult, compile_simulator
from controllers import ClosedLoop, build_law, closed_loop
from controllers.closed_loop import current_rates

from .scenario import Scenario

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class LawRun:
    """One law's closed-loop simulation in a scenario."""

    law: str
    loop: ClosedLoop
    result: SimulationResult
    build_seconds: float  # law + closed loop + C build (cached or not)


@dataclass(frozen=True, eq=False)
class ScenarioRun:
    """All laws of a scenario, with the derived dynamics they share."""

    scenario: Scenario
    dynamics: robot_models.Dynamics
    runs: dict[str, LawRun]
    wall_s: float


class ScenarioDiverged(SimulationDiverged):
    """A law of a scenario diverged: names it, and carries the laws that completed and the partial run.

    Besides the :class:`codegen.SimulationDiverged` attributes (``t``, ``step``, ``result``, ...):
    ``law``, ``completed`` (a :class:`ScenarioRun` of the laws that finished before, possibly
    none) and ``partial`` (the diverged law's :class:`LawRun` with the rows logged before).
    Pickling keeps the message and the SimulationDiverged attributes only.
    """

    def __init__(self, law: str, cause: SimulationDiverged, completed: "ScenarioRun", partial: LawRun) -> None:
        super().__init__(f"law {law!r} diverged: {cause}", t=cause.t, step=cause.step, state=cause.state,
                         components=cause.components, bound=cause.bound, result=cause.result)  # fmt: skip
        self.law = law
        self.completed = completed
        self.partial = partial


def current_decay(loop: ClosedLoop) -> np.ndarray:
    """R/L of the true motors on the current rows of x = [q, dq, I, xc], 0 elsewhere."""
    return current_rates(loop.actuators, loop.nx)


STIFF_JACOBIAN_COST = 4.0
"""Largest cost of the currents' Jacobian rows, in evaluations of the right-hand side (CasADi's
instruction counts), that the adaptive scheme takes exactly into its W matrix: 2.7 on the
two-link benchmark (the boundary layer's coupling of I~ = I - I_d to every state then costs no
step), about 14 on panda, whose W is instead the boundary layer's diagonal rates
(``codegen.sliding.switching_rates``, about 2.2x more substeps on the two-link benchmark)."""


def current_jacobian_rows(loop: ClosedLoop, rows: range, stiff_jacobian: bool | None = None) -> ca.Function | None:
    """The adaptive scheme's ``stiff`` function, the currents' Jacobian rows: when they cost at most
    :data:`STIFF_JACOBIAN_COST` right-hand sides (``stiff_jacobian`` None) or when asked (True); None
    otherwise, and its W matrix then takes the diagonal rates."""
    if stiff_jacobian is False:
        return None
    stiff = stiff_rows(loop.rhs, rows, name=f"{loop.rhs.name()}_stiff")
    cost = stiff.expand().n_instructions() / max(loop.rhs.expand().n_instructions(), 1)
    if stiff_jacobian is None and cost > STIFF_JACOBIAN_COST:
        log.info("%s: the currents' Jacobian rows cost %.1f right-hand sides; the adaptive scheme's W takes "
                 "the boundary layer's diagonal rates instead", loop.rhs.name(), cost)
        return None
    return stiff


def problem_of(
    loop: ClosedLoop, switching: str = "implicit", scheme: str = "exponential",
    rates: ca.Function | None = None, rows: DriverRows | None = None, stiff_jacobian: bool | None = None,
) -> ClosedLoopProblem:
    """The simulator's description of a closed loop.

    A law without sgn(I~) (``ControlLaw.discontinuous`` is False: a boundary layer, or no robust
    term at all) is smooth and is integrated as it stands. The sgn laws
    hold their switching vector over each step: ``switching="implicit"`` (default) takes the
    step-ahead sign of ``codegen.sliding`` (Filippov's solution, no numerical chattering),
    ``"held"`` the plain sgn(I~) at the step start (a discrete sliding mode that chatters).
    ``scheme="exponential"`` integrates the currents' R/L exactly (``codegen.schemes``) and
    takes the step-ahead sign through that step; ``"rk4"`` is classical RK4 with the sign
    predicted through the RK4 step; ``"adaptive"`` (smooth laws only) adds the currents'
    Jacobian rows (or, where they would be large, the boundary layer's rates; ``stiff_jacobian``,
    :func:`current_jacobian_rows`) for the adaptive Rosenbrock-W scheme, which runs take with ``rtol``. ``rates(x) -> lambda`` (a loop with run-time parameters,
    ``controllers.parametric``) gives the exponential scheme's R/L from the state, for the
    step-ahead sign and the boundary layer's rates; each run then passes its numbers as ``decay``.
    The step-ahead sign is chosen from ``loop.rhs_for_hold``, the loop without the drive's clamps
    (``controllers.imperfections``); ``rows`` are the state rows of the sensor noise and the delay.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    decay = current_decay(loop) if scheme != "rk4" else None
    lam = decay if rates is None else rates
    linear = stiff = None
    current_rows = range(2 * loop.n, 3 * loop.n)
    if scheme == "adaptive" and loop.law.discontinuous:
        raise ValueError(f"scheme 'adaptive' needs a smooth law; {loop.law.name!r} switches with sgn(I~): "
                         "give it a boundary layer (epsilon, rled: --epsilon) or use scheme 'exponential'")
    if not loop.law.discontinuous:
        rhs, hold, outputs = loop.rhs, None, loop.outputs
        if scheme == "adaptive":
            stiff = current_jacobian_rows(loop, current_rows, stiff_jacobian)
        if decay is not None and loop.law.gains.epsilon is not None and stiff is None:
            linear = switching_rates(loop.rhs_switched, loop.switching, loop.surface, lam, list(current_rows),
                                     name=f"{loop.rhs.name()}_rates")
    elif switching == "implicit":
        rhs = loop.rhs_switched
        name = f"{loop.rhs.name()}_implicit_hold"
        if decay is None:
            hold = implicit_switching_hold(loop.rhs_for_hold, loop.surface, name=name)
        else:
            hold = exponential_switching_hold(loop.rhs_for_hold, loop.surface, lam, name=name)
        outputs = loop.outputs_switched
    elif switching == "held":
        rhs, hold, outputs = loop.rhs_switched, loop.switching, loop.outputs_switched
    else:
        raise ValueError(f"switching must be 'implicit' or 'held', got {switching!r}")
    return ClosedLoopProblem(rhs=rhs, hold=hold, plant=loop.plant, controller=loop.controller,
                             outputs=outputs, decay=decay, linear=linear, rows=rows or DriverRows(),
                             stiff=stiff, stiff_row=current_rows.start)


@dataclass(frozen=True, eq=False)
class LawSimulator:
    """One law of a scenario, built and compiled once: serves runs at any step, horizon or log step."""

    law: str
    loop: ClosedLoop
    simulator: CompiledSimulator
    build_seconds: float  # law + closed loop + C build (cached or not)
    dynamics: robot_models.Dynamics
    key: str  # what the build depends on, see _build_key

    def run(self, scenario: Scenario, progress: bool | None = None,
            cancel: threading.Event | None = None) -> SimulationResult:
        """This law over ``scenario`` (its initial state, horizon, step, log, mode)."""
        x0 = self.loop.initial_state(np.asarray(scenario.q0), scenario.dq0, scenario.I0)
        return self.simulator.run(
            x0, horizon=scenario.horizon, dt=scenario.dt, log_dt=scenario.log_dt, mode=scenario.mode,
            sample_dt=scenario.sample_dt, bound=scenario.bound, progress=progress, cancel=cancel,
            rtol=scenario.run_rtol,
        )


def _build_key(scenario: Scenario, law: str) -> str:
    """The scenario fields a law's compiled closed loop depends on (not dt, horizon, logging, mode)."""
    reference = (scenario.reference, tuple(scenario.q0) if scenario.reference == "sinusoid" else None)
    parameters = {k: np.asarray(v, dtype=float).tolist() for k, v in scenario.parameters.items()}
    return json.dumps([law, scenario.gains.as_dict(), reference, scenario.switching, scenario.scheme, parameters,
                       scenario.imperfections.as_dict()], default=repr)


def build_simulators(scenario: Scenario, dynamics: robot_models.Dynamics) -> dict[str, LawSimulator]:
    """Build and compile (or load from the cache) the closed loop of every law of ``scenario``, once:
    runs of the same scenario at another ``dt``, horizon or log step reuse them (:func:`run_scenario`).
    With ``scenario.parameters`` or drive and sensor imperfections each law is its parametric
    library (:mod:`studies.parametric`)."""
    if scenario.parameters or scenario.imperfections.active:
        from .parametric import parametric_simulators

        return parametric_simulators(scenario, dynamics)
    gains = scenario.gains
    reference = scenario.build_reference(dynamics.n)
    out: dict[str, LawSimulator] = {}
    for name in scenario.laws:
        t_build = time.perf_counter()
        law = build_law(name, dynamics, gains)
        loop = closed_loop(dynamics, law, reference)
        simulator = compile_simulator(
            problem_of(loop, scenario.switching, scenario.scheme),
            name=f"{dynamics.robot_name}_{law.name}_{scenario.switching}_{scenario.scheme}_sim",
        )
        out[name] = LawSimulator(law=name, loop=loop, simulator=simulator, build_seconds=time.perf_counter() - t_build,
                                 dynamics=dynamics, key=_build_key(scenario, name))  # fmt: skip
    return out


def _simulate(built: LawSimulator, scenario: Scenario, progress: bool | None,
              cancel: threading.Event | None = None) -> SimulationResult:
    """One law of ``scenario`` on its compiled closed loop."""
    log.info("simulating %s on %s for %.3g s at dt=%.3g", built.loop.law.name, built.dynamics.robot_name,
             scenario.horizon, scenario.dt)  # fmt: skip
    return built.run(scenario, progress, cancel)


class PendingScenario:
    """The laws of a scenario submitted to a thread pool (or run on :meth:`result` without one).

    The compiled loop releases the GIL, so laws run side by side on the cores while the
    submitting thread goes on (figures of an earlier run, say). :meth:`result` gives the
    :class:`ScenarioRun`, or raises :class:`ScenarioDiverged` for the first law (in the
    scenario's order) that diverged, with the laws before it as completed, as a run in sequence
    would.
    """

    def __init__(self, scenario: Scenario, simulators: dict[str, LawSimulator] | None, progress: bool | None = None,
                 pool: Executor | None = None, cancel: threading.Event | None = None) -> None:  # fmt: skip
        """``simulators`` None: none yet, :meth:`add` submits each law as it is built."""
        self.scenario = scenario
        self.simulators: dict[str, LawSimulator] = {}
        self._progress, self._cancel, self._pool, self._start = progress, cancel, pool, time.perf_counter()
        self._futures: dict[str, Future] = {}
        if simulators is not None:
            for name, built in _checked(scenario, simulators).items():
                if name in scenario.laws:
                    self.add(built)

    @property
    def dynamics(self) -> robot_models.Dynamics:
        return next(iter(self.simulators.values())).dynamics

    def add(self, built: LawSimulator) -> None:
        """The compiled closed loop of one of the scenario's laws; submitted at once with a pool."""
        _checked(self.scenario.only(built.law), {built.law: built})
        self.simulators[built.law] = built
        if self._pool is not None:
            self._futures[built.law] = self._pool.submit(_simulate, built, self.scenario, self._progress, self._cancel)

    def result(self) -> ScenarioRun:
        """Wait for every law; :class:`ScenarioDiverged` as described above."""
        runs: dict[str, LawRun] = {}
        missing = [name for name in self.scenario.laws if name not in self.simulators]
        if missing:
            raise ValueError(f"no compiled closed loop was added for the laws {missing}")
        for name in self.scenario.laws:
            built = self.simulators[name]
            try:
                if self._pool is None:
                    result = _simulate(built, self.scenario, self._progress, self._cancel)
                else:
                    result = self._futures[name].result()
            except SimulationDiverged as exc:
                completed = ScenarioRun(scenario=self.scenario, dynamics=self.dynamics, runs=runs,
                                        wall_s=time.perf_counter() - self._start)
                partial = LawRun(law=name, loop=built.loop, result=exc.result, build_seconds=built.build_seconds)
                raise ScenarioDiverged(name, exc, completed, partial) from exc
            runs[name] = LawRun(law=name, loop=built.loop, result=result, build_seconds=built.build_seconds)
        return ScenarioRun(scenario=self.scenario, dynamics=self.dynamics, runs=runs,
                           wall_s=time.perf_counter() - self._start)


def _checked(scenario: Scenario, simulators: dict[str, LawSimulator]) -> dict[str, LawSimulator]:
    """``simulators`` if they hold every law of ``scenario`` as its fields build it; ValueError otherwise."""
    n = next(iter(simulators.values())).dynamics.n if simulators else len(scenario.q0)
    if len(scenario.q0) != n:
        raise ValueError(f"Scenario.q0 has {len(scenario.q0)} values, the robot has {n} joints")
    for name in scenario.laws:
        built = simulators.get(name)
        if built is None:
            raise ValueError(f"no compiled closed loop for law {name!r}; build_simulators() has {sorted(simulators)}")
        if built.key != _build_key(scenario, name):
            raise ValueError(f"the compiled closed loop of law {name!r} was built for other gains, reference, "
                             "switching or scheme than this scenario's; build_simulators(scenario, dynamics) again")
    return simulators


def run_scenario(
    scenario: Scenario,
    dynamics: robot_models.Dynamics | None = None,
    progress: bool | None = None,
    simulators: dict[str, LawSimulator] | None = None,
) -> ScenarioRun:
    """Simulate every law of ``scenario``, one after the other; raises :class:`ScenarioDiverged` (a
    ``RuntimeError``, naming the law, with the completed laws and the partial log) on divergence.

    ``simulators`` (:func:`build_simulators` of an equivalent scenario: same laws, gains,
    reference, switching and scheme) are reused instead of building the laws again."""
    start = time.perf_counter()
    if simulators is None:
        if dynamics is None:
            robot = robot_models.load_robot(scenario.robot, **dict(scenario.robot_overrides))
            dynamics = robot_models.derive(robot)
        if len(scenario.q0) != dynamics.n:
            raise ValueError(f"Scenario.q0 has {len(scenario.q0)} values, robot {dynamics.robot_name} has "
                             f"{dynamics.n} joints")  # fmt: skip
        simulators = build_simulators(scenario, dynamics)
    run = PendingScenario(scenario, simulators, progress).result()
    return dataclasses.replace(run, wall_s=time.perf_counter() - start)
