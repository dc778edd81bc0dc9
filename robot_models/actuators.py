"""Per-joint DC-motor description: the electrical loop (2) and the rotor inertia J of (1)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .numbers import real_scalar, real_vector, symbolic_instance

ACTUATOR_FIELDS: tuple[str, ...] = ("L", "R", "Ke", "KN", "J")
_FIELD_MEANING = {
    "L": "armature inductance [H]",
    "R": "armature resistance [Ohm]",
    "Ke": "back-EMF constant at the joint [V s/rad]",
    "KN": "torque constant at the joint [N m/A]",
    "J": "rotor inertia reflected to the joint [kg m^2]",
}


def _as_positive_vector(field: str, value: object, n: int | None) -> np.ndarray:
    """One field: positive, finite numbers (``numbers.real_vector``), as many as the other fields'."""
    array = real_vector(f"Actuators.{field} ({_FIELD_MEANING[field]})", value, positive=True)
    if n is not None and array.size != n:
        raise ValueError(
            f"Actuators.{field} has {array.size} values {array.tolist()} but the other fields have {n}; "
            "give exactly one value per joint"
        )
    return array


@dataclass(frozen=True, eq=False)
class Actuators:
    """Armature-controlled DC motors, one per joint, as in (1)-(2) of the paper.

    All quantities are expressed at the joint (gearing included): ``L``, ``R``, ``Ke``, ``KN``
    and the rotor inertia ``J`` are arrays of length n, positive and finite.
    """

    L: np.ndarray
    R: np.ndarray
    Ke: np.ndarray
    KN: np.ndarray
    J: np.ndarray

    def __post_init__(self) -> None:
        n: int | None = None
        for field in ACTUATOR_FIELDS:
            array = _as_positive_vector(field, getattr(self, field), n)
            n = array.size
            object.__setattr__(self, field, array)

    @classmethod
    def symbolic(cls, **fields: ca.SX) -> Actuators:
        """Motors whose fields are CasADi symbols, e.g. entries of a run-time parameter vector
        (``controllers.parametric``): (1)-(2) read them as they read numbers. Not validated here;
        the numbers a run passes are (``controllers.parametric.ParameterSet``). Fields not given
        are None: a law's nominal knowledge has only L, R and Ke."""
        return symbolic_instance(cls, fields, required=("L",))

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.L.shape[0])

    def replace(self, **changes: Any) -> Actuators:
        """A copy with the given fields replaced (validated again)."""
        unknown = set(changes) - set(ACTUATOR_FIELDS)
        if unknown:
            raise ValueError(f"unknown actuator field(s) {sorted(unknown)}; valid fields are {ACTUATOR_FIELDS}")
        return dataclasses.replace(self, **changes)

    def scaled(self, **factors: float) -> Actuators:
        """A copy with each named field multiplied by its factor (e.g. a nominal guess)."""
        unknown = set(factors) - set(ACTUATOR_FIELDS)
        if unknown:
            raise ValueError(f"unknown actuator field(s) {sorted(unknown)}; valid fields are {ACTUATOR_FIELDS}")
        return self.replace(
            **{k: getattr(self, k) * real_scalar(f"Actuators.scaled {k}", f) for k, f in factors.items()}
        )

    def as_dict(self) -> dict[str, list[float]]:
        """Plain lists, for JSON reports."""
        return {field: getattr(self, field).tolist() for field in ACTUATOR_FIELDS}

    def __repr__(self) -> str:
        fields = ", ".join(f"{f}={getattr(self, f).tolist()}" for f in ACTUATOR_FIELDS)
        return f"Actuators({fields})"
