"""Case 6: the exponential scheme against RK4, NumPy, CasADi's cvodes and Radau, side by side.

Accuracy (two-link benchmark, 10 s): every law at its default exponential step against RK4 at
dt = 5e-6 (window metrics 0-10 s and 5-10 s); the boundary-layer law (epsilon = 50 A) against
SciPy Radau (rtol = atol = 1e-10) over 0.5 s; no divergence at the default step for R/L scaled
by 0.5 and 2. Speed, all in this process: the full law over 10 s with the default scheme and
with RK4 at its default 1e-5 s; a plain NumPy loop of explicit Euler at h = 1e-6 (timed over a
slice and scaled to 10 s, its per-step cost being constant); the boundary-layer law against
``casadi.integrator('cvodes')`` at tolerances 1e-8 on the same right-hand side. The n-DoF
simulators (ur5, panda) are case 8, ``case_n_dof.py``.
"""

from __future__ import annotations

import time

import numpy as np

from rled.codegen import Scheme

from .common import Context, fmt, table
from .numpy_two_link import TwoLinkNumpy

ROBOT = "two_link_benchmark"
LAWS = ("full", "simplified", "torque_level", "torque_level_desired_velocity", "torque_level_resistive")
REFERENCE_DT = 5e-6


def _metric_vector(run, horizon: float) -> np.ndarray:
    from rled.studies.results.metrics import law_metrics

    m = law_metrics(run, horizon)
    return np.array([v for key in ("max_abs_error_deg", "rms_error_deg") for w in m[key].values() for v in w])


def _simulate(loop, scheme: str, dt: float, horizon: float, name: str, log_dt: float = 1e-3):
    from rled.codegen.simulator import compile_simulator
    from rled.studies.simulate.law_simulator import problem_of
    from rled.studies.simulate.run import LawRun

    t0 = time.perf_counter()
    sim = compile_simulator(problem_of(loop, "implicit", scheme), name=name)
    build_s = time.perf_counter() - t0
    x0 = loop.initial_state(_Q0[loop.n])
    res = sim.run(x0, horizon=horizon, dt=dt, log_dt=log_dt, progress=False)
    return LawRun(law=loop.law.name, loop=loop, result=res, build_seconds=build_s), build_s


_Q0 = {2: np.deg2rad([-30.0, -70.0])}  # q(0) per number of joints; arms add their scenario's


def _loop(ctx: Context, robot: str, law: str, epsilon: float | None = None, actuators=None):
    from rled import controllers
    from rled.studies.scenario.model import default_scenario

    dyn = ctx.dynamics(robot)
    scenario = default_scenario(dyn.robot)
    _Q0.setdefault(dyn.n, np.asarray(scenario.q0))
    gains = scenario.gains
    if epsilon is not None:
        gains = gains.replace(epsilon=epsilon)
    built = controllers.build_law(law, dyn, gains)
    return controllers.closed_loop(dyn, built, scenario.build_reference(dyn.n), actuators), scenario


def _accuracy(ctx: Context, horizon: float) -> dict:
    from rled.studies.scenario.model import default_dt

    out = {}
    for law in LAWS:
        loop, _ = _loop(ctx, ROBOT, law)
        dt = default_dt("exponential", None)
        ref, _ = _simulate(loop, "rk4", REFERENCE_DT, horizon, f"acc_{law}_rk4")
        got, _ = _simulate(loop, "exponential", dt, horizon, f"acc_{law}_exp")
        rk4, _ = _simulate(loop, "rk4", 1e-5, horizon, f"acc_{law}_rk4")
        out[law] = {
            "dt": dt,
            "steps": got.result.steps,
            "wall_s": got.result.wall_s,
            "max_metric_change_deg": float(np.abs(_metric_vector(got, horizon) - _metric_vector(ref, horizon)).max()),
            "rk4_1e-5_max_metric_change_deg": float(
                np.abs(_metric_vector(rk4, horizon) - _metric_vector(ref, horizon)).max()
            ),
            "rk4_1e-5_wall_s": rk4.result.wall_s,
            "rk4_5e-6_wall_s": ref.result.wall_s,
        }
    return out


