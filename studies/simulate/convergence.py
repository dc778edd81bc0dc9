"""Observed convergence order of the simulation scheme on a scenario, by repeated step halving."""

from __future__ import annotations

import threading
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from ... import robot_models
from ..scenario.model import Scenario
from .law_simulator import ScenarioSimulator
from .run import PendingScenario, build_simulators

CONVERGENCE_HORIZON = 0.5
"""Simulated time of the order study [s]: it covers the reaching phase of the current loop."""


@dataclass(frozen=True)
class ConvergenceStudy:
    """Final-state differences between successive step sizes, and the orders they imply."""

    law: str
    horizon: float
    steps: tuple[float, ...]  # dt, dt/2, ...
    differences: tuple[float, ...]  # max |x_k - x_{k+1}| over q and dq at the horizon
    orders: tuple[float, ...]  # log2 of successive difference ratios

    def as_dict(self) -> dict[str, object]:
        """Plain values for metrics.json."""
        return {
            "law": self.law,
            "horizon": self.horizon,
            "steps": list(self.steps),
            "differences": list(self.differences),
            "orders": list(self.orders),
        }


class PendingConvergence:
    """The runs of an order study submitted to a pool (or run on :meth:`result` without one)."""

    def __init__(
        self,
        scenario: Scenario,
        dynamics: robot_models.Dynamics,
        law: str = "full",
        halvings: int = 3,
        simulators: dict[str, ScenarioSimulator] | None = None,
        pool: Executor | None = None,
        cancel: threading.Event | None = None,
    ) -> None:
        if halvings < 2:
            raise ValueError(f"halvings must be at least 2 to estimate an order, got {halvings!r}")
        self.law, self.n = law, dynamics.n
        self.horizon = min(CONVERGENCE_HORIZON, scenario.horizon)
        self.steps = tuple(scenario.dt / 2**k for k in range(halvings + 1))
        base = scenario.only(law)
        if simulators is None or law not in simulators:
            simulators = build_simulators(base, dynamics)
        self._runs = [
            PendingScenario(
                base.replace(horizon=self.horizon, dt=dt, log_dt=max(dt, scenario.log_dt)),
                {law: simulators[law]},
                progress=False,
                pool=pool,
                cancel=cancel,
            )
            for dt in self.steps
        ]

    def result(self) -> ConvergenceStudy:
        """Compare q and dq at the horizon between successive steps."""
        finals = [run.result().runs[self.law].result.x_final[: 2 * self.n] for run in self._runs]
        differences = tuple(float(np.abs(a - b).max()) for a, b in zip(finals, finals[1:], strict=False))
        orders = tuple(
            float(np.log2(a / b)) if a > 0 and b > 0 else float("nan")
            for a, b in zip(differences, differences[1:], strict=False)
        )
        return ConvergenceStudy(
            law=self.law, horizon=self.horizon, steps=self.steps, differences=differences, orders=orders
        )


def convergence_order(
    scenario: Scenario,
    dynamics: robot_models.Dynamics,
    law: str = "full",
    halvings: int = 3,
    simulators: dict[str, ScenarioSimulator] | None = None,
) -> ConvergenceStudy:
    """Run ``law`` from the scenario's initial state at dt, dt/2, ..., compare q and dq at the horizon.

    ``simulators`` (``studies.simulate.run.build_simulators`` of the scenario) are reused when given."""
    return PendingConvergence(scenario, dynamics, law, halvings, simulators).result()
