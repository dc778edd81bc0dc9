"""Issue 21: the five laws at the default scheme and step against their exact references, whole run.

For two plants, (a) the paper's and (b) load 40 kg with the true R x 1.15 and L x 0.85 (run-time
parameters of the scenario, ``--set R=... --set L=...``), every law of ``rled reproduce`` over
10 s at the scenario's default scheme and step (``run_scenario`` of ``paper_scenario()``) is
compared, on its 1 ms log, with its exact reference of ``benchmarks.sgn_reference``: the
three-mode Filippov solution for the sgn laws, Radau at rtol 1e-11 for the torque-level ones.
The metric is max |q - q_ref| over the WHOLE run (both joints, degrees), with its time and the
same maximum over 0-1 s and 1-10 s. The full law's run is timed through the API (thread CPU
time around ``run_scenario``, 5 rounds, median).

References take minutes (SciPy in Python); they are stored in ``--cache`` (default
``benchmarks/.sgn-reference-cache``, not committed) keyed by law, plant and horizon.

    python -m benchmarks.sgn_accuracy [--horizon 10] [--dt DT] [--laws full simplified] \
        [--json benchmarks/results-sgn-accuracy.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time
from pathlib import Path

import numpy as np

from rled import controllers, robot_models
from rled.studies.scenario.model import PAPER_LAWS, paper_scenario
from rled.studies.simulate.run import build_simulators, run_scenario

from .common import machine, table
from .sgn_reference import loop_reference

log = logging.getLogger(__name__)

TARGET_DEG = 0.005
PLANT_FACTORS = {"paper": (1.0, 1.0), "perturbed": (1.15, 0.85)}
"""The plants: the true motors' (R, L) as multiples of the paper's (the load is the paper's 40 kg)."""
PLANTS = tuple(PLANT_FACTORS)
TIMED_LAW = "full"


def plant_parameters(plant: str, robot: robot_models.RLEDRobot) -> dict[str, list[float]]:
    """The scenario's run-time parameters of a plant: none for the paper's, the scaled R and L otherwise."""
    r_factor, l_factor = PLANT_FACTORS[plant]
    if (r_factor, l_factor) == (1.0, 1.0):
        return {}
    return {"R": (robot.actuators.R * r_factor).tolist(), "L": (robot.actuators.L * l_factor).tolist()}


def reference_loop(dyn: robot_models.Dynamics, law: str, plant: str) -> controllers.ClosedLoop:
    """The constant-folded closed loop with the plant's true motors (the reference's right-hand side)."""
    r_factor, l_factor = PLANT_FACTORS[plant]
    actuators = dyn.robot.actuators
    actuators = actuators.replace(R=actuators.R * r_factor, L=actuators.L * l_factor)
    built = controllers.build_law(law, dyn, paper_scenario().gains)
    return controllers.closed_loop(dyn, built, controllers.paper_reference(dyn.n), actuators=actuators)


def reference(dyn, law: str, plant: str, t: np.ndarray, cache: Path) -> np.ndarray:
    """q_ref on the grid ``t`` (cached in ``cache``)."""
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"{law}-{plant}-{t[-1]:g}s-{t.size}.npz"
    if path.exists():
        return np.load(path)["q"]
    loop = reference_loop(dyn, law, plant)
    x0 = loop.initial_state(np.deg2rad([-30.0, -70.0]))
    ref = loop_reference(loop, x0, t)
    log.info("%s, %s plant: reference in %.1f s CPU, %d mode changes", law, plant, ref.seconds, len(ref.events))
    q = ref.x[:, : dyn.n]
    np.savez(path, q=q, events=np.array(ref.events, dtype=float).reshape(-1, 4), seconds=ref.seconds)
    return q


def errors(q: np.ndarray, q_ref: np.ndarray, t: np.ndarray) -> dict[str, float]:
    """max |q - q_ref| in degrees over the whole run, 0-1 s and 1 s on, and where it is largest."""
    err = np.rad2deg(np.max(np.abs(q - q_ref), axis=1))
    early = t <= 1.0
    return {
        "max_deg": float(err.max()),
        "t_of_max": float(t[int(np.argmax(err))]),
        "max_0_1_deg": float(err[early].max()),
        "max_1_end_deg": float(err[~early].max()) if np.any(~early) else float("nan"),
    }


def measure(horizon: float, dt: float | None, laws: tuple[str, ...], cache: Path, rounds: int) -> dict:
    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    rows: list[dict] = []
    for plant in PLANTS:
        scenario = paper_scenario(horizon=horizon, laws=laws, parameters=plant_parameters(plant, dyn.robot))
        if dt is not None:
            scenario = scenario.replace(dt=dt)
        simulators = build_simulators(scenario, dyn)
        run = run_scenario(scenario, simulators=simulators)
        for law in laws:
            result = run.runs[law].result
            q = result.x[:, : dyn.n]
            q_ref = reference(dyn, law, plant, result.t, cache)
            row = {"plant": plant, "law": law, "scheme": str(scenario.scheme), "dt": scenario.dt}
            row.update(errors(q, q_ref, result.t))
            rows.append(row)
            log.info("%s", row)
        if TIMED_LAW in laws:
            only = scenario.only(TIMED_LAW)
            cpu = []
            for _ in range(rounds):
                start = time.thread_time()
                run_scenario(only, simulators=simulators)
                cpu.append(time.thread_time() - start)
            rows.append({"plant": plant, "law": TIMED_LAW, "cpu_s": statistics.median(cpu), "cpu_all": cpu})
    return {"machine": machine(), "horizon": horizon, "rows": rows}


def report(results: dict) -> str:
    acc = [r for r in results["rows"] if "max_deg" in r]
    out = [
        table(
            ["plant", "law", "scheme, dt [s]", "max |q - q_ref| [deg]", "at t [s]", "0-1 s", "1-10 s", "<= 0.005"],
            [
                [
                    r["plant"],
                    r["law"],
                    f"{r['scheme']} {r['dt']:g}",
                    f"{r['max_deg']:.2e}",
                    f"{r['t_of_max']:.3f}",
                    f"{r['max_0_1_deg']:.2e}",
                    f"{r['max_1_end_deg']:.2e}",
                    "yes" if r["max_deg"] <= TARGET_DEG else "NO",
                ]
                for r in acc
            ],
        )
    ]
    for r in results["rows"]:
        if "cpu_s" in r:
            out.append(
                f"{r['law']} law, {r['plant']} plant: {r['cpu_s']:.3f} s thread CPU per run (median of {len(r['cpu_all'])})"
            )
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0)
    parser.add_argument("--dt", type=float, default=None, help="the step (default: the scenario's)")
    parser.add_argument("--laws", nargs="+", default=list(PAPER_LAWS))
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cache", type=Path, default=Path(__file__).parent / ".sgn-reference-cache")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    results = measure(args.horizon, args.dt, tuple(args.laws), args.cache, args.rounds)
    print(report(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
