"""Built-in robots: the paper's two-link benchmark, example-robot-data arms, and URDF files."""

from __future__ import annotations

import inspect
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TypeAlias

import casadi as ca
import numpy as np
import pinocchio as pin

from .actuators import Actuators
from .consistency import check_model, check_robot
from .robot import ParameterDefinition, RLEDRobot, with_motors
from .spatial import joint_infos

log = logging.getLogger(__name__)

Scalar: TypeAlias = "float | ca.SX"
"""A number or a CasADi symbol."""

GRAVITY = 9.81

# Section IV of the paper (PAPER_NOTES.md): inertias are about the joint axes.
BENCHMARK = {
    "l1": 0.45,
    "m1": 100.0,
    "lc1": 0.15,
    "I1": 6.25,
    "l2": 0.20,
    "m2": 25.0,
    "lc2": 0.10,
    "I2": 0.61,
    "lcl": 0.20,
    "Il": 7.68,
}
BENCHMARK_LOAD_MASS = 40.0
BENCHMARK_NOMINAL_LOAD_MASS = 20.0
BENCHMARK_ACTUATORS = dict(L=[8e-5, 8e-5], R=[1.5, 1.5], Ke=[25.05, 21.07], KN=[25.05, 21.07], J=[4.77, 3.58])
BENCHMARK_NOMINAL_ACTUATORS = dict(L=[5e-5, 5e-5], R=[1.0, 1.0], Ke=[16.53, 14.54], KN=[16.53, 14.54], J=[4.77, 3.58])


def planar_body_parameters(mass: Scalar, com: float, inertia_about_joint: float) -> list[Scalar]:
    """The 10 standard parameters (``STANDARD_PARAMETERS`` order, about the joint frame) of a slender
    body along its joint frame's x axis: centre of mass at ``com``, rotational inertia about the
    centre of mass diag(1e-3, 1, 1) * (``inertia_about_joint`` - mass*com^2), so that its inertia
    about the joint's z axis is ``inertia_about_joint``. ``mass`` is a float or a CasADi symbol
    (the closed-loop FMU's load, :data:`LOADS`); nothing is checked here (:func:`_planar_body` is)."""
    izz_com = inertia_about_joint - mass * com**2
    about_joint = izz_com + mass * com**2  # the parallel-axis theorem, in Pinocchio's operation order
    return [mass, mass * com, 0.0, 0.0, 1e-3 * izz_com, 0.0, about_joint, 0.0, 0.0, about_joint]


def _planar_body(mass: float, com: float, inertia_about_joint: float) -> pin.Inertia:
    """The body of :func:`planar_body_parameters` as a Pinocchio inertia (ValueError unless it is one)."""
    if inertia_about_joint - mass * com**2 <= 0:
        raise ValueError(f"inertia {inertia_about_joint} about the joint is below m*c^2 = {mass * com**2}")
    return pin.Inertia.FromDynamicParameters(
        np.array(planar_body_parameters(mass, com, inertia_about_joint), dtype=float)
    )


@dataclass(frozen=True)
class LoadDefinition:
    """A catalogue robot's payload, set by its override ``override`` (a mass in kg): a body rigidly
    fixed to the body of ``joint`` whose standard parameters are ``parameters(mass)`` (a float or a
    CasADi symbol), present when the mass is > 0; masses at or above ``limit`` are refused;
    ``default`` is the catalogue entry's own mass.

    The catalogue builds its Pinocchio model from it (``rled simulate --load-mass``) and the
    closed-loop FMU evaluates it in C for its ``load_mass`` parameter: one definition of the load."""

    override: str
    joint: str
    limit: float
    default: float
    parameters: Callable[[Scalar], list[Scalar]]

    def check(self, mass: float) -> None:
        """ValueError naming the mass and the fix unless it is a finite mass in [0, limit)."""
        if not (np.isfinite(mass) and 0 <= mass < self.limit):
            raise ValueError(f"{self.override}={mass!r} kg: give a finite load mass >= 0 and < {self.limit:.6g} kg")

    def standard(self, mass: Scalar) -> list[Scalar]:
        """The load's 10 standard parameters at ``mass``: ``parameters(mass)``, zeros without a load
        (mass 0, where the catalogue adds no body); a CasADi ``mass`` gives the switch symbolically."""
        body = self.parameters(mass)
        if isinstance(mass, (ca.SX, ca.MX)):
            return [ca.if_else(mass > 0, b, 0.0) for b in body]
        return body if mass > 0 else [0.0] * len(body)