def radau_reference(loop, x0: np.ndarray, horizon: float, t_eval: np.ndarray):
    """SciPy's Radau at rtol = atol = 1e-10 with the exact Jacobian on ``loop.rhs``."""
    import casadi as ca
    from scipy.integrate import solve_ivp

    f = loop.rhs
    tt, xx = ca.SX.sym("t"), ca.SX.sym("x", loop.nx)
    jac = ca.Function("rhs_jacobian", [tt, xx], [ca.jacobian(f(tt, xx), xx)])
    return solve_ivp(
        lambda t, x: np.asarray(f(t, x)).ravel(),
        (0.0, horizon),
        x0,
        method="Radau",
        t_eval=t_eval,
        rtol=1e-10,
        atol=1e-10,
        jac=lambda t, x: np.asarray(jac(t, x)),
    )


def _radau(ctx: Context, horizon: float) -> dict:
    from rled.studies.scenario.model import default_dt

    loop, _ = _loop(ctx, ROBOT, "full", epsilon=50.0)
    x0 = loop.initial_state(_Q0[2])
    t0 = time.perf_counter()
    ref = radau_reference(loop, x0, horizon, np.arange(0.0, horizon + 1e-12, 1e-3))
    radau_s = time.perf_counter() - t0
    n = loop.n
    out = {"horizon_s": horizon, "radau_s": radau_s, "radau_ok": bool(ref.success), "runs": {}}
    for scheme, dt in (
        ("exponential", default_dt("exponential", 50.0)),
        ("exponential", 5e-5),
        ("rk4", 1e-5),
        ("rk4", 5e-6),
    ):
        run, _ = _simulate(loop, scheme, dt, horizon, f"radau_bl_{scheme}")
        x = run.result.x
        out["runs"][f"{scheme} {dt:g}"] = {
            "q_err_deg": float(np.rad2deg(np.abs(x[:, :n] - ref.y[:n].T).max())),
            "I_err_A": float(np.abs(x[:, 2 * n : 3 * n] - ref.y[2 * n : 3 * n].T).max()),
        }
    return out


def _robustness(ctx: Context, horizon: float) -> dict:
    from rled.codegen.simulator import SimulationDiverged
    from rled.studies.scenario.model import default_dt

    base = ctx.dynamics(ROBOT).robot.actuators
    out = {}
    for law, eps in (("full", None), ("simplified", None), ("torque_level", None), ("full", 50.0)):  # bl: fixed step
        for factor in (0.5, 2.0):  # R/L scaled by changing R
            loop, _ = _loop(ctx, ROBOT, law, eps, base.scaled(R=factor))
            key = f"{loop.law.name} R/L x{factor:g}"
            try:
                run, _ = _simulate(
                    loop,
                    "exponential",
                    default_dt("exponential", eps),
                    horizon,
                    f"rl_{loop.law.name}_{str(factor).replace('.', '_')}",
                )
                late = _metric_vector(run, horizon)[[2, 3]]  # max abs error, second half of the run
                out[key] = {"diverged": False, "max_abs_error_deg": float(np.abs(late).max())}
            except SimulationDiverged as exc:
                out[key] = {"diverged": True, "at_s": exc.t}
    return out


