"""Reference trajectories q_d(t) as CasADi expressions; derivatives by automatic differentiation."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import casadi as ca
import numpy as np


class ReferenceKind(StrEnum):
    """The built-in reference trajectories a scenario names."""

    PAPER = "paper"
    """Section IV's q_d of :func:`paper_reference`."""
    SINUSOID = "sinusoid"
    """:func:`sinusoid_reference` about the scenario's q(0), for other robots."""


@dataclass(frozen=True, eq=False)
class Reference:
    """A reference q_d(t) and its first three time derivatives, as ``function(t) -> qd, dqd, ddqd, dddqd``."""

    name: str
    n: int
    function: ca.Function

    @classmethod
    def from_expression(cls, name: str, build: Callable[[ca.SX], ca.SX]) -> Reference:
        """Build from ``build(t) -> q_d`` (an SX column); derivatives by AD."""
        t = ca.SX.sym("t")
        qd = ca.vec(ca.SX(build(t)))
        derivatives = [qd]
        for _ in range(3):
            derivatives.append(ca.jacobian(derivatives[-1], t))
        function = ca.Function(f"reference_{name}", [t], derivatives, ["t"], ["qd", "dqd", "ddqd", "dddqd"])
        return cls(name=name, n=int(qd.shape[0]), function=function)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Numeric (qd, dqd, ddqd, dddqd) at time t."""
        return tuple(np.array(x).ravel() for x in self.function(t))  # type: ignore[return-value]  # function has 4 outputs


DEFAULT_HORIZON = 10.0
"""Section IV's horizon [s]: the default of a scenario, a sweep, ``rled verify`` and ``rled pil``,
and the span over which the reference's bounds are sampled (``controllers.certification``)."""


def paper_reference(n: int = 2) -> Reference:
    """Section IV: q_id(t) = -90 deg + 52.5 deg (1 - cos 1.26 t) for every joint."""
    deg = np.pi / 180.0
    return Reference.from_expression(
        ReferenceKind.PAPER, lambda t: ca.repmat(-90.0 * deg + 52.5 * deg * (1 - ca.cos(1.26 * t)), n, 1)
    )


def sinusoid_reference(
    centre: np.ndarray, amplitude: np.ndarray | float = 0.3, frequency_hz: float = 0.25
) -> Reference:
    """A smooth default for other robots: q_d(t) = centre + amplitude (1 - cos(2 pi f t)), joint-wise phase."""
    centre = np.asarray(centre, dtype=float).reshape(-1)
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), centre.shape)
    if (
        not np.all(np.isfinite(centre))
        or not np.all(np.isfinite(amp))
        or not np.isfinite(frequency_hz)
        or frequency_hz <= 0
    ):
        raise ValueError(
            f"sinusoid reference needs finite centre/amplitude and positive frequency, got {frequency_hz!r}"
        )
    omega = 2 * np.pi * frequency_hz
    return Reference.from_expression(
        ReferenceKind.SINUSOID, lambda t: ca.DM(centre) + ca.DM(amp) * (1 - ca.cos(omega * t))
    )
