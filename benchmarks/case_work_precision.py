"""Case 11: work-precision diagram of the boundary-layer law (issue 21), every solver side by side.

The two-link benchmark's full law with a boundary layer (epsilon = 50 A), q(0) = (-30, -70) deg,
10 s, output every 1 ms, all on the same closed-loop right-hand side ``loop.rhs``:

* the toolkit's default adaptive scheme as every host run takes it: the library with run-time
  parameters (``studies.simulate.parametric_simulator.ParametricSimulator``, the scenario's numbers
  passed to the compiled driver; Rodas5P with the whole Jacobian, max norm, PI control, substeps
  across the grid by its dense output) at rtol = atol from 1e-3 to 1e-10; the same scheme on the
  constant-folded loop (``problem_of(loop, "implicit", "adaptive")``, the firmware's form), and
  with cvodes' RMS norm
  (``RODAS_OPTIONS``); the previous default ROS34PW2 (``method="ros34pw2"``: the currents'
  Jacobian rows in its W, max norm, substeps landing on the grid) at 1e-3 ... 1e-8;
* ``casadi.integrator('cvodes')`` built on **SX** symbols of ``loop.rhs`` expanded (the natural
  choice for a small ODE: CasADi's SX virtual machine evaluates the right-hand side and its
  analytic Jacobian), reltol = abstol, the output grid given to the integrator;
* the same on MX symbols (what case 10 compared with);
* SciPy's Radau and BDF with the exact Jacobian (a CasADi SX function);
* the toolkit's fixed-step schemes (exponential and classical RK4) at several steps.

Accuracy: max |q - q_ref| in degrees over the 10 s grid, q_ref = cvodes SX at 1e-11 (cross-checked
against cvodes SX at 1e-12 and SciPy Radau at 1e-12 on a shorter horizon). Cost: the CPU time of
the calling thread (``time.thread_time``), so the machine's other load affects every solver alike;
``rounds`` rounds in turn, medians. The target: at every accuracy level 1e-2 ... 1e-6 deg, the
cheapest toolkit run reaching it costs at most 0.5x the cheapest cvodes-SX run reaching it.
``python -m benchmarks --cases work_precision`` runs it; the diagram goes to
``benchmarks/work_precision.png`` (``-quick.png`` with ``--quick``).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from .case_scheme import _Q0, ROBOT, _loop
from .common import Context, fmt, table

HERE = Path(__file__).resolve().parent
EPSILON = 50.0
LOG_DT = 1e-3
LEVELS_DEG = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
GOAL_RATIO = 0.5
REFERENCE_TOL = 1e-11
RMS = {"norm": "rms"}
"""Rodas5P with cvodes' weighted RMS norm in place of the max norm (``codegen.simulator.RODAS_OPTIONS``)."""


def _tols(first: float, last: float, per_decade: int) -> list[float]:
    k0, k1 = round(-np.log10(first) * per_decade), round(-np.log10(last) * per_decade)
    return [float(10.0 ** (-k / per_decade)) for k in range(k0, k1 + 1)]


def _cpu(call) -> tuple[object, float]:
    t0 = time.thread_time()
    out = call()
    return out, time.thread_time() - t0


def _cvodes(loop, kind: str, grid: np.ndarray, tol: float):
    import casadi as ca

    sym = getattr(ca, kind)
    xs, ts = sym.sym("x", loop.nx), sym.sym("t")
    rhs = loop.rhs.expand() if kind == "SX" else loop.rhs
    return ca.integrator(
        f"wp_cvodes_{kind}",
        "cvodes",
        {"x": xs, "t": ts, "ode": rhs(ts, xs)},
        float(grid[0]),
        grid,
        {"abstol": tol, "reltol": tol, "max_num_steps": 10**8},
    )


def _scipy(loop, method: str, x0: np.ndarray, grid: np.ndarray, tol: float):
    import casadi as ca
    from scipy.integrate import solve_ivp

    f = loop.rhs.expand()
    tt, xx = ca.SX.sym("t"), ca.SX.sym("x", loop.nx)
    jac = ca.Function("wp_jacobian", [tt, xx], [ca.jacobian(f(tt, xx), xx)])
    res = solve_ivp(
        lambda t, x: np.asarray(f(t, x)).ravel(),
        (float(grid[0]), float(grid[-1])),
        x0,
        method=method,
        t_eval=grid,
        rtol=tol,
        atol=tol,
        jac=lambda t, x: np.asarray(jac(t, x)),
    )
    if not res.success:
        raise RuntimeError(f"{method} at {tol:g}: {res.message}")
    return res.y.T


