"""The layout of a closed-loop state x = [q, dq, I, x_c], written once.

Every place that slices a state, a log of states or a plant state ``xp = [q, dq, I]`` takes its
rows from a :class:`StateLayout`, so the order of (1)-(2)'s states and the position of the
controller state are defined here only. Run-time parameters are not state: they are an input
of their own (``controllers.parametric``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class StateLayout:
    """Rows of x = [q, dq, I, x_c] for ``n`` joints and ``n_controller`` controller-state rows."""

    n: int
    n_controller: int = 0

    @property
    def q(self) -> slice:
        """Joint angles [rad]."""
        return slice(0, self.n)

    @property
    def dq(self) -> slice:
        """Joint velocities [rad/s]."""
        return slice(self.n, 2 * self.n)

    @property
    def I(self) -> slice:
        """Motor currents [A]: the rows whose R/L the exponential scheme integrates exactly."""
        return slice(2 * self.n, 3 * self.n)

    @property
    def plant(self) -> slice:
        """The plant's physical state [q, dq, I]."""
        return slice(0, 3 * self.n)

    @property
    def controller(self) -> slice:
        """The controller state x_c (filter, estimates, robust gains)."""
        return slice(3 * self.n, 3 * self.n + self.n_controller)

    @property
    def size(self) -> int:
        """Rows of the whole state."""
        return 3 * self.n + self.n_controller

    def plant_parts(self, x: Any) -> tuple[Any, Any, Any]:
        """(q, dq, I) of a state (or the last axis of a log of states): NumPy arrays or CasADi columns."""
        if isinstance(x, np.ndarray):
            return x[..., self.q], x[..., self.dq], x[..., self.I]
        return x[self.q], x[self.dq], x[self.I]