def _speed(ctx: Context, horizon: float, numpy_steps: int) -> dict:
    import casadi as ca

    from rled.studies.scenario.model import default_dt

    out: dict = {}
    loop, _ = _loop(ctx, ROBOT, "full")
    exp, _ = _simulate(loop, "exponential", default_dt("exponential", None), horizon, "speed_full_exp")
    rk4, _ = _simulate(loop, "rk4", 1e-5, horizon, "speed_full_rk4")
    numpy_loop = TwoLinkNumpy("full", "held")  # explicit Euler needs no step-ahead prediction
    x = numpy_loop.initial_state(_Q0[2])
    h = 1e-6
    t0 = time.perf_counter()
    for k in range(numpy_steps):
        t = k * h
        x = x + h * numpy_loop.rhs(t, x, np.sign(numpy_loop.surface(t, x)))
    numpy_per_step = (time.perf_counter() - t0) / numpy_steps
    numpy_10s = numpy_per_step * horizon / h
    out["full"] = {
        "exponential_wall_s": exp.result.wall_s,
        "exponential_steps": exp.result.steps,
        "rk4_wall_s": rk4.result.wall_s,
        "rk4_steps": rk4.result.steps,
        "numpy_euler_1e-6_wall_s_scaled": numpy_10s,
        "numpy_steps_timed": numpy_steps,
        "speedup_exponential_vs_numpy": numpy_10s / exp.result.wall_s,
        "speedup_rk4_vs_numpy": numpy_10s / rk4.result.wall_s,
    }
    bl, _ = _loop(ctx, ROBOT, "full", epsilon=50.0)
    exp_bl, _ = _simulate(bl, "exponential", default_dt("exponential", 50.0), horizon, "speed_bl_exp")
    rk4_bl, _ = _simulate(bl, "rk4", 1e-5, horizon, "speed_bl_rk4")
    x0 = bl.initial_state(_Q0[2])
    xs, ts = ca.MX.sym("x", bl.nx), ca.MX.sym("t")
    dae = {"x": xs, "t": ts, "ode": bl.rhs(ts, xs)}
    grid = np.arange(0.0, horizon + 1e-12, 1e-3)
    integrator = ca.integrator(
        "cvodes_bl", "cvodes", dae, 0.0, grid, {"abstol": 1e-8, "reltol": 1e-8, "max_num_steps": 10**7}
    )
    t0 = time.perf_counter()
    sol = np.asarray(integrator(x0=x0)["xf"]).T
    cvodes_s = time.perf_counter() - t0
    n = bl.n
    diff = float(np.rad2deg(np.abs(sol[:, :n] - exp_bl.result.x[:, :n]).max()))
    out["boundary_layer"] = {
        "exponential_wall_s": exp_bl.result.wall_s,
        "rk4_1e-5_wall_s": rk4_bl.result.wall_s,
        "cvodes_wall_s": cvodes_s,
        "max_q_difference_deg_vs_cvodes": diff,
        "speedup_exponential_vs_cvodes": cvodes_s / exp_bl.result.wall_s,
    }
    return out


def run(ctx: Context, results: dict | None = None) -> dict:
    st = ctx.settings
    horizon = 2.0 if st.quick else 10.0
    return {
        "horizon_s": horizon,
        "accuracy": _accuracy(ctx, horizon),
        "radau": _radau(ctx, 0.1 if st.quick else 0.5),
        "robustness": _robustness(ctx, 1.0 if st.quick else horizon),
        "speed": _speed(ctx, horizon, 2000 if st.quick else 20000),
    }


