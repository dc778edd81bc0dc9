"""Tests of the compiled closed-loop simulator (rled.codegen.simulator).

Oracles: the observed convergence order of RK4 (step halving), scipy's solve_ivp, the same
scheme stepped in Python through CasADi (reference_step), and a discrete recurrence written
out by hand for a linear sampled loop.
"""

from __future__ import annotations

import math
import pickle

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rled.codegen.simulator import (
    ClosedLoopProblem,
    SimulationDiverged,
    compile_simulator,
    reference_step,
)


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory):
    return tmp_path_factory.mktemp("sim_cache")


# --- toy problems -------------------------------------------------------------------------

L_IND, R_RES, KE = 0.02, 1.0, 0.5  # electrical lag L/R = 0.02 s: stiff-ish next to the pendulum


def pendulum_problem() -> ClosedLoopProblem:
    """Damped pendulum driven by a current with a first-order electrical lag (smooth, ns = 0)."""
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 3)
    q, v, i = x[0], x[1], x[2]
    dx = ca.vertcat(v, -9.81 * ca.sin(q) - 0.1 * v + i, (ca.sin(2 * t) - R_RES * i - KE * v) / L_IND)
    rhs = ca.Function("pendulum", [t, x], [dx], ["t", "x"], ["dx"])
    voltage = ca.Function("voltage", [t, x], [ca.vertcat(ca.sin(2 * t), R_RES * i)], ["t", "x"], ["y"])
    return ClosedLoopProblem(rhs=rhs, outputs=voltage)


def pendulum_numpy(t: float, x: np.ndarray) -> np.ndarray:
    q, v, i = x
    return np.array([v, -9.81 * np.sin(q) - 0.1 * v + i, (np.sin(2 * t) - R_RES * i - KE * v) / L_IND])


K_SW = 0.5


def switching_problem() -> ClosedLoopProblem:
    """Second-order system with sgn feedback on both states; s = sgn(x) held over a step."""
    t, x, s = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("s", 2)
    dx = ca.vertcat(x[1] - K_SW * s[0], -x[0] - 0.2 * x[1] - 0.3 * s[1] + ca.sin(t))
    rhs = ca.Function("sw_rhs", [t, x, s], [dx], ["t", "x", "s"], ["dx"])
    hold = ca.Function("sw_hold", [t, x], [ca.sign(x)], ["t", "x"], ["s"])
    outputs = ca.Function("sw_out", [t, x], [ca.vertcat(K_SW * ca.sign(x[0]), x[0] + x[1])], ["t", "x"], ["y"])
    return ClosedLoopProblem(rhs=rhs, hold=hold, outputs=outputs)


A_LIN = np.array([[0.0, 1.0], [-2.0, -0.5]])
B_LIN = np.array([0.0, 1.0])
K_LIN = np.array([3.0, 1.0])
KI_LIN, REF = 2.0, 0.7


def linear_sampled_problem(integral: bool = True, symbol=ca.MX) -> ClosedLoopProblem:
    """Linear plant, linear controller (PI-like with integrator state xc if ``integral``)."""
    t, xp, u = symbol.sym("t"), symbol.sym("xp", 2), symbol.sym("u")
    plant = ca.Function(
        "lin_plant", [t, xp, u], [ca.mtimes(ca.DM(A_LIN), xp) + ca.DM(B_LIN) * u], ["t", "xp", "u"], ["dxp"]
    )
    if integral:
        xc = symbol.sym("xc")
        controller = ca.Function(
            "lin_ctrl",
            [t, xp, xc],
            [-ca.dot(ca.DM(K_LIN), xp) - KI_LIN * xc, xp[0] - REF],
            ["t", "xp", "xc"],
            ["u", "dxc"],
        )
    else:
        u_static = -ca.dot(ca.DM(K_LIN), xp)
        controller = ca.Function("lin_ctrl", [t, xp], [u_static], ["t", "xp"], ["u"])
    return ClosedLoopProblem(plant=plant, controller=controller)


def rk4_linear_matrices(h: float) -> tuple[np.ndarray, np.ndarray]:
    """RK4 applied to dx = A x + B u with u constant: x+ = Phi x + Gamma u (by hand)."""
    ha = h * A_LIN
    eye = np.eye(2)
    phi = eye + ha + ha @ ha / 2 + ha @ ha @ ha / 6 + ha @ ha @ ha @ ha / 24
    gamma = h * (eye + ha / 2 + ha @ ha / 6 + ha @ ha @ ha / 24) @ B_LIN
    return phi, gamma