def _compiled(loop, scheme: str, name: str, method: str | None = None):
    from rled.codegen.simulator import compile_simulator
    from rled.studies.simulate.law_simulator import problem_of

    return compile_simulator(problem_of(loop, "implicit", scheme, method=method), name=name)


def _runtime(ctx: Context, horizon: float):
    """The scenario of this case and its library with run-time parameters (what reproduce, simulate
    and sweeps run): the same law, epsilon, q(0), output grid and horizon as ``loop``."""
    from rled.studies.scenario.model import default_scenario
    from rled.studies.simulate.parametric_simulator import ParametricSimulator

    dyn = ctx.dynamics(ROBOT)
    base = default_scenario(dyn.robot)
    scenario = base.replace(
        laws=("full",),
        gains=base.gains.replace(epsilon=EPSILON),
        scheme="adaptive",
        q0=tuple(float(v) for v in _Q0[2]),
        horizon=horizon,
        log_dt=LOG_DT,
        dt=LOG_DT,
    )
    runtime = ParametricSimulator.build(scenario, "full", dyn)
    assert runtime.simulator.problem.method == "rodas5p", runtime.simulator.problem.method
    assert runtime.simulator.problem.parameters > 0, "the host library takes its numbers at run time"
    return scenario, runtime


def configurations(ctx: Context, horizon: float, quick: bool) -> tuple[object, np.ndarray, dict[str, dict]]:
    """(loop, x0, {family: {label: (tolerance or step, call returning the states on the grid)}})."""
    from rled.studies.scenario.model import default_dt

    loop, _ = _loop(ctx, ROBOT, "full", epsilon=EPSILON)
    x0 = loop.initial_state(_Q0[2])
    grid = np.arange(0.0, horizon + 1e-12, LOG_DT)
    adaptive = _compiled(loop, "adaptive", "wp_bl_adaptive")
    assert adaptive.problem.method == "rodas5p", adaptive.problem.method
    previous = _compiled(loop, "adaptive", "wp_bl_adaptive_ros34pw2", method="ros34pw2")
    exponential = _compiled(loop, "exponential", "wp_bl_exponential")
    rk4 = _compiled(loop, "rk4", "wp_bl_rk4")
    scenario, runtime = _runtime(ctx, horizon)
    numbers = runtime.parameters()

    def host(rtol: float):
        return lambda: runtime.run(numbers, scenario=scenario.replace(rtol=rtol)).x

    def toolkit(rtol: float, options: dict | None = None, sim=adaptive):
        from rled.codegen import simulator

        def call():
            saved = dict(simulator.RODAS_OPTIONS)
            simulator.RODAS_OPTIONS.update(options or {})
            try:
                return sim.run(x0, horizon=horizon, dt=LOG_DT, log_dt=LOG_DT, rtol=rtol, progress=False).x
            finally:
                simulator.RODAS_OPTIONS.clear()
                simulator.RODAS_OPTIONS.update(saved)

        return call

    def fixed(sim, dt: float):
        return lambda: sim.run(x0, horizon=horizon, dt=dt, log_dt=LOG_DT, progress=False).x

    def cvodes(kind: str, tol: float):
        integ = _cvodes(loop, kind, grid, tol)
        return lambda: np.asarray(integ(x0=x0)["xf"]).T

    def scipy(method: str, tol: float):
        return lambda: _scipy(loop, method, x0, grid, tol)

    per = 1 if quick else 2
    families: dict[str, dict] = {
        "toolkit adaptive": {tol: host(tol) for tol in _tols(1e-3, 1e-10, per)},
        "toolkit adaptive, constant-folded": {tol: toolkit(tol) for tol in _tols(1e-3, 1e-10, per)},
        "toolkit Rodas5P, RMS norm": {tol: toolkit(tol, RMS) for tol in _tols(1e-3, 1e-9, 1)},
        "toolkit ROS34PW2 (previous default)": {tol: toolkit(tol, sim=previous) for tol in _tols(1e-3, 1e-8, 1)},
        "cvodes SX": {tol: cvodes("SX", tol) for tol in _tols(1e-4, 1e-10, per)},
        "cvodes MX": {tol: cvodes("MX", tol) for tol in _tols(1e-4, 1e-10, 1)},
        "scipy Radau": {tol: scipy("Radau", tol) for tol in ((1e-4, 1e-6) if quick else (1e-4, 1e-6, 1e-8))},
        "scipy BDF": {tol: scipy("BDF", tol) for tol in ((1e-4, 1e-6) if quick else (1e-4, 1e-6, 1e-8))},
        "exponential (fixed)": {
            dt: fixed(exponential, dt)
            for dt in (1e-4, 5e-5, 2e-5, 1e-5)
            if dt <= default_dt("exponential", EPSILON) * 5
        },
        "rk4 (fixed)": {dt: fixed(rk4, dt) for dt in (1e-4, 5e-5, 2e-5, 1e-5)},
    }
    return loop, x0, families


