"""Physical consistency of a robot description, checked when it is loaded.

A body's inertial parameters are physical when its mass is positive and finite, its centre of
mass finite, and its rotational inertia about the centre of mass symmetric positive definite
with principal moments satisfying the triangle inequality I_a + I_b >= I_c (the moments of a
real mass distribution; a violation means no body has them). A joint's motion axis must be
non-zero. Violations give meaningless dynamics (M(q) indefinite, overflowing parameters), so
they are refused with the link and the property named.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

MAX_MASS = 1e9
"""Largest link mass accepted [kg] (far beyond any manipulator; a larger value is a unit or typing
error, and its regressor parameters overflow the simulation's divergence bound at t = 0)."""

MAX_INERTIA = 1e9
"""Largest principal moment accepted [kg m^2], for the same reason as :data:`MAX_MASS`."""

TRIANGLE_RTOL = 1e-9
"""Relative slack (of the trace) for the triangle inequality: a thin rod or disc sits on its edge."""


class InconsistentRobotError(ValueError):
    """A link's inertial parameters or a joint's axis are not physical."""


def check_model(model: pin.Model, label: str) -> None:
    """Raise :class:`InconsistentRobotError` naming the link and property that is not physical."""
    for joint_id in range(1, model.njoints):
        _check_axis(model, joint_id, label)
        _check_inertia(model.inertias[joint_id], f"{label}: link of joint {model.names[joint_id]!r}")


def check_robot(robot) -> None:
    """Check the true model and, when present, the nominal model of an ``RLEDRobot``."""
    check_model(robot.model, f"robot {robot.name!r}")
    if robot.nominal_model is not None:
        check_model(robot.nominal_model, f"robot {robot.name!r} (nominal model)")


def check_inertia(inertia: pin.Inertia, where: str) -> None:
    """Raise :class:`InconsistentRobotError` if one body's inertia is not physical."""
    _check_inertia(inertia, where)


def _check_inertia(inertia: pin.Inertia, where: str) -> None:
    mass = float(inertia.mass)
    if not np.isfinite(mass) or mass <= 0.0:
        raise InconsistentRobotError(
            f"{where}: mass must be positive and finite, got {mass!r} kg; fix the <mass> value"
        )
    if mass > MAX_MASS:
        raise InconsistentRobotError(
            f"{where}: mass {mass:g} kg is beyond {MAX_MASS:g} kg, more than any manipulator's "
            "link; check the <mass> value and its unit (kg)"
        )
    com = np.asarray(inertia.lever, dtype=float)
    if not np.all(np.isfinite(com)):
        raise InconsistentRobotError(
            f"{where}: centre of mass must be finite, got {com.tolist()}; fix the <origin> of <inertial>"
        )
    rotational = np.asarray(inertia.inertia, dtype=float)
    if not np.all(np.isfinite(rotational)):
        raise InconsistentRobotError(
            f"{where}: rotational inertia must be finite, got {rotational.tolist()}; fix <inertia>"
        )
    if not np.allclose(rotational, rotational.T, rtol=1e-12, atol=0.0):
        raise InconsistentRobotError(f"{where}: rotational inertia is not symmetric: {rotational.tolist()}")
    moments = np.linalg.eigvalsh(rotational)
    if moments[0] <= 0.0:
        raise InconsistentRobotError(
            f"{where}: rotational inertia about the centre of mass must be positive definite, got principal "
            f"moments {moments.tolist()} kg m^2 from {rotational.tolist()}; fix ixx..izz of <inertia>"
        )
    if moments[-1] > MAX_INERTIA:
        raise InconsistentRobotError(f"{where}: principal moment {moments[-1]:g} kg m^2 is beyond {MAX_INERTIA:g} kg m^2, "
                                     "more than any manipulator's link; check ixx..izz of <inertia> and their unit "
                                     "(kg m^2)")  # fmt: skip
    slack = TRIANGLE_RTOL * float(np.sum(moments))
    if moments[0] + moments[1] < moments[2] - slack:
        raise InconsistentRobotError(
            f"{where}: principal moments {moments.tolist()} kg m^2 violate the triangle inequality "
            f"({moments[0]:.6g} + {moments[1]:.6g} < {moments[2]:.6g}), which every real body satisfies; fix <inertia>"
        )


def _check_axis(model: pin.Model, joint_id: int, label: str) -> None:
    joint = model.joints[joint_id]
    axis = getattr(joint.extract(), "axis", None)
    if axis is None:  # RX/RY/RZ, PX/PY/PZ: the axis is fixed by the joint type
        return
    axis = np.asarray(axis, dtype=float)
    norm = float(np.linalg.norm(axis))
    if not np.isfinite(norm) or norm < 1e-12:
        raise InconsistentRobotError(
            f"{label}: joint {model.names[joint_id]!r} has axis {axis.tolist()}, which is not a direction; "
            "give a non-zero <axis xyz=...>"
        )
