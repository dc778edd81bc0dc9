"""Issue 21: the held step-ahead sign (before) and the Filippov stages (after) on ur5 and panda.

The full law of each arm's default study (``default_scenario``), over ``--horizon`` s at the
arm's default step and below, each against the Filippov treatment at 1e-5 s (the two treatments
converge onto the same solution, the held one at order 2: the difference at its finest step is
printed with the rest), with the thread CPU time of each run (one run each, sequential).

    python -m benchmarks.sgn_arms ur5 [--horizon 0.2]
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

from rled import controllers, robot_models
from rled.codegen.sim_problem import ClosedLoopProblem
from rled.codegen.simulator import compile_simulator
from rled.codegen.sliding import exponential_switching_hold
from rled.studies.scenario.model import default_scenario
from rled.studies.simulate.law_simulator import current_decay, problem_of

from .common import table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robot")
    parser.add_argument("--horizon", type=float, default=0.2)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    robot = robot_models.load_robot(args.robot)
    dyn = robot_models.derive(robot)
    scenario = default_scenario(robot)
    law = controllers.build_law("full", dyn, scenario.gains)
    loop = controllers.closed_loop(dyn, law, scenario.build_reference(dyn.n))
    decay = current_decay(loop)
    held = ClosedLoopProblem(
        rhs=loop.rhs_switched,
        hold=exponential_switching_hold(loop.rhs_for_hold, loop.surface, decay),
        plant=loop.plant,
        controller=loop.controller,
        outputs=loop.outputs_switched,
        decay=decay,
    )
    sims = {
        "Filippov (after)": compile_simulator(problem_of(loop), name=f"{robot.name}_full_filippov_check"),
        "held (before)": compile_simulator(held, name=f"{robot.name}_full_held_check"),
    }
    x0 = loop.initial_state(np.asarray(scenario.q0))
    fine = sims["Filippov (after)"].run(x0, horizon=args.horizon, dt=1e-5, log_dt=1e-3, progress=False)
    rows = []
    for label, sim in sims.items():
        for dt in (scenario.dt, scenario.dt / 2, 2e-5):
            start = time.thread_time()
            res = sim.run(x0, horizon=args.horizon, dt=dt, log_dt=1e-3, progress=False)
            cpu = time.thread_time() - start
            diff = float(np.rad2deg(np.abs(res.x[:, : dyn.n] - fine.x[:, : dyn.n]).max()))
            rows.append([label, f"{dt:g}", f"{diff:.2e}", f"{cpu:.3f}"])
    print(table(["treatment", "dt [s]", "max |q - q_Filippov@1e-5| [deg]", "CPU [s]"], rows))


if __name__ == "__main__":
    main()
