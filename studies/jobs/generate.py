"""Embedded C for a robot's control law, and the committed tree ``generated/``."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ... import robot_models
from ...codegen import CapiUnit, RuntimeParameters, StubPlant, emit_capi
from ...codegen.capi import CONTROL_PERIOD
from ...controllers import ControlLaw, Gains, build_law, law_names
from ..results.owned_output import check_target, owned_output
from ..scenario.model import default_gains

log = logging.getLogger(__name__)

GENERATED_DIR = Path(__file__).resolve().parents[2] / "generated"
BENCHMARK_ROBOT = "two_link_benchmark"
BENCHMARK_LAWS = law_names(paper=True, main_reading=True)
"""The laws in ``generated/``: the main reading of each of the paper's laws."""
REALS = ("double", "float")
EXAMPLE_SUBSTEPS = 1000
"""Euler sub-steps of the stub plant per control period: the motors' L/R is 50 us."""


@dataclass(frozen=True)
class GeneratedLaw:
    """One law's C API emitted into a directory."""

    robot: str
    law: str
    real: str
    unit: CapiUnit


def generate_law(
    robot_name: str,
    law_name: str,
    out_dir: str | Path,
    real: str = "double",
    gains: Gains | None = None,
    dynamics: robot_models.Dynamics | None = None,
    force: bool = False,
    runtime_gains: bool = False,
) -> GeneratedLaw:
    """Emit the C API, CasADi unit, example loop and Makefile of one law into ``out_dir``.

    ``out_dir`` is an owned output directory (:mod:`studies.results.owned_output`): a non-empty directory
    rled did not create is refused unless ``force``, and no file rled did not write is replaced.
    ``runtime_gains``: the law's gains and nominal motor data are run-time inputs (a
    ``<prefix>_params`` struct whose defaults are ``gains``), prefix ``<robot>_<law>_runtime``;
    otherwise they are folded into the code (the firmware default, and ``generated/``).
    """
    target = check_target(out_dir, force)
    dyn = dynamics or robot_models.derive(robot_models.load_robot(robot_name))
    command = f"rled codegen --robot {dyn.robot.name} --law {law_name} --real {real}"
    with owned_output(target, command + (" --runtime-gains" if runtime_gains else ""), force) as staging:
        staged = _emit_law(dyn, law_name, staging, real, gains, runtime_gains)
    return _relocated(staged, staging, target)


def runtime_gains_law(dyn: robot_models.Dynamics, law_name: str, gains: Gains) -> tuple[ControlLaw, RuntimeParameters]:
    """The law of ``law_name`` with its gains and nominal motors as run-time inputs, and their C
    description with ``gains`` and the robot's nominal motors as the defaults."""
    from ...controllers.parametric import parametric_law

    parametric = parametric_law(dyn, law_name, boundary_layer=gains.epsilon is not None)
    defaults = parametric.defaults(dyn, gains)
    return parametric.law, RuntimeParameters(
        step=parametric.layout.entries,
        initial=parametric.initial.entries,
        defaults={k: tuple(v) for k, v in defaults.items()},
    )


def _emit_law(
    dyn: robot_models.Dynamics,
    law_name: str,
    out_dir: Path,
    real: str,
    gains: Gains | None,
    runtime_gains: bool = False,
) -> GeneratedLaw:
    robot = dyn.robot
    gains = gains or default_gains(robot)
    parameters, prefix = None, None
    if runtime_gains:
        law, parameters = runtime_gains_law(dyn, law_name, gains)
        prefix = f"{robot.name}_{law.name}_runtime"
    else:
        law = build_law(law_name, dyn, gains)
    q0 = np.zeros(robot.n)
    inertia = np.diag(np.array(dyn.M(q0)))
    # The example's stub plant is a decoupled motor + inertia per joint with the TRUE motors.
    plant = StubPlant.from_motors(robot.actuators, inertia, substeps=EXAMPLE_SUBSTEPS, q0=0.05)
    unit = emit_capi(
        law, out_dir, real=real, plant=plant, dt=CONTROL_PERIOD, steps=2000, prefix=prefix, parameters=parameters
    )
    log.info("generated %s %s (%s)", robot.name, law.name, real)
    return GeneratedLaw(robot=robot.name, law=law.name, real=real, unit=unit)


