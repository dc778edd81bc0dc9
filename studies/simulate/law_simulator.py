"""One law's compiled closed loop: the problem the C driver integrates, and the simulator serving runs of it."""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass
from typing import Protocol, cast

import casadi as ca
import numpy as np

from ... import robot_models
from ...codegen.schemes import SCHEMES, Scheme
from ...codegen.sim_problem import ClosedLoopProblem, DriverRows, rosenbrock_jacobian, stiff_rows
from ...codegen.simulator import CompiledSimulator, SimulationResult
from ...codegen.sliding import (
    SPLIT_STEPS,
    Switching,
    equivalent_switched,
    filippov_hold,
    filippov_size,
    implicit_switching_hold,
    switching_rates,
)
from ...controllers import ClosedLoop
from ...controllers.loop import current_rates
from ...controllers.reference import ReferenceKind
from ..scenario.model import Scenario

log = logging.getLogger(__name__)


def current_decay(loop: ClosedLoop) -> np.ndarray:
    """R/L of the true motors on the current rows of x = [q, dq, I, xc], 0 elsewhere."""
    return current_rates(loop.actuators, loop.nx)


STIFF_JACOBIAN_COST = 4.0
"""Largest cost of the currents' Jacobian rows, in evaluations of the right-hand side (CasADi's
instruction counts), that the adaptive scheme takes exactly into its W matrix: 2.7 on the
two-link benchmark (the boundary layer's coupling of I~ = I - I_d to every state then costs no
step), about 14 on panda, whose W is instead the boundary layer's diagonal rates
(``codegen.sliding.switching_rates``, about 2.2x more substeps on the two-link benchmark)."""


ROSENBROCK_JACOBIAN_COST = 8.0
"""Largest cost of the whole Jacobian with df/dt (``codegen.sim_problem.rosenbrock_jacobian``), in
right-hand sides, at which the adaptive scheme takes Rodas5P (order 5, the exact Jacobian at every
substep): 4.7 on the two-link benchmark. Above it, or on states larger than
:data:`ROSENBROCK_MAX_STATES`, it takes ROS34PW2, a W-method, whose order holds for any matrix in
place of the Jacobian (the currents' rows, or the boundary layer's rates)."""

ROSENBROCK_MAX_STATES = 32
"""Largest state for Rodas5P's whole Jacobian: its LU is taken at every substep (the two-link arm's
loop has 23 states, ur5's 267)."""


def current_jacobian_rows(loop: ClosedLoop, rows: range, stiff_jacobian: bool | None = None) -> ca.Function | None:
    """The adaptive scheme's ``stiff`` function, the currents' Jacobian rows: when they cost at most
    :data:`STIFF_JACOBIAN_COST` right-hand sides (``stiff_jacobian`` None) or when asked (True); None
    otherwise, and its W matrix then takes the diagonal rates."""
    if stiff_jacobian is False:
        return None
    stiff = stiff_rows(loop.rhs, rows, name=f"{loop.rhs.name()}_stiff")
    cost = stiff.expand().n_instructions() / max(loop.rhs.expand().n_instructions(), 1)
    if stiff_jacobian is None and cost > STIFF_JACOBIAN_COST:
        log.info(
            "%s: the currents' Jacobian rows cost %.1f right-hand sides; the adaptive scheme's W takes "
            "the boundary layer's diagonal rates instead",
            loop.rhs.name(),
            cost,
        )
        return None
    return stiff


def rosenbrock_method(loop: ClosedLoop, method: str | None = None) -> tuple[str, ca.Function | None]:
    """The adaptive scheme's method for a smooth loop and, for Rodas5P, its ``stiff`` function (the
    whole Jacobian and df/dt): ``method`` None picks Rodas5P where it is affordable
    (:data:`ROSENBROCK_JACOBIAN_COST`, :data:`ROSENBROCK_MAX_STATES`), else ROS34PW2 (no function
    here: the currents' rows, :func:`current_jacobian_rows`); "rodas5p" or "ros34pw2" forces one."""
    if method not in (None, "rodas5p", "ros34pw2"):
        raise ValueError(f"method={method!r} must be None (chosen by cost), 'rodas5p' or 'ros34pw2'")
    if method == "ros34pw2" or (method is None and loop.nx > ROSENBROCK_MAX_STATES):
        return "ros34pw2", None
    full = rosenbrock_jacobian(loop.rhs, name=f"{loop.rhs.name()}_jacobian")
    cost = full.expand().n_instructions() / max(loop.rhs.expand().n_instructions(), 1)
    if method is None and cost > ROSENBROCK_JACOBIAN_COST:
        log.info(
            "%s: the whole Jacobian costs %.1f right-hand sides; the adaptive scheme takes ROS34PW2",
            loop.rhs.name(),
            cost,
        )
        return "ros34pw2", None
    return "rodas5p", full


