"""Observed convergence order of the simulation scheme on a scenario, by repeated step halving."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import robot_models

from .run import run_scenario
from .scenario import Scenario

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


def convergence_order(
    scenario: Scenario, dynamics: robot_models.Dynamics, law: str = "full", halvings: int = 3
) -> ConvergenceStudy:
    """Run ``law`` from the scenario's initial state at dt, dt/2, ..., compare q and dq at the horizon."""
    if halvings < 2:
        raise ValueError(f"halvings must be at least 2 to estimate an order, got {halvings!r}")
    horizon = min(CONVERGENCE_HORIZON, scenario.horizon)
    n = dynamics.n
    steps = tuple(scenario.dt / 2**k for k in range(halvings + 1))
    finals = []
    for dt in steps:
        run = run_scenario(
            scenario.replace(horizon=horizon, dt=dt, log_dt=max(dt, scenario.log_dt), laws=(law,)),
            dynamics=dynamics,
            progress=False,
        )
        finals.append(run.runs[law].result.x_final[: 2 * n])
    differences = tuple(float(np.abs(a - b).max()) for a, b in zip(finals, finals[1:]))
    orders = tuple(
        float(np.log2(a / b)) if a > 0 and b > 0 else float("nan") for a, b in zip(differences, differences[1:])
    )
    return ConvergenceStudy(law=law, horizon=horizon, steps=steps, differences=differences, orders=orders)
