"""The exponential scheme (rled.codegen.schemes) and its step-ahead sign (rled.codegen.sliding).

Oracles: phi functions from the matrix exponential of an augmented matrix (scipy.linalg.expm),
the closed-form solution of an R-L circuit, the C loop against the scheme stepped in Python,
the observed order by step halving, SciPy's Radau at tight tolerances on the paper's
boundary-layer loop, and the sliding condition |I~| ~ 0 once reached.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from rled.codegen.schemes import coefficients, exponential_rk4_step
from rled.codegen.sim_problem import ClosedLoopProblem, reference_step
from rled.codegen.simulator import SimulationDiverged, compile_simulator
from rled.codegen.sliding import exponential_switching_hold


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory):
    return tmp_path_factory.mktemp("scheme_cache")


def _phi_by_expm(z: float) -> tuple[float, float, float, float]:
    """(e^z, phi1, phi2, phi3) from the first row of expm of the 4 x 4 augmented matrix."""
    m = np.zeros((4, 4))
    m[0, 0], m[0, 1], m[1, 2], m[2, 3] = z, 1.0, 1.0, 1.0
    row = expm(m)[0]
    return row[0], row[1], row[2], row[3]


@pytest.mark.parametrize("rate", [0.0, 1e-3, 0.5, 0.999, 1.0, 1.001, 3.0, 40.0, 1e4])
def test_coefficients_match_the_matrix_exponential(rate):
    dt = 1.0
    E, E2, A, F1, F2, F3 = coefficients([rate], dt)[:, 0]
    e, p1, p2, p3 = _phi_by_expm(-rate * dt)
    _, q1, _, _ = _phi_by_expm(-0.5 * rate * dt)
    expected = (e, np.exp(-0.5 * rate), 0.5 * q1, p1 - 3 * p2 + 4 * p3, 2 * (p2 - 2 * p3), 4 * p3 - p2)
    np.testing.assert_allclose([E, E2, A, F1, F2, F3], expected, rtol=1e-12, atol=1e-15)


def test_zero_decay_is_classical_rk4():
    f = lambda t, x, p: np.array([x[1], -np.sin(x[0]) + p[0] * t])
    x, dt, p = np.array([0.3, -0.2]), 0.1, np.array([0.7])
    step = exponential_rk4_step(f, 0.0, x, p, dt, list(coefficients([0.0, 0.0], dt)), np.zeros(2))
    k1 = f(0.0, x, p)
    k2 = f(dt / 2, x + dt / 2 * k1, p)
    k3 = f(dt / 2, x + dt / 2 * k2, p)
    k4 = f(dt, x + dt * k3, p)
    np.testing.assert_allclose(step, x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=0, atol=1e-16)


def _rl_circuit(L: float, R: float, V: float, exponential: bool) -> ClosedLoopProblem:
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 1)
    rhs = ca.Function("rl", [t, x], [(V - R * x) / L], ["t", "x"], ["dx"])
    return ClosedLoopProblem(rhs=rhs, decay=[R / L] if exponential else None)


def test_pure_rl_circuit_is_integrated_exactly_at_any_step(cache):
    L, R, V, I0 = 2e-3, 40.0, 12.0, -1.0  # L/R = 50 us
    sim = compile_simulator(_rl_circuit(L, R, V, True), name="rl_exp", cache_dir=cache)
    for dt in (1e-6, 5e-5, 1e-3):  # far beyond explicit stability at 1e-3 (R dt / L = 20)
        res = sim.run([I0], horizon=20 * dt, dt=dt)
        exact = V / R + (I0 - V / R) * np.exp(-R / L * res.t)
        np.testing.assert_allclose(res.x[:, 0], exact, rtol=1e-13, atol=1e-15)
    rk4 = compile_simulator(_rl_circuit(L, R, V, False), name="rl_rk4", cache_dir=cache)
    with pytest.raises(SimulationDiverged):
        rk4.run([I0], horizon=0.2, dt=1e-3)  # the same step diverges with the linear part explicit


def _lagged_pendulum(decay: bool) -> ClosedLoopProblem:
    """A pendulum driven through a stiff electrical lag (L/R = 1e-3 s), and a sampled twin."""
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 3)
    lam = 1e3
    dx = ca.vertcat(x[1], -9.81 * ca.sin(x[0]) - 0.1 * x[1] + x[2], lam * (ca.sin(5 * t) - x[2] - 0.5 * x[1]))
    rhs = ca.Function("lag", [t, x], [dx], ["t", "x"], ["dx"])
    xp, u = ca.SX.sym("xp", 3), ca.SX.sym("u", 1)
    dxp = ca.vertcat(xp[1], -9.81 * ca.sin(xp[0]) - 0.1 * xp[1] + xp[2], lam * (u - xp[2] - 0.5 * xp[1]))
    plant = ca.Function("lag_plant", [t, xp, u], [dxp], ["t", "xp", "u"], ["dxp"])
    controller = ca.Function("lag_ctrl", [t, xp], [ca.sin(5 * t) - 0.2 * xp[0]], ["t", "xp"], ["u"])
    return ClosedLoopProblem(rhs=rhs, plant=plant, controller=controller, decay=[0.0, 0.0, lam] if decay else None)


def test_c_loop_computes_the_python_scheme(cache):
    problem = _lagged_pendulum(decay=True)
    sim = compile_simulator(problem, name="lag_exp", cache_dir=cache)
    x, dt = np.array([0.4, 0.0, 0.1]), 2e-3  # lambda dt = 2: a stiff step
    expected = [x]
    for k in range(30):
        expected.append(reference_step(problem, k * dt, expected[-1], dt))
    res = sim.run(x, horizon=30 * dt, dt=dt)
    np.testing.assert_allclose(res.x, np.array(expected), rtol=0, atol=1e-13)
    expected = [x]
    for k in range(10):
        expected.append(reference_step(problem, 3 * k * dt, expected[-1], dt, mode="sampled", sample_every=3))
    res = sim.run(x, horizon=30 * dt, dt=dt, log_dt=3 * dt, mode="sampled", sample_dt=3 * dt)
    np.testing.assert_allclose(res.x, np.array(expected), rtol=0, atol=1e-13)


def test_fourth_order_on_a_stiff_smooth_problem(cache):
    """Order 4 once lambda*dt <= ~1.6; above, the known stiff order reduction of ETDRK4."""
    sim = compile_simulator(_lagged_pendulum(decay=True), name="lag_exp", cache_dir=cache)
    x0 = np.array([0.4, 0.0, 0.1])
    finals = [sim.run(x0, horizon=0.4, dt=0.4 / 2**k).x_final for k in range(8, 13)]
    diffs = [np.abs(a - b).max() for a, b in zip(finals, finals[1:], strict=False)]
    orders = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
    assert np.all(orders > 3.5) and orders[-1] > 3.8, (diffs, orders)


# --- the paper's loop -------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_loops(derived_robot):
    from rled.controllers import build_law, closed_loop
    from rled.studies.scenario.model import paper_scenario

    _, dynamics = derived_robot("two_link_benchmark")
    scenario = paper_scenario()
    gains = scenario.gains
    reference = scenario.build_reference(dynamics.n)
    loops = {
        "full": closed_loop(dynamics, build_law("full", dynamics, gains), reference),
        "full_bl": closed_loop(dynamics, build_law("full", dynamics, gains.replace(epsilon=50.0)), reference),
    }
    return scenario, loops


def _simulator(loop, scheme, cache, name):
    from rled.studies.simulate.law_simulator import problem_of

    return compile_simulator(problem_of(loop, "implicit", scheme), name=name, cache_dir=cache)


@pytest.mark.slow
def test_boundary_layer_order_by_step_halving(paper_loops, cache):
    """Observed order 2.5-3.6 from the default step 2e-5 down: the saturation's corners at
    |I~| = epsilon and the norms' kink at zero in (16)-(18) keep it below the scheme's 4."""
    scenario, loops = paper_loops
    loop = loops["full_bl"]
    sim = _simulator(loop, "exponential", cache, "paper_bl_exp")
    x0 = loop.initial_state(np.asarray(scenario.q0))
    finals = [sim.run(x0, horizon=0.02, dt=2e-5 / 2**k).x_final for k in range(5)]
    scale = np.maximum(np.abs(finals[-1]), 1.0)
    diffs = [np.max(np.abs(a - b) / scale) for a, b in zip(finals, finals[1:], strict=False)]
    orders = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
    assert np.all(orders > 2.3) and np.mean(orders) > 2.7, (diffs, orders)


def radau_reference(loop, x0: np.ndarray, horizon: float, t_eval: np.ndarray):
    """SciPy's Radau at rtol = atol = 1e-10 with the exact Jacobian on ``loop.rhs`` (an oracle; an
    entry that does not exist where it is taken, NaN at a norm's kink, counts as 0 for its Newton
    iteration, which its error control does not depend on)."""
    f = loop.rhs
    tt, xx = ca.SX.sym("t"), ca.SX.sym("x", loop.nx)
    jac = ca.Function("rhs_jacobian", [tt, xx], [ca.jacobian(f(tt, xx), xx)])
    ref = solve_ivp(
        lambda t, x: np.asarray(f(t, x)).ravel(),
        (0.0, horizon),
        x0,
        method="Radau",
        t_eval=t_eval,
        rtol=1e-10,
        atol=1e-10,
        jac=lambda t, x: np.nan_to_num(np.asarray(jac(t, x)), nan=0.0, posinf=0.0, neginf=0.0),
    )
    assert ref.success, ref.message
    return ref


@pytest.mark.slow
def test_boundary_layer_agrees_with_radau(paper_loops, cache):
    scenario, loops = paper_loops
    loop = loops["full_bl"]
    x0 = loop.initial_state(np.asarray(scenario.q0))
    horizon = 0.05
    res = _simulator(loop, "exponential", cache, "paper_bl_exp").run(x0, horizon=horizon, dt=2e-5, log_dt=1e-3)
    ref = radau_reference(loop, x0, horizon, res.t)
    n = loop.n
    q_err = np.abs(res.x[:, :n] - ref.y[:n].T).max()
    i_err = np.abs(res.x[:, 2 * n : 3 * n] - ref.y[2 * n : 3 * n].T).max()
    assert np.rad2deg(q_err) < 2e-3 and i_err < 0.1, (np.rad2deg(q_err), i_err)  # default step 2e-5


@pytest.mark.slow
def test_sgn_law_slides_without_chattering(paper_loops, cache):
    """Where the sgn law slides (0.05-0.1 s: RK4 with its own step-ahead sign keeps |I~| at
    1e-4 A), the exponential step-ahead sign keeps |I~| below 1.5 A at the default step 5e-5 s;
    the plain held sign at that step chatters with tens of amperes."""
    from rled.studies.simulate.law_simulator import problem_of

    scenario, loops = paper_loops
    loop = loops["full"]
    x0 = loop.initial_state(np.asarray(scenario.q0))
    n = loop.n
    window = {}
    for label, problem in (
        ("exponential", problem_of(loop, "implicit", "exponential")),
        ("held", problem_of(loop, "held", "exponential")),
    ):
        sim = compile_simulator(problem, name=f"paper_full_{label}_slide", cache_dir=cache)
        res = sim.run(x0, horizon=0.1, dt=5e-5, log_dt=5e-5)
        sliding = res.t > 0.05
        window[label] = np.abs(res.y[sliding, 2 * n : 3 * n]).max()
    assert window["exponential"] < 1.5, window
    assert window["held"] > 10.0 * window["exponential"], window


def test_exponential_hold_lands_on_the_surface():
    """x' = -lam x + a(t) - rho s, sigma = x: the predicted sign puts sigma at ~0 after one step."""
    t, x, s = ca.SX.sym("t"), ca.SX.sym("x", 1), ca.SX.sym("s", 1)
    lam, rho = 2e4, 50.0
    rhs = ca.Function("rhs", [t, x, s], [-lam * x + 10.0 - rho * s], ["t", "x", "s"], ["dx"])
    surface = ca.Function("surface", [t, x], [x], ["t", "x"], ["sigma"])
    hold = exponential_switching_hold(rhs, surface, [lam])
    dt = 1e-4  # lam dt = 2
    for x0 in (1e-4, 0.0, -2e-4):
        s_val = float(hold(0.0, x0, dt))
        x1 = x0 * np.exp(-lam * dt) + (10.0 - rho * s_val) * (1 - np.exp(-lam * dt)) / lam
        assert abs(x1) < 1e-15 and abs(s_val) <= 1.0
    assert float(hold(0.0, 10.0, dt)) == 1.0  # unreachable: saturated, as sgn