def reference(loop, x0: np.ndarray, horizon: float, quick: bool) -> tuple[np.ndarray, dict]:
    """cvodes SX at REFERENCE_TOL on the grid, and its cross-checks (max |dq| in degrees)."""
    grid = np.arange(0.0, horizon + 1e-12, LOG_DT)
    n = loop.n
    ref = np.asarray(_cvodes(loop, "SX", grid, REFERENCE_TOL)(x0=x0)["xf"]).T
    tighter = np.asarray(_cvodes(loop, "SX", grid, REFERENCE_TOL / 10)(x0=x0)["xf"]).T
    check_horizon = min(horizon, 0.5 if quick else 2.0)
    m = int(round(check_horizon / LOG_DT)) + 1
    radau = _scipy(loop, "Radau", x0, grid[:m], 1e-12)
    return ref, {
        "reference": f"cvodes SX at {REFERENCE_TOL:g}",
        "vs_cvodes_1e-12_deg": float(np.rad2deg(np.abs(ref[:, :n] - tighter[:, :n]).max())),
        "radau_horizon_s": check_horizon,
        "vs_radau_1e-12_deg": float(np.rad2deg(np.abs(ref[:m, :n] - radau[:, :n]).max())),
    }


def run(ctx: Context, results: dict | None = None) -> dict:
    quick = ctx.settings.quick
    horizon = 2.0 if quick else 10.0
    rounds = 1 if quick else 3
    loop, x0, families = configurations(ctx, horizon, quick)
    ref, checks = reference(loop, x0, horizon, quick)
    n = loop.n
    cpu: dict[str, dict[float, list[float]]] = {f: {k: [] for k in runs} for f, runs in families.items()}
    error: dict[str, dict[float, float]] = {f: {} for f in families}
    slow = {"scipy Radau", "scipy BDF"}
    for r in range(rounds):
        for family, runs in families.items():
            if family in slow and r > 0:
                continue  # Python-driven, one round (their cost is far from the race)
            for key, call in runs.items():
                try:
                    x, seconds = _cpu(call)
                except Exception as exc:  # a solver that fails at a setting is reported, not fatal
                    error[family][key] = float("nan")
                    cpu[family][key].append(float("nan"))
                    print(f"work_precision: {family} {key:g} failed: {exc}")
                    continue
                cpu[family][key].append(seconds)
                error[family][key] = float(np.rad2deg(np.abs(np.asarray(x)[:, :n] - ref[:, :n]).max()))
    points = {
        family: [
            {"setting": key, "cpu_s": statistics.median(v), "cpu_all_s": v, "error_deg": error[family][key]}
            for key, v in runs.items()
        ]
        for family, runs in cpu.items()
    }
    out = {
        "horizon_s": horizon,
        "log_dt": LOG_DT,
        "rounds": rounds,
        "epsilon": EPSILON,
        "checks": checks,
        "points": points,
        "levels": _levels(points),
    }
    out["plot"] = str(_plot(out, HERE / ("work_precision-quick.png" if quick else "work_precision.png")))
    return out


def cheapest(points: list[dict], level: float) -> dict | None:
    """The cheapest point whose error is at most ``level`` (None if none reaches it)."""
    ok = [p for p in points if np.isfinite(p["error_deg"]) and p["error_deg"] <= level]
    return min(ok, key=lambda p: p["cpu_s"]) if ok else None


def _levels(points: dict[str, list[dict]]) -> list[dict]:
    rows = []
    for level in LEVELS_DEG:
        ours, sx, mx = (cheapest(points[k], level) for k in ("toolkit adaptive", "cvodes SX", "cvodes MX"))
        rows.append(
            {
                "level_deg": level,
                "toolkit": ours,
                "cvodes_sx": sx,
                "cvodes_mx": mx,
                "ratio_sx": ours["cpu_s"] / sx["cpu_s"] if ours and sx else float("nan"),
                "ratio_mx": ours["cpu_s"] / mx["cpu_s"] if ours and mx else float("nan"),
            }
        )
    return rows


