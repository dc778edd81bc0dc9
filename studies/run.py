"""Run a scenario: derive, build each law, compile its closed loop, simulate in C."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

import robot_models
from codegen.sim_problem import ClosedLoopProblem, DriverRows
from codegen.schemes import SCHEMES
from codegen.sliding import exponential_switching_hold, implicit_switching_hold, switching_rates
from codegen.simulator import SimulationDiverged, SimulationResult, compile_simulator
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


def problem_of(
    loop: ClosedLoop, switching: str = "implicit", scheme: str = "exponential",
    rates: ca.Function | None = None, rows: DriverRows | None = None,
) -> ClosedLoopProblem:
    """The simulator's description of a closed loop.

    A law without sgn(I~) (``ControlLaw.discontinuous`` is False: a boundary layer, or no robust
    term at all) is smooth and is integrated as it stands. The sgn laws
    hold their switching vector over each step: ``switching="implicit"`` (default) takes the
    step-ahead sign of ``codegen.sliding`` (Filippov's solution, no numerical chattering),
    ``"held"`` the plain sgn(I~) at the step start (a discrete sliding mode that chatters).
    ``scheme="exponential"`` integrates the currents' R/L exactly (``codegen.schemes``) and
    takes the step-ahead sign through that step; ``"rk4"`` is classical RK4 with the sign
    predicted through the RK4 step. ``rates(x) -> lambda`` (a loop with run-time parameters,
    ``controllers.parametric``) gives the exponential scheme's R/L from the state, for the
    step-ahead sign and the boundary layer's rates; each run then passes its numbers as ``decay``.
    The step-ahead sign is chosen from ``loop.rhs_for_hold``, the loop without the drive's clamps
    (``controllers.imperfections``); ``rows`` are the state rows of the sensor noise and the delay.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    decay = current_decay(loop) if scheme == "exponential" else None
    lam = decay if rates is None else rates
    linear = None
    if not loop.law.discontinuous:
        rhs, hold, outputs = loop.rhs, None, loop.outputs
        if decay is not None and loop.law.gains.epsilon is not None:
            current_rows = range(2 * loop.n, 3 * loop.n)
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
                             outputs=outputs, decay=decay, linear=linear, rows=rows or DriverRows())


def run_scenario(
    scenario: Scenario,
    dynamics: robot_models.Dynamics | None = None,
    progress: bool | None = None,
) -> ScenarioRun:
    """Simulate every law of ``scenario``; raises :class:`ScenarioDiverged` (a ``RuntimeError``, naming
    the law, with the completed laws and the partial log) on divergence."""
    start = time.perf_counter()
    if dynamics is None:
        robot = robot_models.load_robot(scenario.robot, **dict(scenario.robot_overrides))
        dynamics = robot_models.derive(robot)
    n = dynamics.n
    if len(scenario.q0) != n:
        raise ValueError(f"Scenario.q0 has {len(scenario.q0)} values, robot {dynamics.robot_name} has {n} joints")
    gains = scenario.gains
    reference = scenario.build_reference(n)
    runs: dict[str, LawRun] = {}
    for name in scenario.laws:
        t_build = time.perf_counter()
        if scenario.imperfections.active:  # drive and sensor imperfections: the parametric loop has them
            from .parametric import ParametricSimulator

            parametric = ParametricSimulator.build(scenario, name, dynamics, imperfections=True)
            loop, build_seconds = parametric.loop, time.perf_counter() - t_build

            def simulate() -> SimulationResult:
                return parametric.run(progress=progress)
        else:
            law = build_law(name, dynamics, gains)
            loop = closed_loop(dynamics, law, reference)
            simulator = compile_simulator(
                problem_of(loop, scenario.switching, scenario.scheme),
                name=f"{dynamics.robot_name}_{law.name}_{scenario.switching}_{scenario.scheme}_sim",
            )
            build_seconds = time.perf_counter() - t_build
            x0 = loop.initial_state(np.asarray(scenario.q0), scenario.dq0, scenario.I0)

            def simulate() -> SimulationResult:
                return simulator.run(x0, horizon=scenario.horizon, dt=scenario.dt, log_dt=scenario.log_dt,
                                     mode=scenario.mode, sample_dt=scenario.sample_dt, bound=scenario.bound,
                                     progress=progress)
        log.info("simulating %s on %s for %.3g s at dt=%.3g", name, dynamics.robot_name, scenario.horizon, scenario.dt)
        try:
            result = simulate()
        except SimulationDiverged as exc:
            completed = ScenarioRun(scenario=scenario, dynamics=dynamics, runs=runs, wall_s=time.perf_counter() - start)
            partial = LawRun(law=name, loop=loop, result=exc.result, build_seconds=build_seconds)
            raise ScenarioDiverged(name, exc, completed, partial) from exc
        runs[name] = LawRun(law=name, loop=loop, result=result, build_seconds=build_seconds)
    return ScenarioRun(scenario=scenario, dynamics=dynamics, runs=runs, wall_s=time.perf_counter() - start)
