"""The robot description: a fixed-base Pinocchio model plus its motors, true and nominal."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from .actuators import Actuators

STANDARD_PARAMETERS: tuple[str, ...] = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
"""The 10 standard inertial parameters of a body, in Pinocchio's ``toDynamicParameters`` order:
mass, first moments m*c, and the rotational inertia about the joint frame's origin."""

ARMATURE_PARAMETER = "J"


@dataclass(frozen=True)
class ParameterDefinition:
    """A catalogue's own choice of base parameters, e.g. the paper's alpha_1..alpha_6 of (26).

    ``expressions(kinetic, potential)`` gives the list of base parameters, each linear in the
    standard-parameter symbols (by name, e.g. ``"joint1.Izz"``, ``"joint2.J"``). The symbols
    come in two copies: ``kinetic`` as they enter the inertial terms M(q) a + B(q, v) v and
    ``potential`` as they enter gravity G(q). Parameterisations such as the paper's keep the two
    apart (alpha_4 = l_1 m_2 l_c2 multiplies inertial terms, alpha_6 = m_2 l_c2 gravity terms),
    which is what fixes Phi uniquely although alpha_4 = l_1 alpha_6 for every physical body.
    ``assumed_zero`` names standard parameters that the model's construction fixes at zero
    (e.g. a planar link whose centre of mass lies on its centre line), with ``reason``.
    """

    names: tuple[str, ...]
    expressions: Callable[[Mapping[str, ca.SX], Mapping[str, ca.SX]], Sequence[ca.SX]]
    assumed_zero: tuple[str, ...] = ()
    reason: str = ""


@dataclass(frozen=True, eq=False)
class RLEDRobot:
    """A rigid-link electrically-driven robot: kinematic tree, link inertias and DC motors.

    ``model`` is a fixed-base ``pinocchio.Model`` whose ``armature`` holds the true rotor
    inertias ``actuators.J``. ``nominal_actuators`` and ``nominal_model`` are what a
    controller designer knows (``nominal_model`` is None where the catalogue defines no
    nominal inertial parameters). ``parameter_definition`` optionally fixes the base
    parameters (the two-link benchmark uses the paper's alpha).
    """

    name: str
    model: pin.Model
    actuators: Actuators
    nominal_actuators: Actuators
    nominal_model: pin.Model | None = None
    parameter_definition: ParameterDefinition | None = None
    description: str = ""

    def __post_init__(self) -> None:
        nv = self.model.nv
        for label, act in (("actuators", self.actuators), ("nominal_actuators", self.nominal_actuators)):
            if act.n != nv:
                raise ValueError(
                    f"RLEDRobot {self.name!r}: {label} describe {act.n} joints but the model has nv={nv}; "
                    "give one motor per joint"
                )
        if not np.allclose(np.asarray(self.model.armature), self.actuators.J):
            raise ValueError(
                f"RLEDRobot {self.name!r}: model.armature {np.asarray(self.model.armature).tolist()} differs from "
                f"actuators.J {self.actuators.J.tolist()}; build the robot with robot_models.with_motors()"
            )
        if self.nominal_model is not None and self.nominal_model.nv != nv:
            raise ValueError(f"RLEDRobot {self.name!r}: nominal_model has nv={self.nominal_model.nv}, expected {nv}")

    @property
    def n(self) -> int:
        """Number of joints (= motors)."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the moving joints, in velocity order."""
        return tuple(self.model.names[i] for i in range(1, self.model.njoints))

    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint position limits for sampling; unbounded or absent limits become [-pi, pi]."""
        lower = np.array(self.model.lowerPositionLimit, dtype=float)
        upper = np.array(self.model.upperPositionLimit, dtype=float)
        bad = ~np.isfinite(lower) | ~np.isfinite(upper) | (upper <= lower) | (upper - lower > 4 * np.pi)
        lower[bad], upper[bad] = -np.pi, np.pi
        return lower, upper


def with_motors(model: pin.Model, actuators: Actuators) -> pin.Model:
    """A copy of ``model`` with ``armature`` set to the rotor inertias ``actuators.J``."""
    if actuators.n != model.nv:
        raise ValueError(f"{actuators.n} motors given for a model with nv={model.nv}; give one per joint")
    out = pin.Model(model)
    out.armature = np.array(actuators.J, dtype=float)
    return out
