"""Case 10: the boundary-layer law on its default (adaptive) scheme against cvodes, side by side.

The two-link benchmark's full law with a boundary layer (epsilon = 50 A), 10 s, q(0) = (-30, -70)
deg. In one process, on the same closed-loop right-hand side (``loop.rhs``):

* the default scheme, ``rled reproduce --epsilon 50``'s: the adaptive Rosenbrock-W ROS34PW2 at
  ``rled.studies.scenario.model.DEFAULT_RTOL`` on the 1 ms log grid (compiled driver);
* the previous default, the exponential scheme at its fixed 2e-5 s;
* ``casadi.integrator('cvodes')`` at abstol = reltol = 1e-8, output every 1 ms (CasADi's
  virtual machine evaluates the right-hand side and its Jacobian).

The three are timed ``rounds`` times in turn (wall and the calling thread's CPU time, which the
machine's other load does not inflate) and the medians reported. Accuracy: each against RK4 at
5e-6 s over the 10 s (max |q| difference and the 0-10 s / 5-10 s window metrics), against SciPy
Radau (rtol = atol = 1e-10) over 0.5 s, and the adaptive run at R/L x0.5 and x2 (no divergence).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from .case_scheme import _Q0, ROBOT, _loop, _metric_vector, radau_reference
from .common import Context, fmt, table

EPSILON = 50.0
ACCURACY_GOAL_DEG = 0.005


def _timed(call) -> tuple[object, float, float]:
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    out = call()
    return out, time.perf_counter() - wall0, time.thread_time() - cpu0


def _compiled(loop, scheme: str, name: str):
    from rled.codegen.simulator import compile_simulator
    from rled.studies.simulate.law_simulator import problem_of

    return compile_simulator(problem_of(loop, "implicit", scheme), name=name)


def _law_run(loop, result):
    from rled.studies.simulate.run import LawRun

    return LawRun(law=loop.law.name, loop=loop, result=result, build_seconds=0.0)


def run(ctx: Context, results: dict | None = None) -> dict:
    import casadi as ca

    from rled.codegen.simulator import SimulationDiverged, SimulationError
    from rled.studies.scenario.model import DEFAULT_RTOL, default_dt

    quick = ctx.settings.quick
    horizon = 2.0 if quick else 10.0
    rounds = 1 if quick else 5
    loop, _ = _loop(ctx, ROBOT, "full", epsilon=EPSILON)
    x0 = loop.initial_state(_Q0[2])
    n = loop.n
    adaptive = _compiled(loop, "adaptive", "bench_bl_adaptive")
    exponential = _compiled(loop, "exponential", "bench_bl_exponential")
    rk4 = _compiled(loop, "rk4", "bench_bl_rk4")
    fixed_dt = default_dt("exponential", EPSILON)
    xs, ts = ca.MX.sym("x", loop.nx), ca.MX.sym("t")
    grid = np.arange(0.0, horizon + 1e-12, 1e-3)
    cvodes = ca.integrator(
        "cvodes_bl",
        "cvodes",
        {"x": xs, "t": ts, "ode": loop.rhs(ts, xs)},
        0.0,
        grid,
        {"abstol": 1e-8, "reltol": 1e-8, "max_num_steps": 10**7},
    )
    runs = {
        "adaptive": lambda: adaptive.run(x0, horizon=horizon, dt=1e-3, log_dt=1e-3, rtol=DEFAULT_RTOL, progress=False),
        "exponential": lambda: exponential.run(x0, horizon=horizon, dt=fixed_dt, log_dt=1e-3, progress=False),
        "cvodes": lambda: np.asarray(cvodes(x0=x0)["xf"]).T,
    }
    times: dict[str, dict[str, list[float]]] = {k: {"wall": [], "cpu": []} for k in runs}
    last: dict[str, object] = {}
    for _ in range(rounds):
        for key, call in runs.items():
            last[key], wall, cpu = _timed(call)
            times[key]["wall"].append(wall)
            times[key]["cpu"].append(cpu)
    stats = cvodes.stats()
    ref = rk4.run(x0, horizon=horizon, dt=5e-6, log_dt=1e-3, progress=False)
    ref_metrics = _metric_vector(_law_run(loop, ref), horizon)
    accuracy = {}
    for key, got in last.items():
        x = got if isinstance(got, np.ndarray) else got.x
        row = {"max_q_error_deg": float(np.rad2deg(np.abs(x[:, :n] - ref.x[:, :n]).max()))}
        if not isinstance(got, np.ndarray):
            row["max_metric_change_deg"] = float(
                np.abs(_metric_vector(_law_run(loop, got), horizon) - ref_metrics).max()
            )
        accuracy[key] = row
    med = {k: {m: statistics.median(v) for m, v in t.items()} for k, t in times.items()}
    out = {
        "horizon_s": horizon,
        "rounds": rounds,
        "rtol": DEFAULT_RTOL,
        "fixed_dt": fixed_dt,
        "times": times,
        "median": med,
        "accuracy": accuracy,
        "adaptive_substeps": last["adaptive"].substeps,
        "adaptive_rejected": last["adaptive"].rejected,
        "exponential_steps": last["exponential"].steps,
        "cvodes_steps": int(stats.get("nsteps", -1)),
        "cvodes_rhs_evals": int(stats.get("nfevals", -1)),
        "speedup_vs_cvodes_wall": med["cvodes"]["wall"] / med["adaptive"]["wall"],
        "speedup_vs_cvodes_cpu": med["cvodes"]["cpu"] / med["adaptive"]["cpu"],
        "speedup_vs_exponential_cpu": med["exponential"]["cpu"] / med["adaptive"]["cpu"],
    }
    radau_horizon = 0.1 if quick else 0.5
    short = adaptive.run(x0, horizon=radau_horizon, dt=1e-3, log_dt=1e-3, rtol=DEFAULT_RTOL, progress=False)
    radau = radau_reference(loop, x0, radau_horizon, short.t)
    out["radau"] = {
        "horizon_s": radau_horizon,
        "ok": bool(radau.success),
        "q_err_deg": float(np.rad2deg(np.abs(short.x[:, :n] - radau.y[:n].T).max())),
        "I_err_A": float(np.abs(short.x[:, 2 * n : 3 * n] - radau.y[2 * n : 3 * n].T).max()),
    }
    base = ctx.dynamics(ROBOT).robot.actuators
    robustness = {}
    for factor in (0.5, 2.0):
        varied, _ = _loop(ctx, ROBOT, "full", EPSILON, base.scaled(R=factor))
        sim = _compiled(varied, "adaptive", f"bench_bl_adaptive_rl_{str(factor).replace('.', '_')}")
        try:
            res = sim.run(varied.initial_state(_Q0[2]), horizon=horizon, dt=1e-3, rtol=DEFAULT_RTOL, progress=False)
        except (SimulationDiverged, SimulationError) as exc:
            robustness[f"R/L x{factor:g}"] = {
                "diverged": True,
                "why": str(exc)[:200],
                "substeps": 0,
                "max_abs_error_deg": float("nan"),
            }
            continue
        late = _metric_vector(_law_run(varied, res), horizon)[[2, 3]]
        robustness[f"R/L x{factor:g}"] = {
            "diverged": False,
            "substeps": res.substeps,
            "max_abs_error_deg": float(np.abs(late).max()),
        }
    out["robustness"] = robustness
    return out


def report(res: dict) -> str:
    med, acc = res["median"], res["accuracy"]
    hz = f"{res['horizon_s']:g} s"
    rows = [
        [
            f"adaptive ROS34PW2, rtol {res['rtol']:g} (default)",
            f"{res['adaptive_substeps']:,} (+{res['adaptive_rejected']:,} rejected)",
            fmt(med["adaptive"]["wall"], 3),
            fmt(med["adaptive"]["cpu"], 3),
            fmt(acc["adaptive"]["max_q_error_deg"], 2),
            fmt(acc["adaptive"]["max_metric_change_deg"], 2),
        ],
        [
            f"exponential, fixed {res['fixed_dt']:g} s (previous default)",
            f"{res['exponential_steps']:,}",
            fmt(med["exponential"]["wall"], 3),
            fmt(med["exponential"]["cpu"], 3),
            fmt(acc["exponential"]["max_q_error_deg"], 2),
            fmt(acc["exponential"]["max_metric_change_deg"], 2),
        ],
        [
            "cvodes, tolerances 1e-8 (CasADi VM)",
            f"{res['cvodes_steps']:,} ({res['cvodes_rhs_evals']:,} rhs)",
            fmt(med["cvodes"]["wall"], 3),
            fmt(med["cvodes"]["cpu"], 3),
            fmt(acc["cvodes"]["max_q_error_deg"], 2),
            "–",
        ],
    ]
    t1 = table(
        [
            f"boundary-layer law (eps = 50 A), {hz}",
            "steps",
            "wall [s] (median)",
            "thread CPU [s] (median)",
            "max \\|q - q_RK4 5e-6\\| [deg]",
            "window metrics vs RK4 5e-6 [deg]",
        ],
        rows,
    )
    rad = res["radau"]
    t2 = table(
        ["R/L variant (adaptive, default tolerance)", "diverged", "substeps", "max abs error, second half [deg]"],
        [
            [k, str(v["diverged"]), f"{v['substeps']:,}", fmt(v["max_abs_error_deg"], 3)]
            for k, v in res["robustness"].items()
        ],
    )
    return "\n\n".join(
        [
            f"{res['rounds']} rounds in turn, medians; cvodes / adaptive: {res['speedup_vs_cvodes_wall']:.2f}× (wall), "
            f"{res['speedup_vs_cvodes_cpu']:.2f}× (thread CPU); exponential / adaptive {res['speedup_vs_exponential_cpu']:.1f}× (thread CPU).",
            t1,
            f"Against SciPy Radau (rtol = atol = 1e-10) over {rad['horizon_s']:g} s: max |q - q_Radau| "
            f"{rad['q_err_deg']:.2e} deg, max |I - I_Radau| {rad['I_err_A']:.2e} A.",
            t2,
        ]
    )


def targets(res: dict) -> list[dict]:
    """The issue's boundary-layer targets on the default scheme."""
    acc, rad = res["accuracy"]["adaptive"], res["radau"]
    diverged = [k for k, v in res["robustness"].items() if v["diverged"]]
    return [
        {
            "target": "boundary layer (default scheme) faster than cvodes 1e-8, side by side",
            "goal": 1.0,
            "value": res["speedup_vs_cvodes_cpu"],
            "met": res["speedup_vs_cvodes_cpu"] > 1.0 and res["speedup_vs_cvodes_wall"] > 1.0,
            "detail": f"thread CPU {res['median']['adaptive']['cpu']:.3f} s vs {res['median']['cvodes']['cpu']:.3f} s; "
            f"wall {res['speedup_vs_cvodes_wall']:.2f}×",
        },
        {
            "target": f"boundary layer (default scheme) within 0.005° of Radau over {rad['horizon_s']:g} s",
            "goal": ACCURACY_GOAL_DEG,
            "value": rad["q_err_deg"],
            "met": rad["q_err_deg"] <= ACCURACY_GOAL_DEG,
            "detail": f"over {res['horizon_s']:g} s against RK4 5e-6: max |dq| {acc['max_q_error_deg']:.2e}°, "
            f"window metrics {acc['max_metric_change_deg']:.2e}°",
        },
        {
            "target": "boundary layer (default scheme): no divergence for R/L x0.5 and x2",
            "goal": 0.0,
            "value": float(len(diverged)),
            "met": not diverged,
            "detail": ", ".join(diverged) or "none diverged",
        },
    ]
