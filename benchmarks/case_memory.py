"""Case 5: peak resident memory of a long compiled simulation, in a subprocess.

Two children of this process, each a fresh interpreter:

* ``baseline``: imports the toolkit (robot_models, controllers, codegen, studies) and derives the
  two-link robot;
* ``sim``: the same, then builds the full law and its closed loop, compiles (or loads from the
  run's cache) the simulator and runs ``steps`` steps at dt = 1e-6 s, logging every 1 ms.

Each child reads its own peak (``VmHWM`` in /proc/self/status and ``ru_maxrss`` of
RUSAGE_SELF) at every stage and prints them as JSON. The parent's RUSAGE_CHILDREN is not used:
it is the maximum over ALL children ever waited for, compilers included.

Run a child by hand: ``python -m benchmarks.case_memory sim 1000000``.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from .common import fmt, table

DT = 1e-6
LOG_DT = 1e-3


def _status() -> dict[str, int]:
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmHWM", "VmRSS"):
            out[key] = int(value.split()[0]) * 1024
    out["ru_maxrss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return out


def child(kind: str, steps: int) -> dict:
    """Body of a child process (see the module docstring)."""
    stages = {"start": _status()}
    t0 = time.perf_counter()
    import numpy as np

    import rled.codegen.simulator
    import rled.studies.simulate.run  # noqa: F401 - measured: the import cost of the simulation stack
    from rled import controllers, robot_models

    stages["imported"] = _status()
    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    stages["derived"] = _status()
    result: dict = {"kind": kind, "stages": stages}
    if kind == "sim":
        from rled.codegen.simulator import compile_simulator
        from rled.studies.simulate.law_simulator import problem_of

        law = controllers.full(dyn, controllers.Gains.paper())
        loop = controllers.closed_loop(dyn, law, controllers.paper_reference())
        sim = compile_simulator(problem_of(loop), name="bench_two_link_benchmark_full_sim")
        stages["compiled"] = _status()
        x0 = loop.initial_state(np.deg2rad([-30.0, -70.0]))
        res = sim.run(x0, horizon=steps * DT, dt=DT, log_dt=LOG_DT, mode="continuous", progress=False)
        stages["simulated"] = _status()
        result.update(
            steps=res.steps,
            rows=int(res.t.size),
            log_bytes=int(res.x.nbytes + res.y.nbytes + res.t.nbytes),
            ns_per_step=res.ns_per_step,
            sim_wall_s=res.wall_s,
            simulator_cached=sim.cached,
            x_final_finite=bool(np.all(np.isfinite(res.x_final))),
        )
    result["wall_s"] = time.perf_counter() - t0
    return result


def _spawn(kind: str, steps: int) -> dict:
    repo = Path(__file__).resolve().parent.parent
    cmd = [sys.executable, "-m", "benchmarks.case_memory", kind, str(steps)]
    proc = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, env=dict(os.environ))
    if proc.returncode != 0:
        raise RuntimeError(f"memory child {kind} failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(ctx, done: dict) -> dict:
    steps = ctx.settings.memory_steps
    baseline = _spawn("baseline", 0)
    sim = _spawn("sim", steps)
    peak = sim["stages"]["simulated"]["VmHWM"]
    base = baseline["stages"]["derived"]["VmHWM"]
    return {
        "dt": DT,
        "log_dt": LOG_DT,
        "steps": steps,
        "baseline": baseline,
        "sim": sim,
        "peak_bytes": peak,
        "baseline_peak_bytes": base,
        "excess_bytes": peak - base,
    }


def report(res: dict) -> str:
    mib = 1024.0**2
    rows = []
    for label, r in (("baseline (import + derive)", res["baseline"]), ("simulation", res["sim"])):
        for stage, s in r["stages"].items():
            rows.append([label, stage, fmt(s["VmRSS"] / mib), fmt(s["VmHWM"] / mib), fmt(s["ru_maxrss"] / mib)])
    t = table(["process", "stage", "VmRSS MiB", "VmHWM (peak) MiB", "ru_maxrss MiB"], rows)
    s = res["sim"]
    head = (
        f"Two-link full law, {res['steps']:,} steps at dt = {res['dt']:g} s ({res['steps'] * res['dt']:g} s), "
        f"log every {res['log_dt'] * 1e3:g} ms: {s['rows']:,} rows, {s['log_bytes'] / mib:.1f} MiB of log; "
        f"{fmt(s['ns_per_step'])} ns/step, simulator from cache: {s['simulator_cached']}."
    )
    foot = (
        f"Peak of the simulation process {fmt(res['peak_bytes'] / mib)} MiB, baseline "
        f"{fmt(res['baseline_peak_bytes'] / mib)} MiB, difference {fmt(res['excess_bytes'] / mib)} MiB. "
        "VmHWM is each process's own peak. ru_maxrss is shown for completeness only: on Linux a "
        "child's ru_maxrss starts at the peak of the process that forked it (the kernel carries it "
        "across exec), so here it reports the benchmark parent's size, not the child's."
    )
    return "\n\n".join([head, t, foot])


if __name__ == "__main__":
    kind = sys.argv[1]
    n_steps = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    if kind not in ("baseline", "sim"):
        raise SystemExit("usage: python -m benchmarks.case_memory baseline|sim [steps]")
    print(json.dumps(child(kind, n_steps)))
