"""``rled fmu``: a law as an FMI co-simulation unit (a sampled controller) or a whole closed loop.

The controller unit is the law's C API with run-time gains (``rled codegen --runtime-gains``)
behind the FMI interface, stepped once per sample period. The closed-loop unit is the law's
parametric compiled loop (:mod:`studies.parametric`: the same C as ``rled simulate --set``),
integrated inside every communication step by the simulator's driver; its parameters are the
run-time numbers of a :class:`controllers.parametric.ParameterSet` (gains, nominal and true
motors, the true standard inertial parameters pi) and the initial plant state, and for a robot
with a payload (the two-link arm's load) its mass, ``plant.load_mass``, which the unit adds to its
body's parameters by the catalogue's definition of the load (:class:`robot_models.LoadDefinition`).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import casadi as ca
import numpy as np

from ... import robot_models
from ...codegen.fmi import (
    FMI_VERSIONS,
    ClosedLoopSpec,
    FmuFile,
    FmuSources,
    LoadParameter,
    UnitNames,
    closed_loop_sources,
    controller_sources,
    write_fmu,
)
from ...codegen.schemes import Scheme
from ...codegen.simulator import run_options, simulator_sources
from ...controllers import law_names
from ...controllers.laws import law_spec
from ...controllers.modes import Mode
from ...controllers.parameter_schema import GROUP_PREFIX, Group, parameter
from ...controllers.parametric import ParameterSet
from ...robot_models.spatial import model_standard_parameters
from ..results.owned_output import check_target, owned_output, toolkit_version
from ..scenario.model import Scenario, adaptive_grid, default_scenario
from .generate import runtime_gains_law

log = logging.getLogger(__name__)

UNIT_KINDS = ("controller", "closed-loop")
"""What ``rled fmu --unit`` builds."""

REFERENCE_SOURCES = ("inputs", "builtin")
"""Where the controller unit's reference comes from (``rled fmu --reference``): its inputs, or the
scenario's reference generator built into the unit."""

_PI_FIELDS = (
    ("m", "mass", "kg"),
    ("mc_x", "first moment m*c_x", "kg.m"),
    ("mc_y", "first moment m*c_y", "kg.m"),
    ("mc_z", "first moment m*c_z", "kg.m"),
    ("I_xx", "inertia I_xx about the joint frame", "kg.m2"),
    ("I_xy", "inertia I_xy about the joint frame", "kg.m2"),
    ("I_yy", "inertia I_yy about the joint frame", "kg.m2"),
    ("I_xz", "inertia I_xz about the joint frame", "kg.m2"),
    ("I_yz", "inertia I_yz about the joint frame", "kg.m2"),
    ("I_zz", "inertia I_zz about the joint frame", "kg.m2"),
)


def describe_parameter(name: str, index: int) -> tuple[str, str, str | None]:
    """(variable name, description, unit) of entry ``index`` (1-based; 0: a scalar) of run-time
    parameter ``name`` (``controllers.parametric`` layouts)."""
    if name == "pi":
        body, k = divmod(index - 1, 10)
        field, text, unit = _PI_FIELDS[k]
        return f"plant.body{body + 1}.{field}", f"true standard inertial parameter of body {body + 1}: {text}", unit
    row = parameter(name)  # ValueError naming the parameters for an unknown name
    label = f"{GROUP_PREFIX[row.group]}.{name}" + (f"[{index}]" if index else "")
    return label, row.description.format(i=index), row.unit


@dataclass(frozen=True)
class FmuResult:
    """A unit written by :func:`build_fmu`."""

    fmu: FmuFile
    unit: str
    law: str
    robot: str
    path: Path


def _names(robot: str, law: str, unit: str, description: str, stop: float) -> UnitNames:
    ident = f"{robot}_{law}_{unit.replace('-', '_')}"
    return UnitNames(
        model_name=ident,
        model_identifier=ident,
        description=description,
        generation_tool=f"rled {toolkit_version()}",
        stop_time=stop,
    )