def _benchmark_load(mass: Scalar) -> list[Scalar]:
    return planar_body_parameters(mass, BENCHMARK["lcl"], BENCHMARK["Il"])


BENCHMARK_LOAD = LoadDefinition(
    override="load_mass",
    joint="joint2",
    limit=BENCHMARK["Il"] / BENCHMARK["lcl"] ** 2,
    default=BENCHMARK_LOAD_MASS,
    parameters=_benchmark_load,
)
"""The two-link arm's load on link 2: l_cl = 0.20 m, I_l = 7.68 kg m^2 about joint 2 (Section IV)."""


def _benchmark_model(load_mass: float) -> pin.Model:
    p = BENCHMARK
    model = pin.Model()
    model.name = "two_link_benchmark"
    # The arm moves in the vertical x-y plane; q1 is measured from the horizontal x axis.
    model.gravity = pin.Motion(np.array([0.0, -GRAVITY, 0.0]), np.zeros(3))
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    model.appendBodyToJoint(j1, _planar_body(p["m1"], p["lc1"], p["I1"]), pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([p["l1"], 0.0, 0.0])), "joint2")
    model.appendBodyToJoint(j2, _planar_body(p["m2"], p["lc2"], p["I2"]), pin.SE3.Identity())
    BENCHMARK_LOAD.check(load_mass)
    if load_mass > 0:
        load = np.array(BENCHMARK_LOAD.standard(load_mass), dtype=float)
        model.appendBodyToJoint(j2, pin.Inertia.FromDynamicParameters(load), pin.SE3.Identity())
    for joint in (j1, j2):
        model.lowerPositionLimit[joint - 1] = -np.pi
        model.upperPositionLimit[joint - 1] = np.pi
    return model


def _benchmark_alpha(kinetic: Mapping[str, ca.SX], potential: Mapping[str, ca.SX]) -> list[ca.SX]:
    """The paper's alpha_1..alpha_6 of (26) in terms of standard parameters (link 2 includes the load).

    alpha_1..alpha_4 are the parameters of the kinetic energy, alpha_5 and alpha_6 of the potential.
    """
    l1 = BENCHMARK["l1"]
    k, p = kinetic, potential
    zz1, zz2 = k["joint1.Izz"], k["joint2.Izz"]  # about the joint axes
    return [
        zz1 + zz2 + l1**2 * k["joint2.m"] + k["joint1.J"],
        zz2 + k["joint2.J"],
        zz2,
        l1 * k["joint2.mx"],
        p["joint1.mx"] + l1 * p["joint2.m"],
        p["joint2.mx"],
    ]


BENCHMARK_PARAMETERS = ParameterDefinition(
    names=("alpha1", "alpha2", "alpha3", "alpha4", "alpha5", "alpha6"),
    expressions=_benchmark_alpha,
    assumed_zero=("joint1.my", "joint2.my"),
    reason="each link's centre of mass lies on the line through its joints",
)


def two_link_benchmark(
    load_mass: float = BENCHMARK_LOAD_MASS,
    nominal_load_mass: float = BENCHMARK_NOMINAL_LOAD_MASS,
    actuators: Actuators | None = None,
    nominal_actuators: Actuators | None = None,
) -> RLEDRobot:
    """The paper's Section IV arm: two revolute joints in a vertical plane with a load on link 2.

    Links: l1 = 0.45 m, m1 = 100 kg, lc1 = 0.15 m, I1 = 6.25 kg m^2; l2 = 0.20 m, m2 = 25 kg,
    lc2 = 0.10 m, I2 = 0.61 kg m^2; load m_l = 40 kg (nominal 20 kg) at l_cl = 0.20 m,
    I_l = 7.68 kg m^2 (inertias about the joint axes). Motors: L = 8e-5 H, R = 1.5 Ohm,
    K_e = K_N = (25.05, 21.07), J = (4.77, 3.58) kg m^2; nominal L0 = 5e-5 H, R0 = 1 Ohm,
    K_e0 = (16.53, 14.54).
    """
    for label, mass in (("load_mass", load_mass), ("nominal_load_mass", nominal_load_mass)):
        if not np.isfinite(mass) or mass < 0:
            raise ValueError(f"{label} must be a finite non-negative mass in kg, got {mass!r}")
    actuators = actuators or Actuators(**BENCHMARK_ACTUATORS)  # type: ignore[arg-type]  # lists, made arrays by __post_init__
    nominal_actuators = nominal_actuators or Actuators(**BENCHMARK_NOMINAL_ACTUATORS)  # type: ignore[arg-type]  # lists, as above
    return RLEDRobot(
        name="two_link_benchmark",
        model=with_motors(_benchmark_model(load_mass), actuators),
        actuators=actuators,
        nominal_actuators=nominal_actuators,
        nominal_model=with_motors(_benchmark_model(nominal_load_mass), nominal_actuators),
        parameter_definition=BENCHMARK_PARAMETERS,
        description=f"paper Section IV two-link arm, load {load_mass} kg (nominal {nominal_load_mass} kg)",
    )