def _plot(res: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    styles = {
        "toolkit adaptive": ("C3", "o", "-"),
        "toolkit adaptive, constant-folded": ("C6", "o", "--"),
        "toolkit Rodas5P, RMS norm": ("C3", "o", ":"),
        "toolkit ROS34PW2 (previous default)": ("C5", "o", "--"),
        "cvodes SX": ("C0", "s", "-"),
        "cvodes MX": ("C0", "s", ":"),
        "scipy Radau": ("C2", "^", "--"),
        "scipy BDF": ("C4", "v", "--"),
        "exponential (fixed)": ("C1", "D", "-."),
        "rk4 (fixed)": ("C7", "x", "-."),
    }
    for family, pts in res["points"].items():
        good = [p for p in pts if np.isfinite(p["error_deg"]) and p["error_deg"] > 0]
        if not good:
            continue
        color, marker, line = styles.get(family, ("k", ".", "-"))
        ax.loglog(
            [p["error_deg"] for p in good],
            [p["cpu_s"] for p in good],
            marker=marker,
            linestyle=line,
            color=color,
            label=family,
        )
    for level in LEVELS_DEG:
        ax.axvline(level, color="0.85", linewidth=0.8, zorder=0)
    ax.set_xlabel(r"max $|q - q_\mathrm{ref}|$ over the run [deg]")
    ax.set_ylabel("CPU time of the calling thread [s]")
    ax.set_title(
        f"Boundary-layer law (eps = {res['epsilon']:g} A), two-link, {res['horizon_s']:g} s, output every 1 ms",
        fontsize=10,
    )
    ax.invert_xaxis()
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report(res: dict) -> str:
    rows = []
    for family, pts in res["points"].items():
        for p in pts:
            rows.append([family, f"{p['setting']:g}", fmt(p["cpu_s"], 3), fmt(p["error_deg"], 2)])
    t1 = table(
        ["solver", "rtol = atol (adaptive) or step [s] (fixed)", "CPU [s] (median)", "max \\|q - q_ref\\| [deg]"], rows
    )
    level_rows = []
    for row in res["levels"]:

        def cell(p):
            return "–" if p is None else f"{p['cpu_s']:.4f} s ({p['setting']:g})"

        level_rows.append(
            [
                f"{row['level_deg']:g}",
                cell(row["toolkit"]),
                cell(row["cvodes_sx"]),
                cell(row["cvodes_mx"]),
                fmt(row["ratio_sx"], 2),
                fmt(row["ratio_mx"], 2),
            ]
        )
    t2 = table(
        [
            "accuracy level [deg]",
            "toolkit (rtol)",
            "cvodes SX (tol)",
            "cvodes MX (tol)",
            "toolkit / cvodes SX",
            "toolkit / cvodes MX",
        ],
        level_rows,
    )
    c = res["checks"]
    return "\n\n".join(
        [
            f"{res['rounds']} rounds in turn, medians of the calling thread's CPU time; reference {c['reference']} "
            f"(vs 1e-12: {c['vs_cvodes_1e-12_deg']:.1e} deg over {res['horizon_s']:g} s; vs SciPy Radau 1e-12: "
            f"{c['vs_radau_1e-12_deg']:.1e} deg over {c['radau_horizon_s']:g} s). Diagram: `{Path(res['plot']).name}`.",
            t2,
            t1,
        ]
    )


def targets(res: dict) -> list[dict]:
    worst = max((r["ratio_sx"] for r in res["levels"]), default=float("nan"))
    missing = [r["level_deg"] for r in res["levels"] if not np.isfinite(r["ratio_sx"])]
    return [
        {
            "target": "boundary layer: toolkit <= 0.5x cvodes SX CPU at every accuracy 1e-2..1e-6 deg",
            "goal": GOAL_RATIO,
            "value": worst,
            "met": bool(np.isfinite(worst) and worst <= GOAL_RATIO and not missing),
            "detail": ", ".join(f"{r['level_deg']:g}°: {r['ratio_sx']:.2f}" for r in res["levels"])
            + (f"; not reached: {missing}" if missing else ""),
        }
    ]
