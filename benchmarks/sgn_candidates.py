"""Issue 21: the sgn laws' treatments of sgn(I~) side by side, accuracy against the exact reference and CPU time.

Three treatments of the exponential scheme, each compiled on the constant-folded closed loop
with the plant's true motors, run at several steps against the three-mode reference of
``benchmarks.sgn_reference`` (max |q - q_ref| over the whole run), timed in interleaved rounds
(thread CPU time of ``CompiledSimulator.run``, median of ``--rounds``):

* ``held`` (the default before issue 21): ``codegen.sliding.exponential_switching_hold``, the
  step-ahead sign predicted to first order (exponential Euler) and held over the step: in the
  sliding mode the end-of-step I~ sits off zero by the voltage's second-order drift over the
  step (0.1-0.9 A at 5e-5 s on the paper's arm);
* ``step hold`` (a candidate measured and not taken): the same held value, predicted through
  the driver's own exponential RK4 step (:func:`exponential_step_hold`): I~ back on zero to
  ~0.01 A, but still of order 2 and 2.7x the cost per step;
* ``filippov`` (the default since): ``codegen.sliding.filippov_hold`` with
  ``equivalent_switched``: the equivalent control at every stage of a sliding step, the held
  step-ahead value elsewhere, and the steps in which a component enters its surface split into
  ``SPLIT_STEPS`` substeps (``studies.simulate.law_simulator.problem_of``).

    python -m benchmarks.sgn_candidates [--horizon 10] [--laws full simplified] [--plants paper perturbed] \
        [--rounds 3] [--candidates] [--steps 2e-4 1e-4 5e-5 2.5e-5] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time
from pathlib import Path

import casadi as ca
import numpy as np

from rled import robot_models
from rled.codegen.schemes import coefficients, exponential_rk4_step
from rled.codegen.sim_problem import ClosedLoopProblem
from rled.codegen.simulator import compile_simulator
from rled.codegen.sliding import _check_surface, _step_ahead_sign, exponential_switching_hold
from rled.studies.simulate.law_simulator import current_decay, problem_of

from .common import machine, table
from .sgn_accuracy import PLANTS, errors, reference, reference_loop

log = logging.getLogger(__name__)

STEPS = (2e-4, 1e-4, 5e-5, 2.5e-5)


def exponential_step_hold(
    rhs: ca.Function, surface: ca.Function, decay: np.ndarray, dt: float, name: str = "step_hold"
) -> ca.Function:
    """``hold(t, x, dt) -> s`` for steps of ``dt`` (the input dt is not read): the step-ahead sign
    with the surface predicted through the driver's exponential RK4 step of ``dt``
    (``codegen.schemes``) with s held, linearised in s at 0 along s = 1 (the structure of
    ``exponential_switching_hold``: s_i moves sigma_i alone within a step)."""
    nx, ns = _check_surface(rhs, surface)
    t, step = ca.SX.sym("t"), ca.SX.sym("dt")
    x, s = ca.SX.sym("x", nx), ca.SX.sym("s", ns)
    lam = ca.DM(decay)
    coef = [ca.DM(row) for row in coefficients(decay, dt)]
    x_next = exponential_rk4_step(lambda tt, xx, ss: rhs(tt, xx, ss), t, x, s, dt, coef, lam)
    sigma_next = surface(t + dt, x_next)
    zero = ca.DM.zeros(ns, 1)
    sigma0 = ca.substitute(sigma_next, s, zero)
    sensitivity = ca.substitute(ca.jtimes(sigma_next, s, ca.DM.ones(ns, 1)), s, zero)
    return _step_ahead_sign(name, t, x, step, surface(t, x), sigma0, sensitivity)


def simulators(dyn, law: str, plant: str, candidates: bool, steps: tuple[float, ...] = STEPS) -> dict:
    """The treatments' compiled loops of ``law`` on ``plant`` (``step hold`` only with ``candidates``)."""
    loop = reference_loop(dyn, law, plant)
    decay = current_decay(loop)

    def held_with(hold: ca.Function) -> ClosedLoopProblem:
        return ClosedLoopProblem(
            rhs=loop.rhs_switched,
            hold=hold,
            plant=loop.plant,
            controller=loop.controller,
            outputs=loop.outputs_switched,
            decay=decay,
        )

    out = {
        "loop": loop,
        "held": compile_simulator(
            held_with(exponential_switching_hold(loop.rhs_for_hold, loop.surface, decay, name=f"{law}_{plant}_held")),
            name=f"sgn_{law}_{plant}_held",
        ),
        "filippov": compile_simulator(problem_of(loop), name=f"sgn_{law}_{plant}_filippov"),
    }
    if candidates:  # one library per step: the prediction's coefficients are numbers
        for k, dt in enumerate(steps):
            hold = exponential_step_hold(loop.rhs_for_hold, loop.surface, decay, dt, name=f"{law}_{plant}_step_hold")
            out[f"step hold@{dt:g}"] = compile_simulator(held_with(hold), name=f"sgn_{law}_{plant}_step_hold_{k}")
    return out


