"""Controller gains of (6)-(9) and (15)-(18), validated."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..robot_models.numbers import real_scalar, real_vector, symbolic_instance

# Section IV: alpha_hat_ak(0), paper's alpha_1..alpha_6 for joint 1 then joint 2.
PAPER_ALPHA_HAT0 = (1.0657, 0.3575, 0.1888, 0.1051, 2.1869, 2.2911, 1.2297, 0.4125, 0.2179, 0.1213, 2.5234, 2.6434)


MAX_DESIGN_GAIN = 1e15
"""Largest kappa, gamma, sigma or Gamma entry: the design matrices (11)-(12) multiply several of
them (kappa gamma^2 K_N Gamma, ...), and beyond this their products overflow a double."""

_WHY_DESIGN = "products of the gains in P and Q of (11)-(12) would overflow; use a realistic gain"
_DESIGN_GAINS = ("kappa", "gamma", "sigma", "Gamma")


def _positive(name: str, value: object) -> float:
    """A positive finite scalar gain (``robot_models.numbers``: booleans and strings refused)."""
    if name in _DESIGN_GAINS:
        return real_scalar(f"Gains.{name}", value, positive=True, limit=MAX_DESIGN_GAIN, why=_WHY_DESIGN)
    return real_scalar(f"Gains.{name}", value, positive=True)


def _vector(name: str, value: object, size: int | None, positive: bool) -> np.ndarray:
    """A read-only vector gain, positive or non-negative, finite (``robot_models.numbers``)."""
    if name in _DESIGN_GAINS:
        return real_vector(
            f"Gains.{name}", value, size, positive=positive, nonnegative=True, limit=MAX_DESIGN_GAIN, why=_WHY_DESIGN
        )
    return real_vector(f"Gains.{name}", value, size, positive=positive, nonnegative=True)


def _numel(value: np.ndarray | ca.SX) -> int:
    """Entries of a numeric or symbolic (:meth:`Gains.symbolic`) vector gain."""
    return int(value.numel()) if isinstance(value, ca.SX) else int(value.size)


@dataclass(frozen=True, eq=False)
class Gains:
    """Gains of the hybrid adaptive/robust law.

    ``kappa``, ``gamma`` (the paper prints gamma^2), ``Gamma`` (diagonal, one entry per joint),
    ``sigma`` adaptation gain of (8), ``eta`` rates of (16)-(18), ``epsilon`` the boundary-layer
    width of Remark 4 (None for the pure sgn law), ``delta_hat0`` = delta_hat(0) and
    ``alpha_hat0`` = alpha_hat_ak(0) (None: the nominal alpha_ak, see ``controllers.full``).
    Gains that make P or Q of (11)-(12) indefinite are accepted; ``rled verify`` checks them.
    """

    kappa: float
    gamma: float
    Gamma: np.ndarray
    sigma: float
    eta: np.ndarray
    delta_hat0: np.ndarray
    epsilon: float | None = None
    alpha_hat0: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("kappa", "gamma", "sigma"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, "Gamma", _vector("Gamma", self.Gamma, None, positive=True))
        object.__setattr__(self, "eta", _vector("eta", self.eta, 3, positive=True))
        object.__setattr__(self, "delta_hat0", _vector("delta_hat0", self.delta_hat0, 3, positive=False))
        if self.epsilon is not None:
            object.__setattr__(self, "epsilon", _positive("epsilon", self.epsilon))
        if self.alpha_hat0 is not None:
            object.__setattr__(self, "alpha_hat0", _vector("alpha_hat0", self.alpha_hat0, None, positive=False))

    @classmethod
    def paper(cls, epsilon: float | None = None) -> Gains:
        """Section IV: kappa = 8, gamma^2 = 10, Gamma = 15 I, sigma = 0.2, eta = (1e-11, 1e-6, 1e-6)."""
        return cls(
            kappa=8.0,
            gamma=math.sqrt(10.0),
            Gamma=np.full(2, 15.0),
            sigma=0.2,
            eta=np.array([1e-11, 1e-6, 1e-6]),
            delta_hat0=np.array([8e-5, 1.0, 10.0]),
            epsilon=epsilon,
            alpha_hat0=np.array(PAPER_ALPHA_HAT0),
        )

    @classmethod
    def symbolic(cls, **fields: ca.SX | None) -> Gains:
        """Gains whose fields are CasADi symbols, e.g. entries of a run-time parameter vector
        (``controllers.parametric``): (6)-(9) and (15)-(18) read them as they read numbers. Not
        validated here; the numbers a run passes are (``controllers.parametric.ParameterSet``).
        ``epsilon`` None: the pure sgn law."""
        required = tuple(f.name for f in dataclasses.fields(cls) if f.name != "epsilon")
        return symbolic_instance(cls, fields, required)

    @classmethod
    def default(cls, n: int, epsilon: float | None = None) -> Gains:
        """The paper's scalar gains for an n-joint robot, alpha_hat0 from the nominal model."""
        paper = cls.paper(epsilon)
        return dataclasses.replace(paper, Gamma=np.full(n, 15.0), alpha_hat0=None)

    def replace(self, **changes: Any) -> Gains:
        """A copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def check_sizes(self, n: int, m: int) -> None:
        """Raise if Gamma or alpha_hat0 do not fit a robot with n joints and m base parameters."""
        size = _numel(self.Gamma)
        if size != n:
            raise ValueError(f"Gains.Gamma has {size} entries but the robot has {n} joints")
        if self.alpha_hat0 is not None and _numel(self.alpha_hat0) != n * m:
            raise ValueError(
                f"Gains.alpha_hat0 has {_numel(self.alpha_hat0)} entries but alpha_ak has n*m = {n}*{m} = {n * m}"
            )

    def as_dict(self) -> dict[str, object]:
        """Plain values, for JSON reports and gain files."""
        return {
            "kappa": self.kappa,
            "gamma": self.gamma,
            "Gamma": self.Gamma.tolist(),
            "sigma": self.sigma,
            "eta": self.eta.tolist(),
            "delta_hat0": self.delta_hat0.tolist(),
            "epsilon": self.epsilon,
            "alpha_hat0": None if self.alpha_hat0 is None else self.alpha_hat0.tolist(),
        }