def check_request(law: str, fmi: str, unit: str, real: str, sampled: float | None, reference: str = "inputs") -> None:
    """ValueError naming the value and the fix unless the request can be built (checked before any work)."""
    if law not in law_names():
        raise ValueError(f"unknown law {law!r}; choose one of {', '.join(law_names())}")
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"--fmi {fmi}: the toolkit writes FMI 3 (3.0, the default) or 2 (2.0)")
    if unit not in UNIT_KINDS:
        raise ValueError(f"--unit {unit}: choose one of {', '.join(UNIT_KINDS)}")
    if real not in ("double", "float"):
        raise ValueError(f"--real {real}: choose double or float")
    if sampled is not None and not (np.isfinite(sampled) and sampled > 0):
        raise ValueError(f"--sampled {sampled}: the sample period must be a positive number of seconds")
    if unit == "controller" and sampled is None:
        raise ValueError("the controller unit needs its sample period: add --sampled TS (e.g. --sampled 1e-3)")
    if reference not in REFERENCE_SOURCES:
        raise ValueError(f"--reference {reference}: choose one of {', '.join(REFERENCE_SOURCES)}")
    if unit == "closed-loop" and reference != "inputs":
        raise ValueError(
            "--reference is for the controller unit; the closed-loop unit always runs the scenario's "
            "reference (drop --reference)"
        )
    if unit == "closed-loop" and real != "double":
        raise ValueError(
            "--real float is for the controller unit; the closed-loop unit's simulator computes in "
            "double (drop --real or use --unit controller)"
        )


def fmu_scenario(
    robot: robot_models.RLEDRobot, law: str, sampled: float | None, epsilon: float | None, horizon: float | None = None
) -> Scenario:
    """The scenario a unit is built from: the robot's default study for ``law`` with the sample
    period (sampled mode) and the boundary layer of the command line, as ``rled simulate`` makes it."""
    changes: dict[str, object] = {"laws": (law,)}
    if horizon is not None:
        changes["horizon"] = horizon
    if sampled is not None:
        changes.update(mode="sampled", sample_dt=sampled)
    base = default_scenario(robot)
    if epsilon is not None:
        changes["gains"] = base.gains.replace(epsilon=epsilon)
    return base.replace(**changes)


def build_fmu(
    robot_name: str,
    law: str,
    out_dir: str | Path,
    *,
    fmi: str = "3",
    unit: str = "controller",
    real: str = "double",
    sampled: float | None = None,
    epsilon: float | None = None,
    horizon: float | None = None,
    force: bool = False,
    robot: robot_models.RLEDRobot | None = None,
    command: str | None = None,
    reference: str = "inputs",
    gains_file: str | Path | None = None,
) -> FmuResult:
    """Write the FMI ``fmi`` unit (``unit``: "controller" or "closed-loop") of ``law`` on the robot
    into the owned output directory ``out_dir`` (:mod:`studies.outputs`) as ``<id>.fmu``.
    ``reference`` ("inputs" or "builtin"): the controller unit's reference is an input, or the
    scenario's reference generator evaluated inside the unit. ``gains_file``: a gains file whose
    values replace the default gains (the unit's tunable parameters start there).

    Every input is checked before anything is built; an error names the value and the fix.
    """
    check_request(law, fmi, unit, real, sampled, reference)
    target = check_target(out_dir, force)
    robot = robot or robot_models.load_robot(robot_name)
    dyn = robot_models.derive(robot)
    scenario = fmu_scenario(robot, law, sampled, epsilon, horizon)
    if gains_file is not None:  # the file's values, then --epsilon on top
        from .verify import load_gains

        gains = load_gains(gains_file, base=scenario.gains)
        scenario = scenario.replace(gains=gains if epsilon is None else gains.replace(epsilon=epsilon))
    command = command or (
        f"rled fmu --robot {robot.name} --law {law} --fmi {fmi} --unit {unit} --real {real}"
        + (f" --sampled {sampled!r}" if sampled is not None else "")
        + (f" --epsilon {epsilon!r}" if epsilon is not None else "")
        + (f" --reference {reference}" if reference != "inputs" else "")
    )
    with owned_output(target, command, force) as staging:
        if unit == "controller":
            sources = _controller(dyn, law, scenario, real, builtin_reference=reference == "builtin")
        else:
            sources = _closed_loop(dyn, law, scenario)
        written = write_fmu(sources, fmi, staging)
    path = target / written.path.name
    log.info("%s unit of %s on %s: %s (FMI %s, %d variables)", unit, law, robot.name, path, fmi, written.variables)
    return FmuResult(fmu=dataclasses.replace(written, path=path), unit=unit, law=law, robot=robot.name, path=path)