def measure(
    horizon: float,
    laws: tuple[str, ...],
    plants: tuple[str, ...],
    cache: Path,
    rounds: int,
    candidates: bool,
    steps: tuple[float, ...] = STEPS,
) -> dict:
    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    rows = []
    t = np.linspace(0.0, horizon, int(round(horizon / 1e-3)) + 1)
    for plant in plants:
        for law in laws:
            built = simulators(dyn, law, plant, candidates, steps)
            loop = built.pop("loop")
            x0 = loop.initial_state(np.deg2rad([-30.0, -70.0]))
            q_ref = reference(dyn, law, plant, t, cache)
            cpu: dict[tuple[str, float], list[float]] = {
                (label, dt): [] for label in built for dt in steps if "@" not in label or label.endswith(f"@{dt:g}")
            }
            results = {}
            for _ in range(rounds):  # interleaved: every treatment and step once per round
                for (label, dt), times in cpu.items():
                    start = time.thread_time()
                    results[label, dt] = built[label].run(x0, horizon=horizon, dt=dt, log_dt=1e-3, progress=False)
                    times.append(time.thread_time() - start)
            for (label, dt), times in cpu.items():
                res = results[label, dt]
                treatment = label.split("@")[0]
                row = {"plant": plant, "law": law, "treatment": treatment, "dt": dt, "cpu_s": statistics.median(times)}
                row.update(errors(res.x[:, : dyn.n], q_ref, res.t))
                itilde = loop.split_outputs(res.y)["Itilde"]
                sliding = np.abs(itilde) < 5.0  # log rows on or near the surface
                row["sliding_abs_Itilde_A"] = float(np.median(np.abs(itilde[sliding]))) if sliding.any() else 0.0
                rows.append(row)
                log.info("%s", row)
    return {"machine": machine(), "horizon": horizon, "rounds": rounds, "rows": rows}


def report(results: dict) -> str:
    return table(
        [
            "plant",
            "law",
            "treatment",
            "dt [s]",
            "max |q - q_ref| [deg]",
            "at t [s]",
            "median |I~| sliding [A]",
            "CPU [s]",
        ],
        [
            [
                r["plant"],
                r["law"],
                r["treatment"],
                f"{r['dt']:g}",
                f"{r['max_deg']:.2e}",
                f"{r['t_of_max']:.3f}",
                f"{r['sliding_abs_Itilde_A']:.1e}",
                f"{r['cpu_s']:.3f}",
            ]
            for r in results["rows"]
        ],
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0)
    parser.add_argument("--laws", nargs="+", default=["full", "simplified"])
    parser.add_argument("--plants", nargs="+", default=list(PLANTS), choices=list(PLANTS))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--candidates", action="store_true", help="also the step hold (not taken)")
    parser.add_argument("--steps", type=float, nargs="+", default=list(STEPS))
    parser.add_argument("--cache", type=Path, default=Path(__file__).parent / ".sgn-reference-cache")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    results = measure(
        args.horizon, tuple(args.laws), tuple(args.plants), args.cache, args.rounds, args.candidates, tuple(args.steps)
    )
    print(report(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
