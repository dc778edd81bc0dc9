"""The cost of a step with run-time parameters against the constant-folded step, side by side.

``python -m benchmarks.parametric_step [--rounds N] [--json FILE] [--robots two_link_benchmark ur5]``

For each robot and law, the constant-folded library (every number in the C, the firmware's form)
and the library with run-time parameters (``studies.simulate.parametric_simulator``, the one every
host run takes) are built, then run alternately ``--rounds`` times on the same scenario with the
paper's numbers. Reported per pair: the C loop's own time per run (``SimulationResult.wall_s``,
the time inside the driver's calls) as min and median over the rounds, their ratio
parametric / folded (of the minima, of the medians, and the median of each round's ratio), the number of steps and substeps, and the largest deviation of the two
trajectories relative to each state's largest magnitude over the run. Written so that it runs on
an older checkout too (before the parameters became driver inputs they were state rows; the
deviation then compares the rows both have), for a before/after table in one session.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
from pathlib import Path

import numpy as np

CASES = {  # robot: (horizon [s], laws); the boundary layer is the full law with epsilon
    "two_link_benchmark": (10.0, ("full", "simplified", "torque_level", "boundary_layer")),
    "ur5": (0.5, ("full", "torque_level", "boundary_layer")),
}
EPSILON = 50.0


def _scenario(robot: str, law: str, horizon: float):
    from rled import robot_models
    from rled.studies.scenario.model import default_scenario

    model = robot_models.load_robot(robot)
    base = default_scenario(model, horizon=horizon)
    name = "full" if law == "boundary_layer" else law
    gains = base.gains.replace(epsilon=EPSILON) if law == "boundary_layer" else base.gains
    return base.replace(laws=(name,), gains=gains), name


def _folded(scenario, dynamics):
    from rled.studies.simulate import run as run_module

    build = getattr(run_module, "folded_simulators", None) or run_module.build_simulators
    return build(scenario, dynamics)


def _without_levers(scenario, name: str, dynamics):
    """The run-time library as it was before its two code-level levers: CasADi's null checks kept
    on the reads of [p, w] (``codegen.simulator.parameter_reads``) and the divisions by values of p
    alone kept (``codegen.sim_problem._reciprocals``), both made the identity while it builds."""
    from rled.codegen import sim_problem, simulator
    from rled.studies.simulate.parametric_simulator import ParametricSimulator

    saved = simulator.parameter_reads, sim_problem._reciprocals
    simulator.parameter_reads = lambda code: code
    sim_problem._reciprocals = lambda expressions, fixed: (expressions, [], [])
    try:
        return ParametricSimulator.build(scenario, name, dynamics)
    finally:
        simulator.parameter_reads, sim_problem._reciprocals = saved


def measure(robot: str, law: str, horizon: float, rounds: int, without_levers: bool = False) -> dict[str, object]:
    """One robot and law: the two (three with ``without_levers``) libraries run in turn ``rounds`` times."""
    from rled import robot_models
    from rled.studies.simulate.parametric_simulator import ParametricSimulator

    scenario, name = _scenario(robot, law, horizon)
    dynamics = robot_models.derive(robot_models.load_robot(robot))
    folded = _folded(scenario, dynamics)[name]
    parametric = ParametricSimulator.build(scenario, name, dynamics)
    bare = _without_levers(scenario, name, dynamics) if without_levers else None
    times: dict[str, list[float]] = {"folded": [], "parametric": [], "without_levers": []}
    for _ in range(rounds):
        a = folded.run(scenario, progress=False)
        b = parametric.run(progress=False)
        times["folded"].append(a.wall_s)
        times["parametric"].append(b.wall_s)
        if bare is not None:
            c = bare.run(progress=False)
            scale_c = np.maximum(np.max(np.abs(b.x), axis=0), 1e-300)
            lever_deviation = float(np.max(np.abs(c.x - b.x) / scale_c))  # round-off (adaptive: its decisions)
            times["without_levers"].append(c.wall_s)
    xb = b.x
    if xb.shape[1] != a.x.shape[1]:  # an older checkout: p sat in the state between I and xc
        n = dynamics.n
        extra = xb.shape[1] - a.x.shape[1]
        xb = np.delete(xb, np.s_[3 * n : 3 * n + extra], axis=1)
    scale = np.max(np.abs(a.x), axis=0)
    scale[scale == 0] = 1.0
    deviation = float(np.max(np.abs(xb - a.x) / scale))
    problem = parametric.simulator.problem
    return {
        "robot": robot,
        "law": law,
        "horizon_s": horizon,
        "steps": int(a.steps),
        "substeps_folded": int(getattr(a, "substeps", 0) or 0),
        "substeps_parametric": int(getattr(b, "substeps", 0) or 0),
        "states_parametric": int(problem.nx),
        "method_parametric": str(problem.method) if problem.stiff is not None else "fixed step",
        "method_folded": str(folded.simulator.problem.method)
        if folded.simulator.problem.stiff is not None
        else "fixed step",
        "folded_min_s": min(times["folded"]),
        "folded_median_s": statistics.median(times["folded"]),
        "parametric_min_s": min(times["parametric"]),
        "parametric_median_s": statistics.median(times["parametric"]),
        "ratio_min": min(times["parametric"]) / min(times["folded"]),
        "ratio_median": statistics.median(times["parametric"]) / statistics.median(times["folded"]),
        "ratio_per_round_median": statistics.median(
            b / a for a, b in zip(times["folded"], times["parametric"], strict=True)
        ),
        "max_rel_deviation": deviation,
        **(
            {
                "without_levers_min_s": min(times["without_levers"]),
                "without_levers_max_rel_deviation": lever_deviation,
                "without_levers_ratio_per_round_median": statistics.median(
                    c / a for a, c in zip(times["folded"], times["without_levers"], strict=True)
                ),
            }
            if bare is not None
            else {}
        ),
    }


def report(rows: list[dict[str, object]]) -> str:
    lines = [
        f"machine {platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "",
        "| robot | law | steps | method folded / parametric | states (parametric) | folded min [s] | "
        "parametric min [s] | ratio (min) | ratio (median) | ratio per round (median) | max deviation |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['robot']} | {r['law']} | {r['steps']} | {r['method_folded']} / {r['method_parametric']} | "
            f"{r['states_parametric']} | {r['folded_min_s']:.4f} | {r['parametric_min_s']:.4f} | "
            f"{r['ratio_min']:.3f} | {r['ratio_median']:.3f} | {r.get('ratio_per_round_median', float('nan')):.3f} | "
            f"{r['max_rel_deviation']:.2g} |"
            + (
                f" without the levers: ratio per round (median) {r['without_levers_ratio_per_round_median']:.3f}"
                f" (deviation {r['without_levers_max_rel_deviation']:.2g})"
                if "without_levers_ratio_per_round_median" in r
                else ""
            )
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--robots", nargs="+", default=list(CASES))
    parser.add_argument("--json", type=Path, help="write the rows here")
    parser.add_argument(
        "--without-levers",
        action="store_true",
        help="also the run-time library without its levers (null checks, divisions)",
    )
    args = parser.parse_args()
    rows = []
    for robot in args.robots:
        horizon, laws = CASES[robot]
        for law in laws:
            rows.append(measure(robot, law, horizon, args.rounds, args.without_levers))
            print(report(rows[-1:]).splitlines()[-1], flush=True)
    print(report(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