def problem_of(
    loop: ClosedLoop,
    switching: str = Switching.IMPLICIT,
    scheme: str = Scheme.EXPONENTIAL,
    rates: ca.Function | None = None,
    rows: DriverRows | None = None,
    stiff_jacobian: bool | None = None,
    method: str | None = None,
) -> ClosedLoopProblem:
    """The simulator's description of a closed loop.

    A law without sgn(I~) (``ControlLaw.discontinuous`` is False: a boundary layer, or no robust
    term at all) is smooth and is integrated as it stands. The sgn laws
    hold their switching vector over each step: ``switching="implicit"`` (default) takes the
    step-ahead sign of ``codegen.sliding`` (Filippov's solution, no numerical chattering),
    ``"held"`` the plain sgn(I~) at the step start (a discrete sliding mode that chatters).
    ``scheme="exponential"`` integrates the currents' R/L exactly (``codegen.schemes``) and,
    with ``"implicit"``, Filippov's solution in the stages: the equivalent control at every stage
    of a step on the surface, the step-ahead sign elsewhere, a step in which a joint reaches its
    surface split into ``SPLIT_STEPS`` substeps (``codegen.sliding.filippov_hold``, issue 21); ``"rk4"`` is classical RK4 with the sign
    predicted through the RK4 step; ``"adaptive"`` (smooth laws only) is the adaptive Rosenbrock
    scheme, which runs take with ``rtol``: Rodas5P with the whole Jacobian where it is affordable
    (``method``, :func:`rosenbrock_method`), else ROS34PW2 with the currents' Jacobian rows (or,
    where they would be large, the boundary layer's rates; ``stiff_jacobian``,
    :func:`current_jacobian_rows`). ``rates(x) -> lambda`` (a loop with run-time parameters,
    ``controllers.parametric``) gives the exponential scheme's R/L from the run-time parameters
    p, for the step-ahead sign and the boundary layer's rates; each run then passes its numbers
    as ``decay``. Every function of a loop with run-time parameters takes p last, and so does
    every function of the problem (``ClosedLoopProblem.parameters``).
    The step-ahead sign is chosen from ``loop.rhs_for_hold``, the loop without the drive's clamps
    (``controllers.imperfections``); ``rows`` are the entries of p the driver writes (the sensor
    noise) or reads (its seed and period, the delay).
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    decay = current_decay(loop) if scheme != Scheme.RK4 else None
    parameters = loop.n_parameters
    linear = stiff = None
    chosen = "ros34pw2"
    split, split_steps = -1, 1
    current_rows = range(2 * loop.n, 3 * loop.n)
    if scheme == Scheme.ADAPTIVE and loop.law.discontinuous:
        raise ValueError(
            f"scheme 'adaptive' needs a smooth law; {loop.law.name!r} switches with sgn(I~): "
            "give it a boundary layer (epsilon, rled: --epsilon) or use scheme 'exponential'"
        )
    if not loop.law.discontinuous:
        rhs, hold, outputs = loop.rhs, None, loop.outputs
        if scheme == Scheme.ADAPTIVE:
            chosen, stiff = rosenbrock_method(loop, "ros34pw2" if stiff_jacobian is not None else method)
            if stiff is None:
                stiff = current_jacobian_rows(loop, current_rows, stiff_jacobian)
        if decay is not None and loop.law.gains.epsilon is not None and stiff is None:
            linear = switching_rates(
                loop.rhs_switched,
                loop.switching,
                loop.surface,
                decay if rates is None else rates,
                list(current_rows),
                name=f"{loop.rhs.name()}_rates",
                parameters=parameters,
            )
    elif switching == Switching.IMPLICIT and decay is None:  # RK4: the sign predicted through its step
        rhs, outputs = loop.rhs_switched, loop.outputs_switched
        hold = implicit_switching_hold(
            loop.rhs_for_hold, loop.surface, name=f"{loop.rhs.name()}_implicit_hold", parameters=parameters
        )
    elif switching == Switching.IMPLICIT and decay is not None:  # exponential: Filippov's sliding motion in the stages
        rates_or_decay = decay if rates is None else rates
        hold = filippov_hold(
            loop.rhs_for_hold,
            loop.surface,
            rates_or_decay,
            name=f"{loop.rhs.name()}_implicit_hold",
            parameters=parameters,
        )
        rhs, outputs = (
            equivalent_switched(
                f, loop.rhs_for_hold, loop.surface, rates_or_decay, list(current_rows), parameters=parameters
            )
            for f in (loop.rhs_switched, loop.outputs_switched)
        )
        split, split_steps = filippov_size(loop.n) - 1, SPLIT_STEPS
    elif switching == Switching.HELD:
        rhs, hold, outputs = loop.rhs_switched, loop.switching, loop.outputs_switched
    else:
        raise ValueError(f"switching must be 'implicit' or 'held', got {switching!r}")
    return ClosedLoopProblem(
        rhs=rhs,
        hold=hold,
        plant=loop.plant,
        controller=loop.controller,
        outputs=outputs,
        decay=decay,
        linear=linear,
        rows=rows or DriverRows(),
        stiff=stiff,
        stiff_row=0 if chosen == "rodas5p" else current_rows.start,
        method=chosen,
        parameters=parameters,
        split=split,
        split_steps=split_steps,
    )


class ScenarioSimulator(Protocol):
    """What runs one law of a scenario (``studies.simulate.run``): the library with run-time
    parameters (``parametric_simulator.ParametricSimulator``, every host run) or the
    constant-folded oracle (:class:`LawSimulator`)."""

    @property
    def law(self) -> str:
        """The law's registered name."""

    @property
    def loop(self) -> ClosedLoop:
        """The closed loop (``loop.split`` names the parts of a result's x)."""

    @property
    def simulator(self) -> CompiledSimulator:
        """The compiled library."""

    @property
    def build_seconds(self) -> float:
        """Law, closed loop and C build (cached or not)."""

    @property
    def dynamics(self) -> robot_models.Dynamics:
        """The derived dynamics the law was built on."""

    @property
    def key(self) -> str:
        """What the build depends on (:func:`build_key`)."""

    def run(
        self,
        *,
        scenario: Scenario | None = None,
        progress: bool | None = None,
        cancel: threading.Event | None = None,
    ) -> SimulationResult:
        """The law over ``scenario`` (its initial state, horizon, step, log, mode)."""