# --- accuracy -----------------------------------------------------------------------------


def test_observed_order_is_four_on_smooth_problem(cache):
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    x0 = [1.0, 0.0, 0.0]
    finals = [sim.run(x0, horizon=1.0, dt=1.0 / n, log_dt=1.0).x_final for n in (100, 200, 400, 800)]
    diffs = [np.max(np.abs(a - b)) for a, b in zip(finals, finals[1:], strict=False)]
    orders = [math.log2(d0 / d1) for d0, d1 in zip(diffs, diffs[1:], strict=False)]
    assert all(3.5 < p < 4.5 for p in orders), orders


def test_agrees_with_solve_ivp(cache):
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    x0 = np.array([1.0, 0.3, -0.2])
    res = sim.run(x0, horizon=0.5, dt=1e-4, log_dt=1e-2)
    ref = solve_ivp(pendulum_numpy, (0.0, 0.5), x0, method="DOP853", t_eval=res.t, rtol=1e-10, atol=1e-12)
    assert ref.success
    np.testing.assert_allclose(res.x, ref.y.T, rtol=0, atol=1e-8)
    # the outputs are the voltage sin(2t) and R*i at the log instants
    np.testing.assert_allclose(res.y[:, 0], np.sin(2 * res.t), atol=1e-15)
    np.testing.assert_allclose(res.y[:, 1], R_RES * res.x[:, 2], atol=1e-15)


@pytest.mark.slow
def test_c_loop_equals_python_reference_with_held_switching_term(cache):
    problem = switching_problem()
    sim = compile_simulator(problem, name="t_switching", cache_dir=cache)
    dt, n = 1e-3, 300
    x0 = np.array([0.05, 0.0])
    res = sim.run(x0, horizon=n * dt, dt=dt)
    assert res.x.shape == (n + 1, 2)
    x = x0.copy()
    expected = [x]
    for k in range(n):
        x = reference_step(problem, k * dt, x, dt)
        expected.append(x)
    np.testing.assert_allclose(res.x, np.array(expected), rtol=0, atol=1e-12)
    # the switching surface was reached and crossed many times: the hold was exercised
    assert np.count_nonzero(np.diff(np.sign(res.x[:, 0]))) > 50
    np.testing.assert_allclose(res.y[:, 0], K_SW * np.sign(res.x[:, 0]), atol=0)


def test_chattering_amplitude_is_order_dt(cache):
    sim = compile_simulator(switching_problem(), name="t_switching", cache_dir=cache)
    amplitude = []
    for dt in (1e-3, 5e-4):
        res = sim.run([0.05, 0.0], horizon=0.3, dt=dt)
        amplitude.append(np.max(np.abs(res.x[res.t > 0.2, 0])))
    assert amplitude[0] < 2 * K_SW * 1e-3
    assert 1.7 < amplitude[0] / amplitude[1] < 2.3, amplitude


# --- sampled mode -------------------------------------------------------------------------


@pytest.mark.parametrize("sample_every", [1, 5])
def test_sampled_mode_matches_hand_written_recurrence(cache, sample_every):
    sim = compile_simulator(linear_sampled_problem(), name="t_linear", cache_dir=cache)
    dt = 1e-3
    ts = sample_every * dt
    samples = 200
    res = sim.run([1.0, 0.0, 0.0], horizon=samples * ts, dt=dt, log_dt=ts, mode="sampled", sample_dt=ts)
    phi, gamma = rk4_linear_matrices(dt)
    phi_m = np.linalg.matrix_power(phi, sample_every)
    gamma_m = sum(np.linalg.matrix_power(phi, i) for i in range(sample_every)) @ gamma
    xp, xc = np.array([1.0, 0.0]), 0.0
    rows = [np.array([*xp, xc])]
    for _ in range(samples):
        u = -K_LIN @ xp - KI_LIN * xc
        xp, xc = phi_m @ xp + gamma_m * u, xc + ts * (xp[0] - REF)
        rows.append(np.array([*xp, xc]))
    np.testing.assert_allclose(res.x, np.array(rows), rtol=0, atol=1e-12)
    assert res.sample_dt == pytest.approx(ts) and res.mode == "sampled"