def _controller(
    dyn: robot_models.Dynamics, law: str, scenario: Scenario, real: str, builtin_reference: bool = False
) -> FmuSources:
    """The controller unit's sources: the law with run-time gains, the scenario's sample period
    (and its reference generator when ``builtin_reference``)."""
    parametric, parameters = runtime_gains_law(dyn, law, scenario.gains)
    period = float(scenario.sample_dt)  # type: ignore[arg-type]
    names = _names(
        dyn.robot_name,
        law,
        "controller",
        f"{law_spec(law).label}: the sampled controller of {dyn.robot_name} (period {period:g} s, gains at run time)",
        scenario.horizon,
    )
    reference = scenario.build_reference(dyn.n).function if builtin_reference else None
    return controller_sources(
        parametric, parameters, period, names, real=real, describe=describe_parameter, reference=reference
    )


def _closed_loop(dyn: robot_models.Dynamics, law: str, scenario: Scenario) -> FmuSources:
    """The closed-loop unit's sources: the law's parametric compiled loop (built or loaded from the
    cache, as ``rled simulate --set`` runs it) with its initial state and the scenario's run numbers."""
    from ..simulate.parametric_simulator import ParametricSimulator

    sim = ParametricSimulator.build(scenario, law, dyn)
    loop, parametric = sim.loop, sim.parametric
    n = dyn.n
    if scenario.imperfections.active:
        raise ValueError("the closed-loop unit has no drive or sensor imperfections yet; drop them")
    parameters = sim.parameters()
    step_dt = cast(float, scenario.dt)  # set by Scenario.__post_init__
    dt = (
        adaptive_grid(step_dt, parameters.imperfections, scenario.mode)
        if scenario.scheme == Scheme.ADAPTIVE
        else step_dt
    )
    values = {**parameters.values()}
    defaults = {
        name: tuple(np.asarray(values[name], dtype=float).reshape(-1))
        for name, _ in (*parametric.layout.entries, *parametric.initial.entries)
    }
    q0, dq0, I0 = ca.SX.sym("q0", n), ca.SX.sym("dq0", n), ca.SX.sym("I0", n)
    p, p0 = ca.SX.sym("p", parametric.layout.size), ca.SX.sym("p0", parametric.initial.size)
    load, inputs, p_true = _load_parameter(scenario, dyn, parametric.layout.slices()["pi"], defaults, p)
    qd0 = np.asarray(loop.reference(0.0)[0], dtype=float).reshape(-1)
    xc0 = loop.law.initial_state_fn(q0, qd0, p_true, p0)
    hoisted = sim.simulator.problem.hoisted()
    p_driver = p_true if hoisted is None else ca.vertcat(p_true, hoisted(p_true))  # the driver's [p, w]
    x0 = ca.Function(
        "rled_fmu_x0",
        [q0, dq0, I0, p, p0, *inputs],
        [ca.vertcat(q0, dq0, I0, xc0), p_driver],
        ["q0", "dq0", "I0", "p", "p0", *(["load_mass"] if inputs else [])],
        ["x0", "p_run"],
    )
    layout = loop.output_layout
    offsets = {name: k * n for k, name in enumerate(layout)}
    sz_w, sz_iw = sim.simulator.work_sizes
    problem = sim.simulator.problem
    sample_every = 1
    sample_dt = float(scenario.sample_dt) if scenario.sample_dt is not None else float(scenario.log_dt)
    if scenario.mode == Mode.SAMPLED:  # the scenario refuses the sampled mode without sample_dt
        ratio = sample_dt / dt
        sample_every = int(round(ratio))
        if sample_every < 1 or abs(ratio - sample_every) > 1e-9 * ratio:
            raise ValueError(
                f"--sampled {scenario.sample_dt:g} is not a whole number of the closed loop's step "
                f"dt={dt:g} s; give a multiple of dt"
            )
    step = sample_dt if scenario.mode == Mode.SAMPLED else float(scenario.log_dt)
    spec = ClosedLoopSpec(
        n=n,
        layout=parametric.layout.entries,
        initial=parametric.initial.entries,
        defaults=defaults,
        initial_state={
            "q0": list(map(float, scenario.q0)),
            "dq0": list(map(float, scenario.dq0 or (0.0,) * n)),
            "I0": list(map(float, scenario.I0 or (0.0,) * n)),
        },
        x0=x0,
        sources=simulator_sources(problem, sim.simulator.name),
        sz_w=sz_w,
        sz_iw=sz_iw,
        nx=problem.nx,
        ny=problem.ny,
        nu=problem.nu,
        output_offsets=offsets,
        dt=float(dt),
        mode=scenario.mode,
        sample_every=sample_every,
        exponential=scenario.scheme != Scheme.RK4,
        tol=tuple(run_options(problem, scenario.mode, scenario.run_rtol, None, (None, None)).tolist()),
        bound=float(scenario.bound),
        step_size=step,
        load=load,
        fixed_zeros=parametric.fixed_zeros,
    )
    mode = f"sampled every {scenario.sample_dt:g} s" if scenario.mode == Mode.SAMPLED else "continuous"
    names = _names(
        dyn.robot_name,
        law,
        "closed-loop",
        f"{law_spec(law).label} on {dyn.robot_name}, plant and motors in the loop ({mode}, "
        f"{scenario.scheme} scheme, dt {dt:g} s)",
        scenario.horizon,
    )
    return closed_loop_sources(spec, names, describe=describe_parameter)