@dataclass(frozen=True, eq=False)
class LawSimulator:
    """One law of a scenario, built and compiled once with every number folded into its C (the
    firmware's form, the oracle of the run-time-parameter libraries): serves runs at any step,
    horizon or log step."""

    law: str
    loop: ClosedLoop
    simulator: CompiledSimulator
    build_seconds: float  # law + closed loop + C build (cached or not)
    dynamics: robot_models.Dynamics
    key: str  # what the build depends on, see build_key

    def run(
        self, scenario: Scenario | None = None, progress: bool | None = None, cancel: threading.Event | None = None
    ) -> SimulationResult:
        """This law over ``scenario`` (its initial state, horizon, step, log, mode)."""
        if scenario is None:
            raise TypeError("LawSimulator.run needs the scenario to run (its initial state, horizon, step)")
        x0 = self.loop.initial_state(np.asarray(scenario.q0), scenario.dq0, scenario.I0)
        return self.simulator.run(
            x0,
            horizon=scenario.horizon,
            dt=cast(float, scenario.dt),  # set by Scenario.__post_init__
            log_dt=scenario.log_dt,
            mode=scenario.mode,
            sample_dt=scenario.sample_dt,
            bound=scenario.bound,
            progress=progress,
            cancel=cancel,
            rtol=scenario.run_rtol,
        )


def build_key(scenario: Scenario, law: str) -> str:
    """The scenario fields a law's compiled closed loop depends on (not dt, horizon, logging, mode)."""
    reference = (scenario.reference, tuple(scenario.q0) if scenario.reference == ReferenceKind.SINUSOID else None)
    parameters = {k: np.asarray(v, dtype=float).tolist() for k, v in scenario.parameters.items()}
    return json.dumps(
        [
            law,
            scenario.gains.as_dict(),
            reference,
            scenario.switching,
            scenario.scheme,
            parameters,
            scenario.imperfections.as_dict(),
        ],
        default=repr,
    )