@pytest.mark.slow
def test_cli_scheme_and_check_step(tmp_path):
    """rled simulate --scheme rk4 --check-step: the scheme's default step, validated per law."""
    import json
    import subprocess

    from support import rled_command as _rled

    out = tmp_path / "sim"
    proc = subprocess.run(
        [
            *_rled(),
            "simulate",
            "--robot",
            "two_link_benchmark",
            "--laws",
            "full",
            "torque_level",
            "--horizon",
            "0.02",
            "--scheme",
            "rk4",
            "--check-step",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"]["scheme"] == "rk4" and metrics["scenario"]["dt"] == 1e-5
    for law in ("full", "torque_level"):
        check = metrics["step_halving"]["laws"][law]
        assert check["dt"] == 1e-5 and check["dt_half"] == 5e-6 and isinstance(check["holds"], bool)
    report = (out / "report.md").read_text()
    assert "classical RK4" in report and "1e-05 s vs 5e-06 s" in report
    bad = subprocess.run(
        [*_rled(), "simulate", "--robot", "two_link_benchmark", "--scheme", "euler", "--out", str(tmp_path / "bad")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "euler" in bad.stderr and not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_default_step_per_robot_follows_the_scheme():
    """panda's validated exponential step (benchmarks case 8) is its scenario's default; RK4
    and the boundary layer keep theirs, and other robots the scheme's."""
    from rled import robot_models
    from rled.studies.scenario.model import DEFAULT_DT, default_dt, default_scenario

    panda = default_scenario(robot_models.load_robot("panda"))
    assert panda.dt == default_dt("exponential", None, "panda") == 2e-4
    assert panda.replace(scheme="rk4").dt == 1e-5
    assert panda.replace(scheme="rk4").replace(scheme="exponential").dt == 2e-4
    assert default_dt("exponential", 50.0, "panda") == 2e-5
    assert default_dt("exponential", None, "ur5") == 2e-4
    assert default_dt("exponential", None, "two_link_benchmark") == DEFAULT_DT == default_dt("exponential", None)


def test_default_step_in_sampled_mode_divides_the_controller_period():
    """A controller period below (or not a multiple of) the robot's default step gets the largest
    step not above the default that divides it; an explicit dt is kept; continuous mode unchanged."""
    from rled import robot_models
    from rled.studies.scenario.model import Scenario, default_scenario

    panda = default_scenario(robot_models.load_robot("panda"))
    for period, expected in ((1e-4, 1e-4), (1e-3, 2e-4), (3e-4, 1.5e-4), (5e-5, 5e-5)):
        sampled = panda.replace(mode="sampled", sample_dt=period)
        assert sampled.dt == pytest.approx(expected, rel=1e-12)
        assert round(period / sampled.dt) * sampled.dt == pytest.approx(period, rel=1e-12)
    assert panda.replace(mode="sampled", sample_dt=1e-4).replace(mode="continuous").dt == 2e-4
    assert Scenario(mode="sampled", sample_dt=1e-3).dt == 5e-5
    assert Scenario(mode="sampled", sample_dt=1e-3, dt=1e-5).dt == 1e-5