def test_sampled_with_sample_dt_equal_dt_is_continuous_zoh(cache):
    sampled = linear_sampled_problem(integral=False, symbol=ca.SX)
    zoh = ClosedLoopProblem(rhs=sampled.plant, hold=sampled.controller)
    sim_s = compile_simulator(sampled, name="t_static_sampled", cache_dir=cache)
    sim_c = compile_simulator(zoh, name="t_static_zoh", cache_dir=cache)
    a = sim_s.run([1.0, -0.5], horizon=0.5, dt=1e-3, sample_dt=1e-3)
    b = sim_c.run([1.0, -0.5], horizon=0.5, dt=1e-3)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-14)


@pytest.mark.parametrize("expand", [True, False])
def test_sampled_c_loop_equals_python_reference(cache, expand):
    problem = linear_sampled_problem()
    sim = compile_simulator(problem, name=f"t_linear_{expand}", cache_dir=cache, expand=expand)
    dt, m = 1e-3, 4
    res = sim.run([1.0, 0.0, 0.0], horizon=40 * m * dt, dt=dt, log_dt=m * dt, sample_dt=m * dt)
    x = np.array([1.0, 0.0, 0.0])
    for j in range(40):
        x = reference_step(problem, j * m * dt, x, dt, mode="sampled", sample_every=m)
        np.testing.assert_allclose(res.x[j + 1], x, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_chunking_does_not_change_the_result(cache, mode):
    if mode == "sampled":
        sim = compile_simulator(linear_sampled_problem(), name="t_linear", cache_dir=cache)
        x0, extra = [1.0, 0.0, 0.0], {"sample_dt": 3e-3}
    else:
        sim = compile_simulator(switching_problem(), name="t_switching", cache_dir=cache)
        x0, extra = [0.05, 0.0], {}
    one = sim.run(x0, horizon=0.101, dt=1e-3, log_dt=2e-3, chunks=1, **extra)
    many = sim.run(x0, horizon=0.101, dt=1e-3, log_dt=2e-3, chunks=7, **extra)
    np.testing.assert_array_equal(one.x, many.x)
    np.testing.assert_array_equal(one.x_final, many.x_final)


# --- divergence ---------------------------------------------------------------------------


def exponential_problem() -> ClosedLoopProblem:
    t, x = ca.SX.sym("t"), ca.SX.sym("x")
    return ClosedLoopProblem(rhs=ca.Function("grow", [t, x], [x], ["t", "x"], ["dx"]))


def test_divergence_names_time_and_keeps_partial_log(cache):
    sim = compile_simulator(exponential_problem(), name="t_grow", cache_dir=cache)
    with pytest.raises(SimulationDiverged) as info:
        sim.run([1.0], horizon=10.0, dt=1e-3, log_dt=0.1, bound=1e3)
    exc = info.value
    assert math.log(1e3) < exc.t < math.log(1e3) + 2e-3  # exp(t) crosses 1000 at t = 6.9078
    assert f"t={exc.t:.9g}" in str(exc) and "x[0]=" in str(exc) and "bound 1000" in str(exc)
    assert exc.components == (0,) and exc.state[0] > 1e3
    partial = exc.result
    assert len(partial.t) == 70 and partial.t[-1] == pytest.approx(6.9)  # rows 0, 0.1, ..., 6.9
    assert np.all(np.abs(partial.x) <= 1e3)
    np.testing.assert_allclose(partial.x[:, 0], np.exp(partial.t), rtol=1e-9)
    assert partial.steps == exc.step - 1 and partial.x_final[0] <= 1e3
    again = pickle.loads(pickle.dumps(exc))  # sweeps may raise it in a worker process
    assert str(again) == str(exc) and again.step == exc.step and len(again.result.t) == 70


def test_nan_is_detected_even_without_bound(cache):
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 2)
    root = ca.Function("root", [t, x], [ca.vertcat(-1, ca.sqrt(x[0]))], ["t", "x"], ["dx"])
    problem = ClosedLoopProblem(rhs=root)
    sim = compile_simulator(problem, name="t_root", cache_dir=cache)
    with pytest.raises(SimulationDiverged, match=r"x\[1\]=nan") as info:
        sim.run([1.0, 0.0], horizon=2.0, dt=1e-2, bound=math.inf)
    assert info.value.components == (1,)
    assert 0.99 < info.value.t < 1.02  # sqrt of a negative x[0] once x[0] = 1 - t < 0


def test_per_component_bound(cache):
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    with pytest.raises(SimulationDiverged) as info:
        sim.run([1.0, 0.0, 0.0], horizon=1.0, dt=1e-3, bound=[np.inf, 0.5, np.inf])
    assert info.value.components == (1,)


