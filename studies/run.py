"""Run a scenario: derive, build each law, compile its closed loop, simulate in C."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

import robot_models
from codegen.sim_problem import ClosedLoopProblem
from codegen.simulator import SimulationResult, compile_simulator
from controllers import ClosedLoop, build_law, closed_loop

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


def problem_of(loop: ClosedLoop) -> ClosedLoopProblem:
    """The simulator's description of a closed loop.

    The sgn laws hold their switching vector over each integration step; a boundary-layer law
    is smooth and is integrated as it stands.
    """
    smooth = loop.law.gains.epsilon is not None or loop.law.name.startswith("torque_level")
    return ClosedLoopProblem(
        rhs=loop.rhs if smooth else loop.rhs_switched,
        hold=None if smooth else loop.switching,
        plant=loop.plant,
        controller=loop.controller,
        outputs=loop.outputs,
    )


def run_scenario(
    scenario: Scenario,
    dynamics: robot_models.Dynamics | None = None,
    progress: bool | None = None,
) -> ScenarioRun:
    """Simulate every law of ``scenario``; raises ``codegen.SimulationDiverged`` on divergence."""
    start = time.perf_counter()
    if dynamics is None:
        robot = robot_models.load_robot(scenario.robot, **dict(scenario.robot_overrides))
        dynamics = robot_models.derive(robot)
    n = dynamics.n
    if len(scenario.q0) != n:
        raise ValueError(f"Scenario.q0 has {len(scenario.q0)} values, robot {dynamics.robot_name} has {n} joints")
    gains = scenario.gains_for(n)
    reference = scenario.build_reference(n)
    runs: dict[str, LawRun] = {}
    for name in scenario.laws:
        t_build = time.perf_counter()
        law = build_law(name, dynamics, gains)
        loop = closed_loop(dynamics, law, reference)
        simulator = compile_simulator(problem_of(loop), name=f"{dynamics.robot_name}_{law.name}_sim")
        build_seconds = time.perf_counter() - t_build
        x0 = loop.initial_state(np.asarray(scenario.q0), scenario.dq0, scenario.I0)
        log.info("simulating %s on %s for %.3g s at dt=%.3g", law.name, dynamics.robot_name, scenario.horizon, scenario.dt)
        result = simulator.run(
            x0,
            horizon=scenario.horizon,
            dt=scenario.dt,
            log_dt=scenario.log_dt,
            mode=scenario.mode,
            sample_dt=scenario.sample_dt,
            bound=scenario.bound,
            progress=progress,
        )
        runs[name] = LawRun(law=name, loop=loop, result=result, build_seconds=build_seconds)
    return ScenarioRun(scenario=scenario, dynamics=dynamics, runs=runs, wall_s=time.perf_counter() - start)
