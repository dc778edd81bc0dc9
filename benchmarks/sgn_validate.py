"""Issue 21: the three-mode reference of ``benchmarks.sgn_reference`` checked by two other methods.

* The boundary-layer law (Remark 4: sgn(I~) replaced by sat(I~/epsilon)) integrated by Radau at
  rtol 1e-11 on its own smooth right-hand side, for epsilon -> 0: its distance to the three-mode
  reference of the sgn law must shrink with epsilon (the layer's solution tends to Filippov's).
* The held step-ahead sign (``codegen.sliding.exponential_switching_hold``, the default before
  issue 21, a discretisation that shares nothing with the reference's mode logic) at fine steps:
  its distance must shrink at its order (2) towards zero.

    python -m benchmarks.sgn_validate [--horizon 0.3] [--epsilons 1 0.1 0.01] [--steps 1e-6 5e-7]
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from rled import controllers, robot_models
from rled.studies.scenario.model import paper_scenario

from .common import machine, table
from .sgn_accuracy import PLANT_FACTORS, errors, reference, reference_loop
from .sgn_candidates import simulators
from .sgn_reference import smooth_reference

log = logging.getLogger(__name__)


def boundary_layer(dyn, law: str, plant: str, epsilon: float, t: np.ndarray) -> np.ndarray:
    """q of the boundary-layer law with this epsilon on ``plant`` (Radau at 1e-11)."""
    r_factor, l_factor = PLANT_FACTORS[plant]
    actuators = dyn.robot.actuators.replace(R=dyn.robot.actuators.R * r_factor, L=dyn.robot.actuators.L * l_factor)
    gains = paper_scenario().gains.replace(epsilon=epsilon)
    loop = controllers.closed_loop(
        dyn, controllers.build_law(law, dyn, gains), controllers.paper_reference(dyn.n), actuators=actuators
    )
    x0 = loop.initial_state(np.deg2rad([-30.0, -70.0]))
    ref = smooth_reference(loop.rhs, x0, t)
    log.info("boundary layer epsilon=%g: Radau in %.1f s CPU", epsilon, ref.seconds)
    return ref.x[:, : dyn.n]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=0.3)
    parser.add_argument("--law", default="full")
    parser.add_argument("--plant", default="paper", choices=list(PLANT_FACTORS))
    parser.add_argument("--epsilons", type=float, nargs="*", default=[1.0, 0.1, 0.01])
    parser.add_argument("--steps", type=float, nargs="*", default=[4e-6, 2e-6, 1e-6, 5e-7])
    parser.add_argument("--cache", type=Path, default=Path(__file__).parent / ".sgn-reference-cache")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    t = np.linspace(0.0, args.horizon, int(round(args.horizon / 1e-3)) + 1)
    q_ref = reference(dyn, args.law, args.plant, t, args.cache)
    rows = []
    for eps in args.epsilons:
        e = errors(boundary_layer(dyn, args.law, args.plant, eps, t), q_ref, t)
        rows.append({"method": f"boundary layer, epsilon = {eps:g} A (Radau 1e-11)", **e})
    if args.steps:
        held = simulators(dyn, args.law, args.plant, candidates=False)["held"]
        loop = reference_loop(dyn, args.law, args.plant)
        x0 = loop.initial_state(np.deg2rad([-30.0, -70.0]))
        for dt in args.steps:
            res = held.run(x0, horizon=args.horizon, dt=dt, log_dt=1e-3, progress=False)
            rows.append({"method": f"held step-ahead sign, dt = {dt:g} s", **errors(res.x[:, : dyn.n], q_ref, res.t)})
    for r in rows:
        log.info("%s", r)
    print(
        table(
            ["method", "max |q - q_ref| [deg]", "at t [s]"],
            [[r["method"], f"{r['max_deg']:.2e}", f"{r['t_of_max']:.3f}"] for r in rows],
        )
    )
    if args.json:
        args.json.write_text(
            json.dumps(
                {"machine": machine(), "horizon": args.horizon, "law": args.law, "plant": args.plant, "rows": rows},
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