# --- memory and rounding ------------------------------------------------------------------


def test_log_is_sized_by_rows_not_steps(cache):
    t, x = ca.SX.sym("t"), ca.SX.sym("x")
    sim = compile_simulator(
        ClosedLoopProblem(rhs=ca.Function("lag", [t, x], [-x + ca.sin(t)])), name="t_lag", cache_dir=cache
    )
    res = sim.run([0.0], horizon=1.0, dt=1e-6, log_dt=1e-3)
    assert res.steps == 1_000_000
    assert res.t.shape == (1001,) and res.x.shape == (1001, 1) and res.y.shape == (1001, 0)
    assert res.x.nbytes == 1001 * 8
    exact = 0.5 * (np.sin(res.t) - np.cos(res.t) + np.exp(-res.t))
    np.testing.assert_allclose(res.x[:, 0], exact, atol=1e-12)
    assert res.t_final == pytest.approx(1.0)
    assert res.wall_s < 5.0


def test_horizon_rounding_and_final_state(cache):
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    assert sim.run([1.0, 0, 0], horizon=0.1, dt=1e-5, log_dt=0.1).steps == 10_000  # no spurious extra step
    res = sim.run([1.0, 0, 0], horizon=0.0105, dt=1e-3, log_dt=5e-3)
    assert res.steps == 11 and res.t_final == pytest.approx(0.011)  # rounded up
    np.testing.assert_allclose(res.t, [0.0, 0.005, 0.010])
    assert not np.array_equal(res.x[-1], res.x_final)


def test_build_is_cached(cache):
    first = compile_simulator(switching_problem(), name="t_cache", cache_dir=cache)
    second = compile_simulator(switching_problem(), name="t_cache", cache_dir=cache)
    assert second.cached and second.library == first.library
    assert (first.library.parent / "t_cache.c").is_file()


# --- bad inputs ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, r"dt=0\.0"),
        ({"dt": -1e-3}, r"dt=-0\.001"),
        ({"dt": math.nan}, r"dt=nan"),
        ({"horizon": -1.0}, r"horizon=-1\.0"),
        ({"horizon": math.inf}, r"horizon=inf"),
        ({"log_dt": 1.5e-3}, r"log_dt=0\.0015 is not an integer multiple of dt=0\.001"),
        ({"log_dt": 0.0}, r"log_dt=0\.0"),
        ({"sample_dt": 2e-3}, r"sample_dt=0\.002 is only meaningful with mode='sampled'"),
        ({"mode": "euler"}, r"mode='euler'"),
        ({"mode": "sampled"}, r"mode='sampled' is not available"),
        ({"x0": [1.0, 0.0]}, r"x0 has shape \(2,\), expected \(3,\)"),
        ({"x0": [1.0, math.nan, 0.0]}, r"x0 has non-finite entries at indices \[1\]"),
        ({"x0": [2e6, 0.0, 0.0]}, r"x0 violates the divergence bound at indices \[0\]"),
        ({"bound": -1.0}, r"bound=\[-1\. -1\. -1\.\] must be positive"),
        ({"bound": [1.0, 2.0]}, r"bound has shape \(2,\)"),
        ({"chunks": 0}, r"chunks=0"),
        ({"log_dt": 1e-9}, r"log_dt=1e-09 is not an integer multiple"),
    ],
)
def test_bad_run_arguments(cache, kwargs, match):
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    args = {"x0": [1.0, 0.0, 0.0], "horizon": 0.01, "dt": 1e-3}
    args.update(kwargs)
    x0 = args.pop("x0")
    with pytest.raises(ValueError, match=match):
        sim.run(x0, **args)


def test_sampled_mode_needs_sample_dt(cache):
    sim = compile_simulator(linear_sampled_problem(), name="t_linear", cache_dir=cache)
    with pytest.raises(ValueError, match="needs sample_dt"):
        sim.run([1.0, 0.0, 0.0], horizon=0.01, dt=1e-3)
    with pytest.raises(ValueError, match=r"sample_dt=0\.0025 is not an integer multiple"):
        sim.run([1.0, 0.0, 0.0], horizon=0.01, dt=1e-3, sample_dt=2.5e-3)


