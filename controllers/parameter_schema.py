"""Every number a closed loop takes, defined once: its name, group, size, unit and roles.

The gains of (6)-(9) and (15)-(18), the nominal motor knowledge of the law, the true plant and
the drive and sensor imperfections are rows of :data:`PARAMETERS`. Everything that names them
derives from this table: the fields :class:`~rled.controllers.gains.Gains` must have (a test holds
the dataclass to it), the run-time layout of the parametric C (``controllers.parametric``), what
``rled simulate --set`` accepts, the gains a sweep may vary, the keys a gains file must hold, and
the imperfection levels of the parametric library's vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Group(StrEnum):
    """Whose number a parameter is."""

    GAIN = "gain"
    NOMINAL = "nominal motor"
    TRUE = "true motor"
    INERTIAL = "inertial"
    IMPERFECTION = "imperfection"


GROUP_PREFIX: dict[Group, str] = {
    Group.GAIN: "gains",
    Group.NOMINAL: "nominal",
    Group.TRUE: "plant",
    Group.INERTIAL: "plant",
    Group.IMPERFECTION: "drive",
}
"""The first part of a parameter's structured name (``gains.kappa``, ``plant.R[2]``: FMI units, reports)."""


class Size(StrEnum):
    """How many values a parameter has on a robot with n joints and m base parameters per joint."""

    ONE = "1"
    JOINTS = "n"
    THREE = "3"
    ESTIMATES = "n*m"
    INERTIAL = "10 per body"


@dataclass(frozen=True)
class Parameter:
    """One named number (or vector) of a closed loop.

    ``carried``: a row of the run-time vector p (False: only the initial controller state uses it);
    ``settable``: ``rled simulate --set NAME=...`` takes it; ``swept``: a sweep dimension (every
    joint alike); ``optional``: a gains file may leave it out; ``motor_field``: the
    :class:`~rled.robot_models.Actuators` field a motor parameter holds; ``boundary_layer``: only
    the boundary-layer laws take it.
    """

    name: str
    group: Group
    size: Size
    unit: str | None
    description: str
    carried: bool = True
    settable: bool = True
    swept: bool = False
    optional: bool = False
    motor_field: str | None = None
    boundary_layer: bool = False

    def count(self, n: int, m: int = 0, n_inertial: int = 0) -> int:
        """Number of values on a robot with ``n`` joints, ``m`` base parameters per joint and
        ``n_inertial`` standard inertial parameters."""
        return {
            Size.ONE: 1,
            Size.JOINTS: n,
            Size.THREE: 3,
            Size.ESTIMATES: n * m,
            Size.INERTIAL: n_inertial,
        }[self.size]


_G, _N, _T, _P, _X = Group.GAIN, Group.NOMINAL, Group.TRUE, Group.INERTIAL, Group.IMPERFECTION

PARAMETERS: tuple[Parameter, ...] = (
    Parameter("kappa", _G, Size.ONE, None, "kappa of (6), (9)", swept=True),
    Parameter("gamma", _G, Size.ONE, None, "gamma of (6), (7)", swept=True),
    Parameter("Gamma", _G, Size.JOINTS, None, "diagonal entry {i} of Gamma in (6)", swept=True),
    Parameter("sigma", _G, Size.ONE, None, "adaptation gain sigma of (8)", swept=True),
    Parameter("eta", _G, Size.THREE, None, "adaptation gain eta_{i} of the robust bounds (18)"),
    Parameter("delta_hat0", _G, Size.THREE, None, "initial robust-bound estimate delta_hat_{i}(0)", carried=False),
    Parameter(
        "epsilon",
        _G,
        Size.ONE,
        "A",
        "boundary-layer width epsilon (Remark 4; rled: --epsilon)",
        settable=False,
        swept=True,
        optional=True,
        boundary_layer=True,
    ),
    Parameter(
        "alpha_hat0",
        _G,
        Size.ESTIMATES,
        None,
        "initial parameter estimate alpha_hat_ak[{i}](0) of (8)",
        carried=False,
        optional=True,
    ),
    Parameter("L0", _N, Size.JOINTS, "H", "nominal inductance L0 of motor {i}", motor_field="L"),
    Parameter("R0", _N, Size.JOINTS, "Ohm", "nominal resistance R0 of motor {i}", motor_field="R"),
    Parameter("Ke0", _N, Size.JOINTS, "V.s/rad", "nominal back-EMF constant Ke0 of motor {i}", motor_field="Ke"),
    Parameter("L", _T, Size.JOINTS, "H", "true inductance L of motor {i}", motor_field="L"),
    Parameter("R", _T, Size.JOINTS, "Ohm", "true resistance R of motor {i}", motor_field="R"),
    Parameter("Ke", _T, Size.JOINTS, "V.s/rad", "true back-EMF constant Ke of motor {i}", motor_field="Ke"),
    Parameter("KN", _T, Size.JOINTS, "N.m/A", "true torque constant K_N of motor {i}", motor_field="KN"),
    Parameter("J", _T, Size.JOINTS, "kg.m2", "rotor inertia J of motor {i} (reflected to the joint)", motor_field="J"),
    Parameter(
        "pi",
        _P,
        Size.INERTIAL,
        None,
        "standard inertial parameters of every body (load_mass sets them)",
        settable=False,
    ),
    Parameter("voltage_limit", _X, Size.JOINTS, "V", "drive saturation of joint {i}, 0 = none", settable=False),
    Parameter("current_limit", _X, Size.JOINTS, "A", "drive current limit of joint {i}, 0 = none", settable=False),
    Parameter("encoder_step", _X, Size.JOINTS, "rad", "angle quantisation 2 pi / counts, 0 = none", settable=False),
    Parameter("noise_std", _X, Size.JOINTS, "A", "current-sensor noise standard deviation", settable=False),
    Parameter("noise_seed", _X, Size.ONE, None, "seed of the noise generator", settable=False),
    Parameter("noise_every", _X, Size.ONE, None, "steps between noise draws (continuous mode)", settable=False),
    Parameter("delay", _X, Size.ONE, None, "one sample of computation delay, 0 or 1", settable=False),
    Parameter("noise", _X, Size.JOINTS, "A", "the current draw of the noise (driver state)", settable=False),
)
"""The table, in the order of the run-time vector p (gains, nominal motors, true plant, imperfections)."""

BY_NAME: dict[str, Parameter] = {p.name: p for p in PARAMETERS}


def names(group: Group | None = None, **roles: bool) -> tuple[str, ...]:
    """Parameter names in table order, of ``group`` (all when None) and with the given roles,
    e.g. ``names(Group.GAIN, carried=True)`` or ``names(settable=True)``."""
    for role in roles:
        if role not in Parameter.__dataclass_fields__:
            raise ValueError(f"no parameter role {role!r}; roles are {sorted(Parameter.__dataclass_fields__)}")
    return tuple(
        p.name
        for p in PARAMETERS
        if (group is None or p.group == group) and all(getattr(p, k) == v for k, v in roles.items())
    )


def parameter(name: str) -> Parameter:
    """The row of ``name``; ValueError listing the names."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise ValueError(f"no parameter {name!r}; the parameters are {', '.join(BY_NAME)}") from None


__all__ = ["BY_NAME", "GROUP_PREFIX", "PARAMETERS", "Group", "Parameter", "Size", "names", "parameter"]
