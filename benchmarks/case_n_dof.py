"""Case 8: the n-DoF simulators (ur5, panda, full law): build cost, run cost and the step.

Per robot and scheme, in one process: generate + compile cold (wall, and the compiler's CPU
seconds from ``getrusage(RUSAGE_CHILDREN)``, which the load of other processes inflates far
less than the wall time), the C source size, the CasADi instructions per step with and
without common-subexpression elimination, and the run cost (µs/step, wall per simulated
second) at the scheme's default step. The exponential build is also compiled in one compiler
process (``RLED_BUILD_JOBS=1``) to show what the parallel translation units buy. The step:
the exponential scheme at its default step (and at 5e-5 s) against RK4 at dt = 5e-6 s over a
short horizon, max |q - q_RK4| and |I - I_RK4| on the log grid.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from rled.codegen.schemes import Scheme

from .common import Context, fmt, table

ROBOTS = ("ur5", "panda")
REFERENCE_DT = 5e-6


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _instructions(problem, cse: bool) -> int:
    """CasADi instructions of one continuous step (hold, linear, four rhs), as compiled (with
    common-subexpression elimination) or as the problem's functions stand."""
    functions = problem.c_functions() if cse else {r: getattr(problem, r) for r in ("rhs", "hold", "linear")}
    weight = {"rhs": 4, "hold": 1, "linear": 1}  # calls per continuous step
    return sum(weight[r] * f.n_instructions() for r, f in functions.items() if r in weight and f is not None)


def _build(problem, name: str, work: Path, jobs: int | None = None):
    from rled.codegen.simulator import compile_simulator

    previous = os.environ.get("RLED_BUILD_JOBS")
    if jobs is not None:
        os.environ["RLED_BUILD_JOBS"] = str(jobs)
    try:
        cpu0, t0 = _children_cpu(), time.perf_counter()
        sim = compile_simulator(problem, name=name, cache_dir=Path(tempfile.mkdtemp(prefix="ndof-", dir=work)))
        wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    finally:
        if jobs is not None:
            if previous is None:
                os.environ.pop("RLED_BUILD_JOBS", None)
            else:
                os.environ["RLED_BUILD_JOBS"] = previous
    source = sum(p.stat().st_size for p in sim.library.parent.glob("*.c"))
    return sim, {"build_s": wall, "compiler_cpu_s": cpu, "source_bytes": source}


def _robot(ctx: Context, robot: str, horizon: float, check_horizon: float, schemes: tuple[str, ...]) -> dict:
    from rled import controllers
    from rled.studies.scenario.model import default_dt, default_scenario
    from rled.studies.simulate.law_simulator import problem_of

    t0 = time.perf_counter()
    dyn = ctx.dynamics(robot)
    scenario = default_scenario(dyn.robot)
    loop = controllers.closed_loop(
        dyn, controllers.build_law("full", dyn, scenario.gains), scenario.build_reference(dyn.n)
    )
    x0 = loop.initial_state(np.asarray(scenario.q0))
    out: dict = {"derive_and_law_s": time.perf_counter() - t0, "schemes": {}}
    sims = {}
    for scheme in schemes:
        problem = problem_of(loop, "implicit", scheme)
        sim, row = _build(problem, f"ndof_{robot}_{scheme}", ctx.settings.work_dir)
        if scheme == Scheme.EXPONENTIAL:
            _, serial = _build(problem, f"ndof_{robot}_{scheme}_serial", ctx.settings.work_dir, jobs=1)
            row["build_s_one_process"], row["compiler_cpu_s_one_process"] = serial["build_s"], serial["compiler_cpu_s"]
        row["instructions_per_step"] = _instructions(problem, cse=True)
        row["instructions_per_step_without_cse"] = _instructions(problem, cse=False)
        dt = default_dt(scheme, None, robot)
        run = sim.run(x0, horizon=horizon, dt=dt, log_dt=1e-3, progress=False)
        row.update(dt=dt, us_per_step=run.ns_per_step * 1e-3, wall_per_simulated_s=run.wall_s / horizon)
        out["schemes"][scheme] = row
        sims[scheme] = sim
    if Scheme.RK4 in sims:
        n = dyn.n
        ref = sims["rk4"].run(x0, horizon=check_horizon, dt=REFERENCE_DT, log_dt=1e-3, progress=False)
        checks = {}
        for dt in sorted({default_dt("exponential", None, robot), 5e-5, 1e-4, 2e-4}):
            got = sims["exponential"].run(x0, horizon=check_horizon, dt=dt, log_dt=1e-3, progress=False)
            checks[f"{dt:g}"] = {
                "max_q_deg": float(np.rad2deg(np.abs(got.x[:, :n] - ref.x[:, :n]).max())),
                "max_I_A": float(np.abs(got.x[:, 2 * n : 3 * n] - ref.x[:, 2 * n : 3 * n]).max()),
            }
        out["step_check"] = {"horizon_s": check_horizon, "reference": f"rk4 {REFERENCE_DT:g}", "exponential": checks}
    return out


