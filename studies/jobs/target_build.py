"""A law's firmware for a microcontroller target, measured on the states of a scenario."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ... import robot_models
from ...codegen.mcu import Emulator, build_elf, emit_firmware, get_target, report_table, resource_report
from ...codegen.mcu.resources import measure_steps, write_report
from ...controllers import build_law
from ...controllers.modes import Mode
from ..scenario.model import Scenario
from ..simulate.run import run_scenario
from .generate import CONTROL_PERIOD

log = logging.getLogger(__name__)

MAX_SAMPLES = 500
"""States of the scenario at which the emulated step is measured (evenly spread)."""


@dataclass(frozen=True)
class TargetBuild:
    """A law built for a target and its resource report."""

    report: dict
    table: str
    out_dir: Path


def scenario_samples(
    scenario: Scenario, law_name: str, dynamics: robot_models.Dynamics, max_samples: int = MAX_SAMPLES
) -> list[list[np.ndarray]]:
    """(q, dq, I, qd, dqd, ddqd, dddqd, xc) at up to ``max_samples`` logged instants of the
    host's sampled-mode simulation of ``scenario`` with ``law_name``."""
    run = run_scenario(scenario.only(law_name), dynamics=dynamics, progress=False).runs[law_name]
    x, t = run.result.x, run.result.t
    picks = np.unique(np.linspace(0, len(t) - 1, min(max_samples, len(t))).astype(int))
    samples = []
    for k in picks:
        ref = run.loop.reference(float(t[k]))
        parts = run.loop.split(x[k])
        samples.append([parts["q"], parts["dq"], parts["I"], *ref, x[k, run.loop.layout.controller]])
    return samples


def build_for_target(
    robot_name: str,
    law_name: str,
    target: str,
    out_dir: str | Path,
    scenario: Scenario,
    real: str = "float",
    dynamics: robot_models.Dynamics | None = None,
) -> TargetBuild:
    """Emit, cross-build and emulate ``law_name`` on ``target``; write ``target-report.json``.

    ``dynamics``: the robot, already derived (derived here from ``robot_name`` when omitted).
    """
    get_target(target).check_emulated(real)  # refused before the build (the emulator measures the image)
    dyn = dynamics or robot_models.derive(robot_models.load_robot(robot_name))
    gains = scenario.gains
    law = build_law(law_name, dyn, gains)
    fw = emit_firmware(law, out_dir, target, real=real)
    build = build_elf(fw)
    sampled = scenario.replace(mode=Mode.SAMPLED, sample_dt=CONTROL_PERIOD, gains=gains)
    samples = scenario_samples(sampled, law_name, dyn)
    emulator = Emulator(build)
    qd0 = sampled.build_reference(dyn.n)(0.0)[0]
    counts, stacks, failures = measure_steps(emulator, samples, CONTROL_PERIOD, np.asarray(sampled.q0), qd0)
    if failures:
        raise RuntimeError(f"{failures} of {len(samples)} emulated steps returned an error code")
    source = f"{len(samples)} states of the host's sampled-mode run ({sampled.horizon:g} s, Ts {CONTROL_PERIOD:g} s)"
    report = resource_report(build, law.name, counts, stacks, samples_from=source)
    write_report(out_dir, report)
    return TargetBuild(report=report, table=report_table(report), out_dir=Path(out_dir))
