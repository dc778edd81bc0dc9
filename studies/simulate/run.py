"""Run a scenario: derive, build each law, compile its closed loop, simulate in C."""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from typing import cast

from ... import robot_models
from ...codegen.simulator import SimulationDiverged, SimulationResult, compile_simulator
from ...controllers import ClosedLoop, build_law, closed_loop
from ..scenario.model import Scenario
from .law_simulator import LawSimulator, ScenarioSimulator, build_key, problem_of
from .parametric_simulator import parametric_simulators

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

    def __init__(self, law: str, cause: SimulationDiverged, completed: ScenarioRun, partial: LawRun) -> None:
        super().__init__(
            f"law {law!r} diverged: {cause}",
            t=cause.t,
            step=cause.step,
            state=cause.state,
            components=cause.components,
            bound=cause.bound,
            result=cause.result,
        )
        self.law = law
        self.completed = completed
        self.partial = partial


def build_simulators(scenario: Scenario, dynamics: robot_models.Dynamics) -> dict[str, ScenarioSimulator]:
    """Build and compile (or load from the cache) the closed loop of every law of ``scenario``, once:
    runs of the same scenario at another ``dt``, horizon or log step reuse them (:func:`run_scenario`).
    Each law is its library with run-time parameters (:mod:`studies.simulate.parametric_simulator`):
    the scenario's numbers are inputs of the compiled driver, so other gains, motors or loads
    compile nothing."""
    return dict(parametric_simulators(scenario, dynamics))


def folded_simulators(scenario: Scenario, dynamics: robot_models.Dynamics) -> dict[str, ScenarioSimulator]:
    """The constant-folded closed loop of every law of ``scenario`` (every number folded into
    the C): the firmware's form, kept as the oracle the run-time-parameter libraries are tested
    against. Needs a scenario without run-time parameters or imperfections."""
    if scenario.parameters or scenario.imperfections.active:
        raise ValueError(
            "the constant-folded loop has no run-time parameters or imperfections; "
            "use build_simulators for a scenario with parameters or imperfections"
        )
    gains = scenario.gains
    reference = scenario.build_reference(dynamics.n)
    out: dict[str, ScenarioSimulator] = {}
    for name in scenario.laws:
        t_build = time.perf_counter()
        law = build_law(name, dynamics, gains)
        loop = closed_loop(dynamics, law, reference)
        simulator = compile_simulator(
            problem_of(loop, scenario.switching, cast(str, scenario.scheme)),  # set by Scenario.__post_init__
            name=f"{dynamics.robot_name}_{law.name}_{scenario.switching}_{scenario.scheme}_sim",
        )
        out[name] = LawSimulator(
            law=name,
            loop=loop,
            simulator=simulator,
            build_seconds=time.perf_counter() - t_build,
            dynamics=dynamics,
            key=build_key(scenario, name),
        )
    return out


def _simulate(
    built: ScenarioSimulator, scenario: Scenario, progress: bool | None, cancel: threading.Event | None = None
) -> SimulationResult:
    """One law of ``scenario`` on its compiled closed loop."""
    log.info(
        "simulating %s on %s for %.3g s at dt=%.3g",
        built.loop.law.name,
        built.dynamics.robot_name,
        scenario.horizon,
        scenario.dt,
    )
    return built.run(scenario=scenario, progress=progress, cancel=cancel)


class PendingScenario:
    """The laws of a scenario submitted to a thread pool (or run on :meth:`result` without one).

    The compiled loop releases the GIL, so laws run side by side on the cores while the
    submitting thread goes on (figures of an earlier run, say). :meth:`result` gives the
    :class:`ScenarioRun`, or raises :class:`ScenarioDiverged` for the first law (in the
    scenario's order) that diverged, with the laws before it as completed, as a run in sequence
    would.
    """

    def __init__(
        self,
        scenario: Scenario,
        simulators: dict[str, ScenarioSimulator] | None,
        progress: bool | None = None,
        pool: Executor | None = None,
        cancel: threading.Event | None = None,
    ) -> None:
        """``simulators`` None: none yet, :meth:`add` submits each law as it is built."""
        self.scenario = scenario
        self.simulators: dict[str, ScenarioSimulator] = {}
        self._progress, self._cancel, self._pool, self._start = progress, cancel, pool, time.perf_counter()
        self._futures: dict[str, Future] = {}
        if simulators is not None:
            for name, built in _checked(scenario, simulators).items():
                if name in scenario.laws:
                    self.add(built)

    @property
    def dynamics(self) -> robot_models.Dynamics:
        """The dynamics the scenario's simulators were built on (one robot for all its laws)."""
        return next(iter(self.simulators.values())).dynamics

    def add(self, built: ScenarioSimulator) -> None:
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
                completed = ScenarioRun(
                    scenario=self.scenario, dynamics=self.dynamics, runs=runs, wall_s=time.perf_counter() - self._start
                )
                partial = LawRun(law=name, loop=built.loop, result=exc.result, build_seconds=built.build_seconds)
                raise ScenarioDiverged(name, exc, completed, partial) from exc
            runs[name] = LawRun(law=name, loop=built.loop, result=result, build_seconds=built.build_seconds)
        return ScenarioRun(
            scenario=self.scenario, dynamics=self.dynamics, runs=runs, wall_s=time.perf_counter() - self._start
        )


def _checked(scenario: Scenario, simulators: dict[str, ScenarioSimulator]) -> dict[str, ScenarioSimulator]:
    """``simulators`` if they hold every law of ``scenario`` as its fields build it; ValueError otherwise."""
    n = next(iter(simulators.values())).dynamics.n if simulators else len(scenario.q0)
    if len(scenario.q0) != n:
        raise ValueError(f"Scenario.q0 has {len(scenario.q0)} values, the robot has {n} joints")
    for name in scenario.laws:
        built = simulators.get(name)
        if built is None:
            raise ValueError(f"no compiled closed loop for law {name!r}; build_simulators() has {sorted(simulators)}")
        if built.key != build_key(scenario, name):
            raise ValueError(
                f"the compiled closed loop of law {name!r} was built for other gains, reference, "
                "switching or scheme than this scenario's; build_simulators(scenario, dynamics) again"
            )
    return simulators


def run_scenario(
    scenario: Scenario,
    dynamics: robot_models.Dynamics | None = None,
    progress: bool | None = None,
    simulators: dict[str, ScenarioSimulator] | None = None,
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
            raise ValueError(
                f"Scenario.q0 has {len(scenario.q0)} values, robot {dynamics.robot_name} has {dynamics.n} joints"
            )
        simulators = build_simulators(scenario, dynamics)
    run = PendingScenario(scenario, simulators, progress).result()
    return dataclasses.replace(run, wall_s=time.perf_counter() - start)