def _relocated(generated: GeneratedLaw, staging: Path, target: Path) -> GeneratedLaw:
    """``generated`` with its file paths moved from ``staging`` to ``target``."""

    def moved(path: Path) -> Path:
        return target / path.relative_to(staging)

    capi = generated.unit
    unit = dataclasses.replace(capi.unit, source=moved(capi.unit.source), header=moved(capi.unit.header))
    capi = dataclasses.replace(
        capi,
        unit=unit,
        header=moved(capi.header),
        source=moved(capi.source),
        example=moved(capi.example),
        makefile=moved(capi.makefile),
    )
    return dataclasses.replace(generated, unit=capi)


def generate_all(out_dir: str | Path = GENERATED_DIR, force: bool = False) -> list[GeneratedLaw]:
    """Regenerate the committed tree: the benchmark's three laws in double and float, and its README.

    The tree is an owned output directory (:mod:`studies.results.owned_output`): folders and files of the
    previous tree's manifest are replaced, anything else in ``out_dir`` is kept.
    """
    target = check_target(out_dir, force)
    dyn = robot_models.derive(robot_models.load_robot(BENCHMARK_ROBOT))
    with owned_output(target, "rled codegen --all", force) as staging:
        results = []
        for law in BENCHMARK_LAWS:
            for real in REALS:
                name = f"{BENCHMARK_ROBOT}_{law}_{real}"
                results.append(_emit_law(dyn, law, staging / name, real, None))
        (staging / "README.md").write_text(_readme(results))
    return [_relocated(r, staging, target) for r in results]


def _readme(results: list[GeneratedLaw]) -> str:
    rows = "\n".join(
        f"| `{r.unit.out_dir.name}/` | {r.law} | {r.real} | `{r.unit.prefix}.h` | {r.unit.nxc} |" for r in results
    )
    return f"""# generated/ — embedded C of the benchmark controllers

Do not edit: every file here is produced by `rled codegen --all` (which calls
`rled.studies.jobs.generate.generate_all`), and the test suite regenerates the tree and fails on any
difference. The controllers are the paper's laws for the two-link benchmark with the gains
of Section IV (`rled.controllers.Gains.paper()`) and the nominal motor data L0, R0, Ke0.

| folder | law | real | API header | controller state size |
|---|---|---|---|---|
{rows}

Each folder is self-contained, C99, with no dynamic allocation:

- `<prefix>.h` / `<prefix>.c`: the firmware API. `<prefix>_init(&state, q0, qd0)` sets the
  controller state (w(0) = 0, the gains' alpha_hat(0), delta_hat(0)); `<prefix>_step(&state,
  &meas, &ref, dt, u)` evaluates the law from measurements (q, dq, I) and the reference (qd and
  its first three derivatives), writes the voltages u and advances the controller state by
  explicit Euler over dt, as a digital implementation does.
- `<prefix>_casadi.h` / `<prefix>_casadi.c`: the CasADi-generated law and initial state, work
  sizes as compile-time constants.
- `example_main.c` and `Makefile`: a fixed-rate 1 kHz loop against a STUB plant (one decoupled
  DC motor and inertia per joint, with the robot's true motor constants), for checking that the
  code builds and runs on a host. `make` builds it with `-std=c99 -Wall -Wextra -Werror
  -pedantic` (float builds add `-Wdouble-promotion -Wfloat-conversion`), `make run` runs it.

To build for a target, compile `<prefix>.c` and `<prefix>_casadi.c` with your cross compiler and
link with the maths library; `casadi_real` is `double` or `float` as the folder name says.
"""