def run(ctx: Context, results: dict | None = None) -> dict:
    st = ctx.settings
    schemes = ("exponential",) if st.quick else ("exponential", "rk4")
    horizon = 0.2 if st.quick else 1.0
    return {"horizon_s": horizon, "robots": {r: _robot(ctx, r, horizon, 0.2, schemes) for r in ROBOTS}}


def report(res: dict) -> str:
    rows, checks = [], []
    for robot, r in res["robots"].items():
        for scheme, v in r["schemes"].items():
            one = v.get("build_s_one_process")
            rows.append(
                [
                    f"{robot} {scheme}",
                    f"{v['dt']:g}",
                    fmt(v["build_s"], 3),
                    fmt(v["compiler_cpu_s"], 3),
                    "" if one is None else fmt(one, 3),
                    f"{v['source_bytes'] / 1e6:.2f}",
                    f"{v['instructions_per_step']:,} ({v['instructions_per_step_without_cse']:,})",
                    fmt(v["us_per_step"], 3),
                    fmt(v["wall_per_simulated_s"], 3),
                ]
            )
        for dt, c in r.get("step_check", {}).get("exponential", {}).items():
            checks.append([robot, dt, fmt(c["max_q_deg"], 2), fmt(c["max_I_A"], 2)])
    t1 = table(
        [
            "robot, scheme",
            "dt [s]",
            "generate + compile cold [s]",
            "compiler CPU [s]",
            "same, one compiler process [s]",
            "source [MB]",
            "instructions/step (no CSE)",
            "µs/step",
            f"wall per simulated s [s] ({res['horizon_s']:g} s run)",
        ],
        rows,
    )
    parts = [t1]
    if checks:
        t2 = table(
            ["robot", "exponential dt [s]", f"max |q - q_RK4 {REFERENCE_DT:g}| [deg]", "max |I - I_RK4| [A]"], checks
        )
        parts += ["Step check over 0.2 s against RK4 at 5e-6 s:", t2]
    return "\n\n".join(parts)


def targets(res: dict) -> list[dict]:
    out = []
    panda = res["robots"].get("panda", {}).get("schemes", {}).get("exponential")
    if panda:
        out.append(
            {
                "target": "panda full law: generate + compile cold < 30 s",
                "goal": 30.0,
                "value": panda["build_s"],
                "met": panda["build_s"] < 30.0,
                "detail": f"{panda['source_bytes']:,} bytes of C, compiler CPU {panda['compiler_cpu_s']:.1f} s",
            }
        )
        out.append(
            {
                "target": "panda full law: ≤ 0.5 s wall per simulated s",
                "goal": 0.5,
                "value": panda["wall_per_simulated_s"],
                "met": panda["wall_per_simulated_s"] <= 0.5,
                "detail": f"{panda['us_per_step']:.1f} µs/step at dt {panda['dt']:g}",
            }
        )
    return out
