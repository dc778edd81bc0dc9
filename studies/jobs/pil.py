"""Processor-in-the-loop: the cross-compiled controller, emulated, closing the loop with the
host's plant simulation at each sample.

Each sample k at t_k = k Ts: the plant state (q, dq, I) is rounded to the controller's real
type and written with the reference at t_k into the image's mailbox, the emulated
``<prefix>_step`` returns u (its instructions counted), and the host integrates the plant over
[t_k, t_k + Ts] with u held, by the compiled simulator's sampled mode (RK4 at the scenario's
dt, on the plant with run-time parameters that every host run integrates,
``controllers.parametric``; the "controller" of that run is the hold u' = 0). The same loop with the host build of the same float C in place of the
emulator gives the host's sampled-mode simulation with the float controller.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import cast

import casadi as ca
import numpy as np

from ... import robot_models
from ...codegen.mcu import Emulator, HostReference, build_elf, emit_firmware
from ...codegen.sim_problem import ClosedLoopProblem
from ...codegen.simulator import CompiledSimulator, SimulationResult, compile_simulator
from ...controllers import ClosedLoop, build_law, closed_loop
from ...controllers.laws import law_spec
from ...controllers.modes import Mode
from ...controllers.parametric import ParameterSet, parametric_closed_loop, structural_zeros
from ..scenario.model import Scenario
from ..simulate.run import LawRun
from .bounds import DEFAULT_MAX_STEPS, check_pil_size

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class PilRun:
    """A closed loop with the controller of one backend, and its per-step instruction counts."""

    run: LawRun
    instructions: np.ndarray | None


def hold_simulator(
    dynamics: robot_models.Dynamics, law_name: str, scenario: Scenario, name: str
) -> tuple[CompiledSimulator, np.ndarray]:
    """The plant with a held voltage (sampled mode, controller (t, xp, u, p) -> (u, 0)) on the plant
    with run-time parameters, and the run's parameters p: the robot's true motors and inertias."""
    n = dynamics.n
    boundary_layer = scenario.gains.epsilon is not None
    parametric = parametric_closed_loop(
        dynamics, law_name, scenario.build_reference(n), boundary_layer, fixed_zeros=structural_zeros(dynamics)
    )
    size = parametric.layout.size
    t, xp, held, p = ca.SX.sym("t"), ca.SX.sym("xp", 3 * n), ca.SX.sym("u", n), ca.SX.sym("p", size)
    hold = ca.Function("hold", [t, xp, held, p], [held, ca.SX.zeros(n)], ["t", "xp", "xc", "p"], ["u", "dxc"])
    problem = ClosedLoopProblem(plant=parametric.loop.plant, controller=hold, parameters=size)
    values = ParameterSet.of(dynamics, scenario.gains).vector(
        parametric.layout, switches=law_spec(law_name).switches, mode=Mode.SAMPLED
    )
    return compile_simulator(problem, name=name), values


def run_loop(
    controller,
    loop: ClosedLoop,
    scenario: Scenario,
    simulator: CompiledSimulator,
    real: str,
    label: str,
    parameters: np.ndarray | None = None,
) -> PilRun:
    """Close ``loop``'s plant with ``controller`` (an Emulator or a HostReference) every sample;
    ``simulator`` integrates the plant with the held voltage (``parameters``: its run-time p)."""
    if scenario.sample_dt is None:  # float(None) would raise TypeError too
        raise TypeError("the PIL loop runs the sampled mode: the scenario needs sample_dt")
    n, ts = loop.n, float(scenario.sample_dt)
    samples = int(round(scenario.horizon / ts))
    dtype = np.float32 if real == "float" else np.float64
    x0 = loop.initial_state(np.asarray(scenario.q0), scenario.dq0, scenario.I0)
    rows = loop.layout
    xp = x0[rows.plant].copy()
    qd0 = loop.reference(0.0)[0]
    rc = controller.init(xp[rows.q], qd0)
    rc = rc[0] if isinstance(rc, tuple) else rc
    if rc != 0:
        raise RuntimeError(f"{label}: controller init returned {rc}")
    ts_rows, xs, ys, counts = [], [], [], []
    start = time.perf_counter()
    for k in range(samples + 1):  # the last sample only logs the state at t = horizon, like the host's log
        t = k * ts
        ref = loop.reference(t)
        meas = [v.astype(dtype) for v in rows.plant_parts(xp)]
        out = controller.step(*meas, *ref, ts)
        rc, u = out[0], out[1]
        if rc != 0:
            raise RuntimeError(f"{label}: controller step {k} at t={t:g} s returned {rc}")
        if len(out) > 2:
            counts.append(out[2].instructions)
        diag = controller.diagnostics() if hasattr(controller, "diagnostics") else None
        xc = controller.xc()
        ts_rows.append(t)
        xs.append(np.concatenate([xp, xc]))
        y_id = diag["Id"] if diag else np.full(n, np.nan)
        y_it = diag["Itilde"] if diag else np.full(n, np.nan)
        y_did = diag["dId"] if diag else np.full(n, np.nan)
        ys.append(np.concatenate([u, y_id, y_it, y_did, ref[0], ref[1]]).astype(float))
        if k == samples:
            break
        res = simulator.run(
            np.concatenate([xp, u.astype(float)]),
            horizon=ts,
            dt=cast(float, scenario.dt),  # set by Scenario.__post_init__
            t0=t,
            log_dt=ts,
            mode=Mode.SAMPLED,
            sample_dt=ts,
            bound=scenario.bound,
            progress=False,
            chunks=1,
            parameters=parameters,
        )
        xp = res.x_final[rows.plant].copy()
    wall = time.perf_counter() - start
    result = SimulationResult(
        t=np.array(ts_rows),
        x=np.array(xs, dtype=float),
        y=np.array(ys),
        x_final=np.array(xs[-1]),
        t_final=samples * ts,
        steps=samples,
        dt=cast(float, scenario.dt),  # set by Scenario.__post_init__
        log_dt=ts,
        sample_dt=ts,
        mode=Mode.SAMPLED,
        wall_s=wall,
    )
    return PilRun(
        run=LawRun(law=label, loop=loop, result=result, build_seconds=0.0),
        instructions=np.array(counts) if counts else None,
    )


def pil(
    robot_name: str,
    law_name: str,
    target: str,
    scenario: Scenario,
    out_dir,
    dynamics: robot_models.Dynamics | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> dict[str, PilRun]:
    """The emulated (``pil``) and host float (``host_float``) loops of ``law_name`` on ``scenario``."""
    check_pil_size(scenario.horizon, scenario.sample_dt, max_steps)
    dyn = dynamics or robot_models.derive(robot_models.load_robot(robot_name))
    gains = scenario.gains
    law = build_law(law_name, dyn, gains)
    loop = closed_loop(dyn, law, scenario.build_reference(dyn.n))
    fw = emit_firmware(law, out_dir, target, real="float")
    emulator = Emulator(build_elf(fw))
    host = HostReference(fw)
    simulator, parameters = hold_simulator(dyn, law_name, scenario, name=f"{dyn.robot_name}_plant_hold_sim")
    return {
        "pil": run_loop(emulator, loop, scenario, simulator, "float", f"{law_name}_pil", parameters),
        "host_float": run_loop(host, loop, scenario, simulator, "float", f"{law_name}_host_float", parameters),
    }


def write_pil_outputs(
    out_dir, scenario: Scenario, runs: dict[str, PilRun], double_run: LawRun, dynamics: robot_models.Dynamics, target
) -> dict:
    """metrics.json, report.md, the tracking figure, the instruction histogram; returns the metrics."""
    import json
    from pathlib import Path

    import matplotlib.pyplot as plt

    from ...codegen.mcu import CYCLE_MODEL
    from ...codegen.mcu.resources import write_output
    from ..results.figures import tracking_figure
    from ..results.metrics import law_metrics, window_label, windows
    from ..simulate.run import ScenarioRun

    out = Path(out_dir)
    all_runs = {"pil": runs["pil"].run, "host_float": runs["host_float"].run, "host_double": double_run}
    metrics = {
        "scenario": scenario.as_dict(),
        "target": target.name,
        "laws": {k: law_metrics(r, scenario.horizon) for k, r in all_runs.items()},
    }
    counts = runs["pil"].instructions
    if counts is None:  # no controller sample within the horizon (counts.min() raised AttributeError)
        raise ValueError("the PIL run has no instruction counts: the horizon holds no controller sample")
    if scenario.sample_dt is None:  # float(None) would raise TypeError too
        raise TypeError("the PIL outputs need the scenario's sample_dt (the sampled mode)")
    rate = 1.0 / float(scenario.sample_dt)
    metrics["instructions_per_step"] = {
        "min": int(counts.min()),
        "median": float(np.median(counts)),
        "max": int(counts.max()),
        "steps": int(counts.size),
    }
    metrics["cpu_load"] = {
        "clock_hz": target.clock_hz,
        "rate_hz": rate,
        "cycle_model": CYCLE_MODEL,
        "median": float(np.median(counts)) * rate / target.clock_hz,
        "max": float(counts.max()) * rate / target.clock_hz,
    }
    label = window_label(windows(scenario.horizon)[1])
    diffs = {}
    for a, b in (("pil", "host_float"), ("pil", "host_double"), ("host_float", "host_double")):
        ma, mb = metrics["laws"][a], metrics["laws"][b]
        diffs[f"{a}-{b}"] = max(
            float(np.abs(np.subtract(ma[key][w], mb[key][w])).max())
            for key in ("max_abs_error_deg", "rms_error_deg")
            for w in ma[key]
        )
    metrics["window_metric_differences_deg"] = diffs
    write_output(out, "metrics.json", json.dumps(metrics, indent=2) + "\n")
    scenario_run = ScenarioRun(scenario=scenario, dynamics=dynamics, runs=all_runs, wall_s=0.0)
    figure = tracking_figure(scenario_run, out)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.hist(counts, bins=40)
    ax.set_xlabel("instructions per controller step")
    ax.set_ylabel("steps")
    ax.set_title(f"{target.name}: {counts.size} emulated steps")
    fig.tight_layout()
    hist = out / "instructions_histogram.png"
    fig.savefig(hist, dpi=100)
    plt.close(fig)
    rows = "\n".join(
        f"| {k} | {', '.join(f'{v:.5f}' for v in m['max_abs_error_deg'][label])} | "
        f"{', '.join(f'{v:.5f}' for v in m['rms_error_deg'][label])} |"
        for k, m in metrics["laws"].items()
    )
    load = metrics["cpu_load"]
    text = (
        f"""# Processor-in-the-loop: {dynamics.robot_name}, {runs["pil"].run.law}, {target.name}

- controller: the cross-compiled float image, emulated instruction by instruction (Unicorn), every
  {scenario.sample_dt:g} s for {scenario.horizon:g} s; plant: the host's RK4 at dt = {scenario.dt:g} s with u held.
- `pil`: emulated image; `host_float`: the same float C built for the host (sine and cosine by the unit's own
  `rled_sincosf`, no libm `sinf`/`cosf`, so both compute the same bits); `host_double`: `rled simulate --sampled`
  with the double controller.

| run | max abs err {label} s [deg] | RMS err {label} s [deg] |
|---|---|---|
{rows}

Largest difference of the window metrics [deg]: """
        + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items())
        + f"""

Instructions per step: min {metrics["instructions_per_step"]["min"]}, median {metrics["instructions_per_step"]["median"]:g},
max {metrics["instructions_per_step"]["max"]}. Estimated CPU load at {target.clock_hz / 1e6:g} MHz and {rate:g} Hz:
{100 * load["median"]:.2f} % (median), {100 * load["max"]:.2f} % (max), with {CYCLE_MODEL}.

![tracking]({figure.name})
![instructions]({hist.name})
"""
    )
    write_output(out, "report.md", text)
    return metrics