# Default joint-level DC-motor data (gearing included) for example-robot-data arms. They are
# plausible for harmonic-drive servo joints of this size, not manufacturer data: large joints
# L = 2e-4 H, R = 0.5 Ohm, K_e = K_N = 10 N m/A, J = 1.0 kg m^2; wrist joints L = 3e-4 H,
# R = 1.0 Ohm, K_e = K_N = 4 N m/A, J = 0.2 kg m^2. Nominal values follow the paper's pattern of
# uncertainty: L0 = 5/8 L, R0 = 2/3 R, K_e0 = 2/3 K_e.
_LARGE = dict(L=2e-4, R=0.5, Ke=10.0, KN=10.0, J=1.0)
_WRIST = dict(L=3e-4, R=1.0, Ke=4.0, KN=4.0, J=0.2)
NOMINAL_FACTORS = dict(L=5 / 8, R=2 / 3, Ke=2 / 3)


def default_arm_actuators(large_joints: int, wrist_joints: int) -> Actuators:
    """Joint-level motor data for an arm: ``large_joints`` shoulder/elbow motors then wrist motors."""
    fields = {key: [_LARGE[key]] * large_joints + [_WRIST[key]] * wrist_joints for key in ("L", "R", "Ke", "KN", "J")}
    return Actuators(**fields)  # type: ignore[arg-type]  # lists, made arrays by Actuators.__post_init__


def _arm(
    erd_name: str,
    name: str,
    large_joints: int,
    locked: tuple[str, ...],
    actuators: Actuators | None,
    nominal_actuators: Actuators | None,
) -> RLEDRobot:
    import example_robot_data as erd

    model = erd.load(erd_name).model
    if locked:
        ids = [model.getJointId(joint) for joint in locked]
        model = pin.buildReducedModel(model, ids, pin.neutral(model))
    n = model.nv
    actuators = actuators or default_arm_actuators(large_joints, n - large_joints)
    nominal_actuators = nominal_actuators or actuators.scaled(**NOMINAL_FACTORS)
    model.name = name
    joint_infos(model)
    return RLEDRobot(
        name=name,
        model=with_motors(model, actuators),
        actuators=actuators,
        nominal_actuators=nominal_actuators,
        description=f"example-robot-data {erd_name}, {n} joints" + (f", locked {', '.join(locked)}" if locked else ""),
    )


def ur5(actuators: Actuators | None = None, nominal_actuators: Actuators | None = None) -> RLEDRobot:
    """Universal Robots UR5 (6 revolute joints); default motors: 3 large, 3 wrist (see module notes)."""
    return _arm("ur5", "ur5", 3, (), actuators, nominal_actuators)


def panda(actuators: Actuators | None = None, nominal_actuators: Actuators | None = None) -> RLEDRobot:
    """Franka Emika Panda arm (7 revolute joints), fingers locked; default motors: 4 large, 3 wrist."""
    return _arm("panda", "panda", 4, ("panda_finger_joint1", "panda_finger_joint2"), actuators, nominal_actuators)


