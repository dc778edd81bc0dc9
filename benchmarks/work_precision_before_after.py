"""Case 11's before/after: the boundary-layer law's adaptive scheme on the driver of another git
revision (default: main's b210856, before issue 21's work) and on this tree's, in one process,
interleaved, with cvodes SX as the common yardstick.

``python -m benchmarks.work_precision_before_after [--ref REV] [--rounds N]`` builds the two
simulator libraries from the same closed loop (only ``templates/sim_driver.c`` and the Rosenbrock
table differ; before: ROS34PW2, main's default; after: this tree's default, Rodas5P; the old driver reads the first four entries of ``tol`` and ``adapt``, which this
tree's Python passes unchanged), runs both at rtol 1e-3 ... 1e-8 and cvodes SX at 1e-4 ... 1e-10,
and prints CPU time of the calling thread and max |q - q_ref| against cvodes SX at 1e-11.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from . import case_work_precision as wp
from .common import Context, Settings


def _old_simulator(loop, ref: str):
    from rled.codegen import schemes, simulator
    from rled.studies.simulate.law_simulator import problem_of

    root = Path(__file__).resolve().parents[1]
    text = subprocess.run(
        ["git", "-C", str(root), "show", f"{ref}:codegen/templates/sim_driver.c"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    tmp = Path(tempfile.mkdtemp(prefix="rled-before-"))
    (tmp / "sim_driver.c").write_text(text)
    abi = int(text.split("#define RLED_SIM_ABI_VERSION ")[1].split()[0])
    saved = simulator.TEMPLATE, simulator.ABI_VERSION, simulator.rosenbrock_c_table
    old_lines = ("rled_sim_w_reuse", "rled_step_")  # what the old driver does not read (-Werror: unused)
    table = "\n".join(
        line for line in schemes.rosenbrock_c_table().splitlines() if not any(k in line for k in old_lines)
    )
    simulator.TEMPLATE, simulator.ABI_VERSION = tmp / "sim_driver.c", abi
    simulator.rosenbrock_c_table = lambda method=None: table
    try:
        return simulator.compile_simulator(
            problem_of(loop, "implicit", "adaptive", method="ros34pw2"), name="wp_bl_adaptive_before"
        )
    finally:
        simulator.TEMPLATE, simulator.ABI_VERSION, simulator.rosenbrock_c_table = saved


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.work_precision_before_after")
    parser.add_argument("--ref", default="b210856")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    from rled.codegen import simulator

    ctx = Context(Settings.create(True, Path(tempfile.mkdtemp(prefix="rled-wp-"))))
    horizon = 10.0
    loop, _ = wp._loop(ctx, wp.ROBOT, "full", epsilon=wp.EPSILON)
    x0 = loop.initial_state(wp._Q0[2])
    grid = np.arange(0.0, horizon + 1e-12, wp.LOG_DT)
    before = _old_simulator(loop, args.ref)
    after = wp._compiled(loop, "adaptive", "wp_bl_adaptive")
    ref = np.asarray(wp._cvodes(loop, "SX", grid, wp.REFERENCE_TOL)(x0=x0)["xf"]).T
    runs = {}
    for tol in wp._tols(1e-3, 1e-8, 1):
        for label, sim in (("before", before), ("after", after)):
            runs[(label, tol)] = lambda sim=sim, tol=tol: (
                sim.run(x0, horizon=horizon, dt=wp.LOG_DT, log_dt=wp.LOG_DT, rtol=tol, progress=False).x
            )
    for tol in wp._tols(1e-4, 1e-10, 1):
        integ = wp._cvodes(loop, "SX", grid, tol)
        runs[("cvodes SX", tol)] = lambda integ=integ: np.asarray(integ(x0=x0)["xf"]).T
    cpu: dict = {k: [] for k in runs}
    err: dict = {}
    assert simulator.ADAPTIVE_OPTIONS["controller"] == "elementary"
    for _ in range(args.rounds):
        for key, call in runs.items():
            x, seconds = wp._cpu(call)
            cpu[key].append(seconds)
            err[key] = float(np.rad2deg(np.abs(x[:, : loop.n] - ref[:, : loop.n]).max()))
    print(f"| run | tolerance | CPU [s] (median of {args.rounds}) | max \\|q - q_ref\\| [deg] |")
    print("|---|---|---|---|")
    for key in runs:
        print(f"| {key[0]} | {key[1]:g} | {statistics.median(cpu[key]):.4f} | {err[key]:.2e} |")
    for tol in wp._tols(1e-3, 1e-8, 1):
        b, a = statistics.median(cpu[("before", tol)]), statistics.median(cpu[("after", tol)])
        eb, ea = err[("before", tol)], err[("after", tol)]
        print(f"rtol {tol:g}: after / before CPU {a / b:.3f}; error before {eb:.2e}, after {ea:.2e} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
