"""A load-mass sweep two ways, side by side: recompile per sample against one parametric library.

``python -m benchmarks.case_parametric [--old N] [--new N] [--horizon S] [--law NAME]``

(a) the constant-folded path (``rled.studies.simulate.run.folded_simulators`` of the scenario with
``robot_overrides={"load_mass": m}``, the robot derived again, then ``run_scenario``; what every run took
before the numbers became driver inputs): every sample is a new C source, generated and compiled,
then simulated; (b) ``rled.studies.simulate.parametric_simulator``, what every host run takes now:
one build, then per sample a ``ParameterSet`` (``sim.parameters(load_mass=m)``) and a run. Both
in this process on a fresh temporary ``RLED_CACHE_DIR`` (cold), samples interleaved. Reported:
median (min-max) wall per sample, the part of it that is the simulation (``wall_s`` of the C
loop), and the per-step cost of the two libraries on the same sample.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

import numpy as np

from .common import fmt, summary


def _range(samples: list[float]) -> str:
    s = summary(samples)
    return f"{fmt(s['median'])} ({fmt(s['min'])}–{fmt(s['max'])})"


def run(old: int, new: int, horizon: float, law: str) -> dict[str, object]:
    from rled import robot_models
    from rled.studies.scenario.model import paper_scenario
    from rled.studies.simulate.parametric_simulator import ParametricSimulator
    from rled.studies.simulate.run import folded_simulators, run_scenario

    dynamics = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    scenario = paper_scenario(horizon=horizon, laws=(law,))
    masses = np.linspace(0.0, 60.0, max(old, new))
    t0 = time.perf_counter()
    sim = ParametricSimulator.build(scenario, law, dynamics)
    first_build = time.perf_counter() - t0
    old_wall, old_sim, new_wall, new_sim, new_params = [], [], [], [], []
    max_dev = 0.0
    for k, mass in enumerate(masses):
        if k < old:
            t0 = time.perf_counter()
            sample = scenario.replace(robot_overrides={"load_mass": float(mass)})
            robot = robot_models.derive(robot_models.load_robot(sample.robot, **dict(sample.robot_overrides)))
            folded = run_scenario(sample, robot, simulators=folded_simulators(sample, robot)).runs[law].result
            old_wall.append(time.perf_counter() - t0)
            old_sim.append(folded.wall_s)
        if k < new:
            t0 = time.perf_counter()
            params = sim.parameters(load_mass=float(mass))
            t1 = time.perf_counter()
            result = sim.run(params)
            new_wall.append(time.perf_counter() - t0)
            new_params.append(t1 - t0)
            new_sim.append(result.wall_s)
            if k < old:
                x = result.x
                scale = np.maximum(np.max(np.abs(folded.x), axis=0), 1e-300)
                max_dev = max(max_dev, float(np.max(np.abs(x - folded.x) / scale)))
    steps = result.steps
    return {
        "law": law,
        "horizon": horizon,
        "steps": steps,
        "old_samples": old,
        "new_samples": new,
        "first_build_s": first_build,
        "old_wall": old_wall,
        "old_sim": old_sim,
        "new_wall": new_wall,
        "new_sim": new_sim,
        "new_params": new_params,
        "max_rel_dev": max_dev,
        "speedup": summary(old_wall)["median"] / summary(new_wall)["median"],
        "per_step_ratio": summary(new_sim)["median"] / summary(old_sim)["median"],
    }


def report(r: dict[str, object]) -> str:
    steps = r["steps"]
    lines = [
        f"law {r['law']}, {r['horizon']} s at {steps} steps per sample; machine {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores",
        "",
        "| path | samples | wall per sample [s] | of it: C loop [s] | ns/step of the loop |",
        "|---|---|---|---|---|",
        f"| recompile per sample (constant-folded) | {r['old_samples']} | {_range(r['old_wall'])} | "
        f"{_range(r['old_sim'])} | {fmt(summary(r['old_sim'])['median'] / steps * 1e9)} |",
        f"| parametric library, built once | {r['new_samples']} | {_range(r['new_wall'])} | "
        f"{_range(r['new_sim'])} | {fmt(summary(r['new_sim'])['median'] / steps * 1e9)} |",
        "",
        f"first (cold) build of the parametric library: {fmt(r['first_build_s'])} s; "
        f"making a ParameterSet: {_range(r['new_params'])} s per sample",
        f"wall per sample, recompile / parametric: {fmt(r['speedup'])}x; "
        f"per-step cost of the parametric loop / constant-folded: {fmt(r['per_step_ratio'])}x",
        f"largest relative deviation of the trajectories on the shared samples: {r['max_rel_dev']:.3g}",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=int, default=4, help="samples of the recompiling path")
    parser.add_argument("--new", type=int, default=20, help="samples of the parametric path")
    parser.add_argument("--horizon", type=float, default=1.0, help="simulated seconds per sample")
    parser.add_argument("--law", default="full")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="rled_bench_parametric_") as cache:
        os.environ["RLED_CACHE_DIR"] = cache
        print(report(run(args.old, args.new, args.horizon, args.law)))


if __name__ == "__main__":
    main()