def report(res: dict) -> str:
    rows = [
        [
            law,
            f"{r['dt']:g}",
            f"{r['steps']:,}",
            fmt(r["max_metric_change_deg"], 2),
            fmt(r["rk4_1e-5_max_metric_change_deg"], 2),
            fmt(r["wall_s"], 3),
            fmt(r["rk4_1e-5_wall_s"], 3),
        ]
        for law, r in res["accuracy"].items()
    ]
    t1 = table(
        [
            "law",
            "exp. dt [s]",
            "steps",
            f"exp. vs RK4 {REFERENCE_DT:g} [deg]",
            "RK4 1e-5 vs RK4 5e-6 [deg]",
            "exp. wall [s]",
            "RK4 1e-5 wall [s]",
        ],
        rows,
    )
    rad = res["radau"]
    t2 = table(
        ["boundary layer, eps = 50 A", "max \\|q - q_Radau\\| [deg]", "max \\|I - I_Radau\\| [A]"],
        [[k, fmt(v["q_err_deg"], 2), fmt(v["I_err_A"], 2)] for k, v in rad["runs"].items()],
    )
    t3 = table(
        ["R/L variant (default step)", "diverged", "max abs error, second half [deg]"],
        [
            [k, str(v["diverged"]), fmt(v.get("max_abs_error_deg", float("nan")), 3)]
            for k, v in res["robustness"].items()
        ],
    )
    sp = res["speed"]
    f, b = sp["full"], sp["boundary_layer"]
    hz = f"{res['horizon_s']:g} s"
    t4 = table(
        [f"full law, {hz}", "wall [s]", "NumPy Euler 1e-6 / this"],
        [
            ["exponential (default)", fmt(f["exponential_wall_s"], 3), fmt(f["speedup_exponential_vs_numpy"], 3)],
            ["RK4 1e-5", fmt(f["rk4_wall_s"], 3), fmt(f["speedup_rk4_vs_numpy"], 3)],
            ["NumPy explicit Euler 1e-6 (scaled)", fmt(f["numpy_euler_1e-6_wall_s_scaled"], 3), "1"],
        ],
    )
    t5 = table(
        [f"boundary-layer law, {hz}", "wall [s]"],
        [
            [
                "exponential 2e-5 (fixed step; the default is case 10's adaptive scheme)",
                fmt(b["exponential_wall_s"], 3),
            ],
            ["RK4 1e-5", fmt(b["rk4_1e-5_wall_s"], 3)],
            [
                f"cvodes 1e-8 (max \\|dq\\| vs exp. {b['max_q_difference_deg_vs_cvodes']:.2e} deg)",
                fmt(b["cvodes_wall_s"], 3),
            ],
        ],
    )
    head = f"Two-link benchmark over {res['horizon_s']:g} s unless stated; all runs in one process."
    return "\n\n".join(
        [head, t1, f"Radau reference over {rad['horizon_s']:g} s ({rad['radau_s']:.1f} s):", t2, t3, t4, t5]
    )


def targets(res: dict) -> list[dict]:
    """The issue's targets for the scheme: the measured value and whether it is met."""
    out = []
    acc = res["accuracy"]
    worst = max(r["max_metric_change_deg"] for r in acc.values())
    out.append(
        {
            "target": "all five laws, default step: window metrics within 0.005° of RK4 at 5e-6",
            "goal": 0.005,
            "value": worst,
            "met": worst <= 0.005,
            "detail": ", ".join(f"{k} {r['max_metric_change_deg']:.1e}" for k, r in acc.items()),
        }
    )
    runs = res["radau"]["runs"]
    key = next(k for k in runs if k.startswith(Scheme.EXPONENTIAL))
    out.append(
        {
            "target": f"boundary layer within 0.005° of Radau over {res['radau']['horizon_s']:g} s",
            "goal": 0.005,
            "value": runs[key]["q_err_deg"],
            "met": runs[key]["q_err_deg"] <= 0.005,
            "detail": f"{key}; RK4 1e-5: {runs['rk4 1e-05']['q_err_deg']:.2e}°",
        }
    )
    diverged = [k for k, v in res["robustness"].items() if v["diverged"]]
    out.append(
        {
            "target": "no divergence at the default step for R/L x0.5 and x2",
            "goal": 0.0,
            "value": float(len(diverged)),
            "met": not diverged,
            "detail": ", ".join(diverged) or "none diverged",
        }
    )
    f, b = res["speed"]["full"], res["speed"]["boundary_layer"]
    out.append(
        {
            "target": "full law ≥ 300× faster than NumPy Euler at 1e-6",
            "goal": 300.0,
            "value": f["speedup_exponential_vs_numpy"],
            "met": f["speedup_exponential_vs_numpy"] >= 300.0,
            "detail": f"RK4 1e-5: {f['speedup_rk4_vs_numpy']:.0f}×",
        }
    )
    out.append(
        {
            "target": "(context) boundary layer on the fixed-step exponential scheme against cvodes 1e-8 "
            "(the default scheme's target is case 10)",
            "goal": 1.0,
            "value": b["speedup_exponential_vs_cvodes"],
            "met": b["speedup_exponential_vs_cvodes"] >= 1.0,
            "detail": f"cvodes {b['cvodes_wall_s']:.3f} s, exponential {b['exponential_wall_s']:.3f} s, "
            f"RK4 1e-5 {b['rk4_1e-5_wall_s']:.3f} s",
        }
    )
    return out