def _load_parameter(
    scenario: Scenario,
    dyn: robot_models.Dynamics,
    pi: slice,
    defaults: dict[str, tuple[float, ...]],
    p: ca.SX,
) -> tuple[LoadParameter | None, list[ca.SX], ca.SX]:
    """The closed-loop unit's payload: its parameter, the initial-state function's extra input (the
    mass) and the run-time parameters with the payload on its body, p' = p + load(mass) on that
    body's rows of pi (slice ``pi`` of p; the catalogue's :class:`robot_models.LoadDefinition`, as ``--load-mass``
    builds the model). The body parameters then stand for the bodies without the payload, so
    ``defaults['pi']`` is replaced by the robot's at mass 0. A robot without a payload: (None, [], p)."""
    load = robot_models.robot_load(scenario.robot)
    if load is None:
        return None, [], p
    overrides = dict(scenario.robot_overrides)
    mass = float(cast(float, overrides.get(load.override, load.default)))
    bare = robot_models.load_robot(scenario.robot, **{**overrides, load.override: 0.0})
    defaults["pi"] = tuple(model_standard_parameters(bare.model))
    size = len(robot_models.STANDARD_PARAMETERS)
    first = pi.start + size * (dyn.robot.model.getJointId(load.joint) - 1)  # body k of joint k + 1
    m = ca.SX.sym("load_mass")
    added = ca.SX.zeros(p.numel())
    added[first : first + size] = ca.vertcat(*load.standard(m))
    parameter = LoadParameter(
        name=f"{GROUP_PREFIX[Group.TRUE]}.{load.override}",
        description=f"mass of the payload on the body of {load.joint} (rled simulate --{load.override.replace('_', '-')}); "
        "the body parameters are those of the bodies without it",
        default=mass,
        limit=load.limit,
    )
    return parameter, [m], p + added


def parameter_values(parameters: ParameterSet, entries: tuple[tuple[str, int], ...]) -> dict[str, float]:
    """FMU variable name -> value of ``parameters`` for the layout ``entries`` (e.g. to set a
    closed-loop unit's parameters to those of ``--set`` through an FMI client). Its inertial
    parameters pi include a payload: with them, set the unit's ``plant.load_mass`` to 0."""
    values = parameters.values()
    out = {}
    for name, size in entries:
        v = np.asarray(values[name], dtype=float).reshape(-1)
        for i in range(size):
            out[describe_parameter(name, i + 1 if size > 1 else 0)[0]] = float(v[i])
    return out


__all__ = [
    "REFERENCE_SOURCES",
    "UNIT_KINDS",
    "FmuResult",
    "build_fmu",
    "check_request",
    "describe_parameter",
    "fmu_scenario",
    "parameter_values",
]