def from_urdf(
    path: str | Path,
    actuators: Actuators,
    nominal_actuators: Actuators | None = None,
    locked_joints: tuple[str, ...] = (),
    name: str | None = None,
) -> RLEDRobot:
    """A fixed-base robot from a URDF file with caller-supplied motor data (nominal = true if omitted)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"URDF file {str(path)!r} does not exist; give the path to a .urdf file")
    if not path.is_file():  # a directory, FIFO or device (/dev/zero) would hang or exhaust the parser
        raise ValueError(f"URDF file {str(path)!r} is not a regular file; give the path to a .urdf file")
    if not isinstance(actuators, Actuators):
        raise TypeError(
            f"from_urdf needs motor data: pass actuators=robot_models.Actuators(L=..., R=..., Ke=..., KN=..., J=...), "
            f"got {type(actuators).__name__}"
        )
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"Pinocchio could not parse URDF {str(path)!r}: {exc}") from exc
    check_model(model, f"URDF {path.name}")  # before the joint analysis, which a zero axis would upset
    if locked_joints:
        missing = [j for j in locked_joints if not model.existJointName(j)]
        if missing:
            raise ValueError(f"locked joints {missing} are not in {path.name}; joints are {list(model.names)[1:]}")
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in locked_joints], pin.neutral(model))
    joint_infos(model)
    if actuators.n != model.nv:
        raise ValueError(f"{path.name} has {model.nv} joints but {actuators.n} motors were given; give one per joint")
    model.name = _urdf_name(path, name)
    return RLEDRobot(
        name=model.name,
        model=with_motors(model, actuators),
        actuators=actuators,
        nominal_actuators=nominal_actuators or actuators,
        description=f"URDF {path}",
    )


def _urdf_name(path: Path, name: str | None) -> str:
    """A URDF robot's name: ``name``, else the file's stem, never a catalogue robot's name (the
    default scenario, the payload and the structure are looked up by name, so a file called
    ``ur5.urdf`` would get the catalogue ur5's); a stem that is one becomes ``urdf_<stem>``."""
    if name is not None:
        if name in _CATALOGUE:
            raise ValueError(
                f"name={name!r} is a catalogue robot's name, which a URDF robot cannot take (its scenario, payload and "
                f"structure are looked up by name); choose another name than {list_robots()}"
            )
        return name
    if path.stem in _CATALOGUE:
        log.info("URDF %s is named urdf_%s: %r is a catalogue robot", path, path.stem, path.stem)
        return f"urdf_{path.stem}"
    return path.stem


_CATALOGUE: dict[str, Callable[..., RLEDRobot]] = {
    "two_link_benchmark": two_link_benchmark,
    "ur5": ur5,
    "panda": panda,
}


LOADS: dict[str, LoadDefinition] = {"two_link_benchmark": BENCHMARK_LOAD}
"""The catalogue robots with a payload override, by name."""


def robot_load(name: str | Path) -> LoadDefinition | None:
    """The payload of catalogue robot ``name`` (:class:`LoadDefinition`), None for a robot without one."""
    return LOADS.get(str(name))


def list_robots() -> list[str]:
    """Names accepted by ``load_robot`` (a URDF path is accepted too)."""
    return sorted(_CATALOGUE)


def load_robot(name: str | Path, **overrides: object) -> RLEDRobot:
    """Load a catalogue robot by name, or a URDF file by path (then ``actuators=`` is required).

    Overrides are passed to the catalogue entry, e.g. ``load_robot("two_link_benchmark", load_mass=30)``
    or ``load_robot("ur5", actuators=Actuators(...))``. Every robot is checked for physical
    consistency (``robot_models.consistency``): positive finite masses, positive-definite inertias
    obeying the triangle inequality, non-zero joint axes.
    """
    key = str(name)
    if key in _CATALOGUE:
        factory = _CATALOGUE[key]
    elif key.endswith(".urdf") or Path(key).suffix == ".urdf":
        if "actuators" not in overrides:
            raise ValueError(f"loading URDF {key!r} needs motor data: pass actuators=robot_models.Actuators(...)")
        robot = from_urdf(key, **overrides)  # type: ignore[arg-type]  # **object overrides: from_urdf's keywords
    else:
        raise ValueError(f"unknown robot {key!r}; valid names are {list_robots()} or a path to a .urdf file")
    if key in _CATALOGUE:
        signature = inspect.signature(factory)
        try:
            signature.bind(**overrides)  # only the override names are checked here; the factory's own errors pass
        except TypeError as exc:
            raise ValueError(
                f"invalid override for {key!r}: {exc}; valid overrides are {list(signature.parameters)}"
            ) from exc
        robot = factory(**overrides)
    check_robot(robot)  # every source: catalogue, overrides, URDF
    return robot