def test_bad_problems():
    t, x, s = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("s", 2)
    rhs = ca.Function("f", [t, x, s], [x + s], ["t", "x", "s"], ["dx"])
    with pytest.raises(ValueError, match=r"takes held quantities s\[2\] but no hold"):
        ClosedLoopProblem(rhs=rhs)
    bad_hold = ca.Function("h", [t, x], [ca.sign(x[0])], ["t", "x"], ["s"])
    with pytest.raises(ValueError, match=r"output 0 \('s'\) has size 1, expected 2"):
        ClosedLoopProblem(rhs=rhs, hold=bad_hold)
    with pytest.raises(ValueError, match=r"output 0 \('o0'\) has size 1, expected 2"):
        ClosedLoopProblem(rhs=ca.Function("g", [t, x], [x[0]]))
    with pytest.raises(ValueError, match="no mode"):
        ClosedLoopProblem()
    with pytest.raises(TypeError, match="rhs must be a casadi.Function"):
        ClosedLoopProblem(rhs=lambda t, x: x)  # type: ignore[arg-type]  # the wrong type on purpose: the refusal is tested
    with pytest.raises(ValueError, match="plant is given without controller"):
        ClosedLoopProblem(plant=linear_sampled_problem().plant)
    lin = linear_sampled_problem()
    with pytest.raises(ValueError, match=r"nx = 2 but the sampled mode has nxp \+ nxc = 2 \+ 1 = 3"):
        ClosedLoopProblem(rhs=ca.Function("g", [t, x], [x]), plant=lin.plant, controller=lin.controller)
    with pytest.raises(ValueError, match="name='bad name'"):
        compile_simulator(lin, name="bad name")


# --- modes, progress, threads -------------------------------------------------------------


def test_problem_with_both_modes(cache):
    lin = linear_sampled_problem(integral=False, symbol=ca.SX)
    both = ClosedLoopProblem(rhs=lin.plant, hold=lin.controller, plant=lin.plant, controller=lin.controller)
    assert both.modes == ("continuous", "sampled") and both.nx == 2 and both.ns == 1 and both.nu == 1
    sim = compile_simulator(both, name="t_both", cache_dir=cache)
    default = sim.run([1.0, 0.0], horizon=0.01, dt=1e-3)
    assert default.mode == "continuous"
    a = sim.run([1.0, 0.0], horizon=0.01, dt=1e-3, mode="continuous")
    np.testing.assert_array_equal(default.x, a.x)
    b = sim.run([1.0, 0.0], horizon=0.01, dt=1e-3, mode="sampled", sample_dt=1e-3)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-14)


def test_progress_bar_goes_to_stderr(cache, capsys):
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    sim.run([1.0, 0.0, 0.0], horizon=0.01, dt=1e-4, progress=True, chunks=10)
    captured = capsys.readouterr()
    assert captured.out == "" and "t_pendulum" in captured.err


def test_a_progress_bar_does_not_split_a_run_into_100_calls(cache, capsys):
    """With a bar the calls grow as without one (tqdm redraws at most every 0.1 s): a short run takes
    a few calls, not 100, and is the same run bit for bit as one call; the bar still shows."""
    sim = compile_simulator(pendulum_problem(), name="t_pendulum", cache_dir=cache)
    calls = []
    real = sim._lib.rled_sim_run

    def counted(*args):
        calls.append(args[2])  # the chunk's step count
        return real(*args)

    sim._lib.rled_sim_run = counted
    try:
        shown = sim.run([1.0, 0.0, 0.0], horizon=1.0, dt=1e-4, progress=True)
    finally:
        sim._lib.rled_sim_run = real
    assert "t_pendulum" in capsys.readouterr().err
    assert sum(calls) == 10_000 and calls[0] == 100 and len(calls) < 20, calls
    one = sim.run([1.0, 0.0, 0.0], horizon=1.0, dt=1e-4, chunks=1)
    np.testing.assert_array_equal(one.x, shown.x)


def test_concurrent_runs_from_threads(cache):
    from concurrent.futures import ThreadPoolExecutor

    sim = compile_simulator(switching_problem(), name="t_switching", cache_dir=cache)

    def run(j: int) -> np.ndarray:
        return sim.run([0.05 * j, 0.0], horizon=0.2, dt=1e-4, log_dt=1e-2).x

    serial = [run(j) for j in range(4)]
    with ThreadPoolExecutor(max_workers=4) as pool:
        threaded = list(pool.map(run, range(4)))
    for a, b in zip(serial, threaded, strict=False):
        np.testing.assert_array_equal(a, b)
