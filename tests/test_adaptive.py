"""The adaptive scheme: ROS34PW2 and Rodas5P (rled.codegen.schemes) with error control in the compiled driver.

Oracles: the W-method's order 3 by step halving with a matrix T that is not the Jacobian (the
W-property the driver relies on), the C loop against the NumPy step of the same table, a closed
form (the R-L circuit), SciPy's Radau at tight tolerances and RK4 at 5e-6 s on the paper's
boundary-layer loop, and the constant-folded library against the parametric one.
"""

from __future__ import annotations

import json
import subprocess

import casadi as ca
import numpy as np
import pytest
from support import run_rled

from rled.codegen.schemes import ROS34PW2
from rled.codegen.sim_problem import ClosedLoopProblem, stiff_rows
from rled.codegen.simulator import SimulationError, compile_simulator


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory):
    return tmp_path_factory.mktemp("adaptive_cache")


def _lagged_pendulum() -> tuple[ca.Function, np.ndarray]:
    """A pendulum driven through a stiff lag (rate 1e3 1/s) coupled back to the velocity."""
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 3)
    dx = ca.vertcat(x[1], -9.81 * ca.sin(x[0]) - 0.1 * x[1] + x[2], 1e3 * (ca.sin(5 * t) - x[2] - 0.5 * x[1]))
    return ca.Function("lag", [t, x], [dx], ["t", "x"], ["dx"]), np.array([0.4, 0.0, 0.1])


def _pendulum_numpy(t: float, x: np.ndarray) -> np.ndarray:
    """The lagged pendulum's right-hand side written out in NumPy."""
    return np.array([x[1], -9.81 * np.sin(x[0]) - 0.1 * x[1] + x[2], 1e3 * (np.sin(5 * t) - x[2] - 0.5 * x[1])])


def _pendulum_jacobian(x: np.ndarray) -> np.ndarray:
    """Its Jacobian by hand."""
    return np.array([[0.0, 1.0, 0.0], [-9.81 * np.cos(x[0]), -0.1, 1.0], [0.0, -500.0, -1e3]])


@pytest.mark.slow
def test_table_is_order_three_for_any_w_matrix():
    """The NumPy step of ROS34PW2: order 3 with T = J, with T = 0 (explicit) and with a wrong T."""
    _, x0 = _lagged_pendulum()
    wrong = np.array([[0.0, 3.0, 0.0], [-1.0, -2.0, 0.0], [0.0, 0.0, -700.0]])
    for label, t_matrix in (("exact", None), ("zero", np.zeros((3, 3))), ("wrong", wrong)):
        finals = []
        for k in range(8, 12):  # h = 0.2 / 2^k: lambda*h from 0.8 down to 0.1
            h, x = 0.2 / 2**k, x0.copy()
            for i in range(2**k):
                T = _pendulum_jacobian(x) if t_matrix is None else t_matrix
                x, _ = ROS34PW2.step(_pendulum_numpy, i * h, x, h, T)
            finals.append(x)
        diffs = [np.abs(a - b).max() for a, b in zip(finals, finals[1:], strict=False)]
        orders = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
        assert np.all(orders > 2.7) and orders[-1] > 2.85 and np.all(orders < 3.6), (label, diffs, orders)


def test_embedded_estimate_is_order_two():
    """The error estimate of one step shrinks like h^3 (an order-2 embedded solution)."""
    _, x0 = _lagged_pendulum()
    T = np.diag([0.0, 0.0, -1e3])
    errs = [np.abs(ROS34PW2.step(_pendulum_numpy, 0.0, x0, 1e-3 / 2**k, T)[1]).max() for k in range(3, 7)]
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(slopes > 2.7) and np.all(slopes < 3.3), (errs, slopes)


def test_c_loop_takes_the_numpy_steps(cache):
    """Loose tolerance, substep capped at and started from dt: the C loop's steps are the table's
    NumPy steps with T = the stiff rows' Jacobian (row 2) and 0 elsewhere."""
    rhs, x0 = _lagged_pendulum()
    problem = ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(2, 3)), stiff_row=2)
    sim = compile_simulator(problem, name="adaptive_lag", cache_dir=cache)
    dt = 2e-3
    res = sim.run(x0, horizon=20 * dt, dt=dt, rtol=0.5, atol=0.5, max_substep=dt, first_substep=dt)
    assert res.substeps == 20 and res.rejected == 0
    tt, xx = ca.SX.sym("t"), ca.SX.sym("x", 3)
    jac = ca.Function("lag_jacobian", [tt, xx], [ca.jacobian(rhs(tt, xx), xx)])
    x, expected, age = x0.copy(), [x0.copy()], 4
    for k in range(20):
        if age == 4:  # the driver evaluates T every 4 accepted substeps
            T = np.zeros((3, 3))
            T[2] = np.asarray(jac(k * dt, x))[2]
            age = 0
        x, _ = ROS34PW2.step(lambda t, y: np.asarray(rhs(t, y)).ravel(), k * dt, x, dt, T)
        age += 1
        expected.append(x)
    np.testing.assert_allclose(res.x, np.array(expected), rtol=0, atol=1e-12)


def test_rl_circuit_meets_its_tolerance(cache):
    """L dI/dt = V - R I from I0: the adaptive run stays within a small multiple of its tolerance
    of the closed form, tighter tolerances are closer, and the substeps grow once settled."""
    L, R, V, I0 = 2e-3, 40.0, 12.0, -1.0
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 1)
    rhs = ca.Function("rl", [t, x], [(V - R * x) / L], ["t", "x"], ["dx"])
    sim = compile_simulator(
        ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(1)), stiff_row=0), name="adaptive_rl", cache_dir=cache
    )
    errors = {}
    for rtol in (1e-4, 1e-6, 1e-8):
        res = sim.run([I0], horizon=0.01, dt=1e-3, rtol=rtol)
        exact = V / R + (I0 - V / R) * np.exp(-R / L * res.t)
        errors[rtol] = np.abs(res.x[:, 0] - exact).max()
        assert errors[rtol] < 10 * rtol, errors
    assert errors[1e-8] < errors[1e-6] < errors[1e-4], errors
    assert sim.run([I0], horizon=1.0, dt=0.1, rtol=1e-6).substeps < 400  # L/R = 50 us, yet few steps


def test_chunks_do_not_change_the_run(cache):
    """The substep, its counters and T carry across the C calls: one call or 37, bit-identical."""
    rhs, x0 = _lagged_pendulum()
    problem = ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(2, 3)), stiff_row=2)
    sim = compile_simulator(problem, name="adaptive_lag", cache_dir=cache)
    one = sim.run(x0, horizon=1.0, dt=1e-3, rtol=1e-6, chunks=1)
    many = sim.run(x0, horizon=1.0, dt=1e-3, rtol=1e-6, chunks=37)
    assert np.array_equal(one.x, many.x) and (one.substeps, one.rejected) == (many.substeps, many.rejected)
    assert one.substeps > 1000  # the test covers many carried substeps


def test_calls_grown_by_time_do_not_change_the_run(cache):
    """Without chunks and a progress bar the C calls grow to about CALL_SECONDS each: the same run
    as one call, bit for bit, and wall_s is the time inside the calls."""
    rhs, x0 = _lagged_pendulum()
    problem = ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(2, 3)), stiff_row=2)
    sim = compile_simulator(problem, name="adaptive_lag", cache_dir=cache)
    one = sim.run(x0, horizon=2.0, dt=1e-3, rtol=1e-7, chunks=1)
    grown = sim.run(x0, horizon=2.0, dt=1e-3, rtol=1e-7, progress=False)
    assert np.array_equal(one.x, grown.x) and (one.substeps, one.rejected) == (grown.substeps, grown.rejected)
    assert 0.0 < grown.wall_s


def test_refusals_and_a_collapsing_substep(cache):
    rhs, x0 = _lagged_pendulum()
    problem = ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(2, 3)), stiff_row=2)
    sim = compile_simulator(problem, name="adaptive_lag", cache_dir=cache)
    for kwargs, message in (
        ({"rtol": float("nan")}, "rtol=nan must be a number in (0, 1)"),
        ({"rtol": 1.5}, "rtol=1.5 must be"),
        ({"rtol": 1e-6, "atol": -1.0}, "atol=-1.0 must be"),
        ({"atol": 1e-6}, "given without rtol"),
        ({"rtol": 1e-6, "max_substep": 0.0}, "max_substep=0.0 must be"),
    ):
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
            sim.run(x0, horizon=0.01, dt=1e-3, **kwargs)
    with pytest.raises(ValueError, match="stiff_row=2"):
        ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(1, 3)), stiff_row=2)
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 1)
    cliff = ca.Function("cliff", [t, x], [ca.if_else(x > 0.5, -1.0, np.nan)], ["t", "x"], ["dx"])
    broken = compile_simulator(ClosedLoopProblem(rhs=cliff), name="adaptive_cliff", cache_dir=cache)
    with pytest.raises(SimulationError, match="the adaptive substep fell to .* near t=0.5"):
        broken.run([1.0], horizon=1.0, dt=0.1, rtol=1e-6)


@pytest.mark.slow
def test_sgn_and_sampled_problems_are_refused(derived_robot, cache):
    from rled.controllers import build_law, closed_loop
    from rled.studies.scenario.model import paper_scenario
    from rled.studies.simulate.law_simulator import problem_of

    _, dynamics = derived_robot("two_link_benchmark")
    scenario = paper_scenario()
    loop = closed_loop(dynamics, build_law("full", dynamics, scenario.gains), scenario.build_reference(2))
    with pytest.raises(ValueError, match="scheme 'adaptive' needs a smooth law; 'full' switches"):
        problem_of(loop, "implicit", "adaptive")
    sim = compile_simulator(problem_of(loop, "implicit", "exponential"), name="adaptive_sgn", cache_dir=cache)
    x0 = loop.initial_state(np.asarray(scenario.q0))
    with pytest.raises(ValueError, match="holds a switching vector"):
        sim.run(x0, horizon=1e-3, dt=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="the adaptive scheme integrates the continuous mode"):
        sim.run(x0, horizon=1e-3, dt=1e-4, rtol=1e-4, mode="sampled", sample_dt=1e-4)


# --- the paper's boundary-layer loop -----------------------------------------------------


@pytest.fixture(scope="module")
def boundary_layer(derived_robot, cache):
    from rled.controllers import build_law, closed_loop
    from rled.studies.scenario.model import paper_scenario
    from rled.studies.simulate.law_simulator import problem_of

    _, dynamics = derived_robot("two_link_benchmark")
    scenario = paper_scenario()
    loop = closed_loop(
        dynamics,
        build_law("full", dynamics, scenario.gains.replace(epsilon=50.0)),
        scenario.build_reference(dynamics.n),
    )
    adaptive = compile_simulator(problem_of(loop, "implicit", "adaptive"), name="paper_bl_adaptive", cache_dir=cache)
    rk4 = compile_simulator(problem_of(loop, "implicit", "rk4"), name="paper_bl_rk4", cache_dir=cache)
    return loop, loop.initial_state(np.asarray(scenario.q0)), adaptive, rk4


@pytest.mark.slow
def test_boundary_layer_agrees_with_radau_at_the_default_tolerance(boundary_layer):
    from test_schemes import radau_reference

    from rled.studies.scenario.model import DEFAULT_RTOL

    loop, x0, adaptive, _ = boundary_layer
    horizon = 0.05
    res = adaptive.run(x0, horizon=horizon, dt=1e-3, rtol=DEFAULT_RTOL)
    ref = radau_reference(loop, x0, horizon, res.t)
    n = loop.n
    q_err = np.rad2deg(np.abs(res.x[:, :n] - ref.y[:n].T).max())
    i_err = np.abs(res.x[:, 2 * n : 3 * n] - ref.y[2 * n : 3 * n].T).max()
    assert q_err < 2e-3 and i_err < 0.1, (q_err, i_err)
    assert res.substeps < 0.05 / 2e-5 / 2, res.substeps  # fewer than half the exponential scheme's steps


@pytest.mark.slow
def test_boundary_layer_error_follows_the_tolerance(boundary_layer):
    """Against SciPy's Radau at 1e-10 over 0.2 s: rtol 1e-4 within 0.005 deg, and 100x tighter is >= 20x
    closer. (RK4 at 5e-6 s, the oracle before Rodas5P, is itself 6.3e-6 deg off Radau here: too
    coarse for the default method's 1.9e-6 deg at rtol 1e-6.)"""
    from test_schemes import radau_reference

    loop, x0, adaptive, _ = boundary_layer
    n = loop.n
    err = {}
    for rtol in (1e-4, 1e-6):
        res = adaptive.run(x0, horizon=0.2, dt=1e-3, rtol=rtol)
        ref = radau_reference(loop, x0, 0.2, res.t)
        err[rtol] = np.rad2deg(np.abs(res.x[:, :n] - ref.y[:n].T).max())
    assert err[1e-4] < 5e-3 and err[1e-6] < err[1e-4] / 20, err


@pytest.mark.slow
def test_parametric_adaptive_matches_the_folded_library(derived_robot):
    """The same boundary-layer scenario on the parametric library and on the folded one, both
    adaptive at a tight tolerance: equal to 1e-6 of each state's scale (the substep sequences
    may differ, so not bit for bit)."""
    from rled.controllers import Gains
    from rled.studies.scenario.model import paper_scenario
    from rled.studies.simulate.parametric_simulator import ParametricSimulator
    from rled.studies.simulate.run import run_scenario

    _, dynamics = derived_robot("two_link_benchmark")
    scenario = paper_scenario(horizon=0.05, laws=("full",), gains=Gains.paper(epsilon=50.0), rtol=1e-8)
    assert scenario.scheme == "adaptive"
    sim = ParametricSimulator.build(scenario, "full", dynamics)
    result = sim.run(sim.parameters())
    folded = run_scenario(scenario, dynamics).runs["full"].result
    assert result.rtol == folded.rtol == 1e-8 and result.substeps > 0
    n = dynamics.n
    got = np.hstack([result.x[:, : 3 * n]])
    want = folded.x[:, : 3 * n]
    scale = np.maximum(np.abs(want).max(axis=0), 1e-12)
    assert np.max(np.abs(got - want) / scale) < 1e-6


def test_scenario_default_scheme_follows_the_laws():
    from rled.controllers import Gains
    from rled.studies.scenario.model import DEFAULT_LOG_DT, paper_scenario

    sgn = paper_scenario()
    assert sgn.scheme == "exponential"
    smooth = sgn.replace(gains=Gains.paper(epsilon=50.0))
    assert smooth.scheme == "adaptive" and smooth.dt == DEFAULT_LOG_DT
    assert smooth.refined().rtol == smooth.rtol / 10 and smooth.refined().dt == smooth.dt
    assert smooth.replace(gains=Gains.paper()).scheme == "exponential"  # back to sgn: back to the fixed step
    assert smooth.replace(mode="sampled", sample_dt=1e-4).scheme == "exponential"
    assert smooth.replace(scheme="exponential").dt == 2e-5
    assert paper_scenario(laws=("torque_level",)).scheme == "adaptive"  # no switching term at all
    assert sgn.replace(laws=("torque_level",)).scheme == "adaptive"
    assert sgn.only("torque_level").scheme == "exponential"  # a law run alone keeps the scenario's scheme
    with pytest.raises(ValueError, match=r"needs smooth laws, and \['full'"):
        paper_scenario(laws=("full",), scheme="adaptive")
    for bad in (0.0, 1e-13, 1.0, float("nan")):
        with pytest.raises(ValueError, match=f"rtol={bad!r} must be a number in"):
            smooth.replace(rtol=bad)


def _rled(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return run_rled(*args, timeout=timeout)


@pytest.mark.slow
def test_cli_boundary_layer_runs_adaptive_and_checks_by_tolerance(tmp_path):
    out = tmp_path / "bl"
    proc = _rled(
        "simulate",
        "--robot",
        "two_link_benchmark",
        "--laws",
        "full",
        "--epsilon",
        "50",
        "--horizon",
        "0.1",
        "--check-step",
        "--out",
        str(out),
        "--no-progress",
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"]["scheme"] == "adaptive" and metrics["scenario"]["rtol"] == 1e-4
    law = metrics["laws"]["full"]
    assert law["steps"] == 100 and law["substeps"] > 0 and law["rtol"] == 1e-4  # Rodas5P crosses the grid
    check = metrics["step_halving"]["laws"]["full"]
    assert (check["rtol"], check["rtol_refined"]) == (1e-4, 1e-5) and check["holds"] is True
    report = (out / "report.md").read_text()
    assert "Rodas5P" in report and "ROS34PW2" in report and "rtol 0.0001 vs 1e-05: holds" in report


@pytest.mark.parametrize(
    "args,message",
    [
        (("--rtol", "1e-6"), "--rtol 1e-06 sets the adaptive scheme's tolerance, but this run uses the exponential"),
        (("--scheme", "adaptive"), "needs smooth laws, and ['full']"),
        (("--scheme", "adaptive", "--epsilon", "50", "--sampled", "1e-3"), "integrates the continuous mode"),
        (("--epsilon", "50", "--rtol", "2"), "rtol=2.0 must be a number in [1e-12, 1)"),
        (("--epsilon", "50", "--rtol", "nan"), "rtol=nan must be a number in"),
    ],
)
@pytest.mark.slow
def test_cli_refuses_adaptive_misuse(tmp_path, args, message):
    out = tmp_path / "out"
    proc = _rled(
        "simulate",
        "--robot",
        "two_link_benchmark",
        "--laws",
        "full",
        "--horizon",
        "0.01",
        "--out",
        str(out),
        "--no-progress",
        *args,
        timeout=120,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert message in proc.stderr, proc.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "law", ["simplified", "torque_level", "torque_level_desired_velocity", "torque_level_resistive"]
)
@pytest.mark.slow
def test_every_law_with_a_boundary_layer_runs_adaptive(derived_robot, cache, law):
    """The other laws with epsilon = 50 A from the paper's start (where the norms of (16)-(18) have
    their kink at zero: a Jacobian entry there is NaN, left out of W) within 2e-3 deg of Radau."""
    from test_schemes import radau_reference

    from rled.controllers import build_law, closed_loop
    from rled.studies.scenario.model import DEFAULT_RTOL, paper_scenario
    from rled.studies.simulate.law_simulator import problem_of

    _, dynamics = derived_robot("two_link_benchmark")
    scenario = paper_scenario()
    loop = closed_loop(
        dynamics, build_law(law, dynamics, scenario.gains.replace(epsilon=50.0)), scenario.build_reference(dynamics.n)
    )
    sim = compile_simulator(problem_of(loop, "implicit", "adaptive"), name=f"bl_{law}_adaptive", cache_dir=cache)
    x0 = loop.initial_state(np.asarray(scenario.q0))
    res = sim.run(x0, horizon=0.02, dt=1e-3, rtol=DEFAULT_RTOL)
    ref = radau_reference(loop, x0, 0.02, res.t)
    assert np.rad2deg(np.abs(res.x[:, :2] - ref.y[:2].T).max()) < 2e-3


@pytest.mark.parametrize("options", [{}, {"norm": "rms", "dense": True}])
def test_c_loop_follows_the_numpy_reference_of_its_control(cache, options, monkeypatch):
    """At a working tolerance (substeps chosen by the error test, rejections, PI control, T lagged,
    and with the options the dense output across the grid): the C loop's grid states are the NumPy
    reference's (rled.codegen.schemes.adaptive_run) to round-off."""
    from rled.codegen import simulator
    from rled.codegen.schemes import adaptive_run

    chosen = {**simulator.ADAPTIVE_OPTIONS, **options}
    monkeypatch.setattr(simulator, "ADAPTIVE_OPTIONS", chosen)
    rhs, x0 = _lagged_pendulum()
    problem = ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(2, 3)), stiff_row=2)
    sim = compile_simulator(problem, name="adaptive_lag", cache_dir=cache)
    dt, steps, h0 = 1e-2, 30, 1e-4
    res = sim.run(x0, horizon=steps * dt, dt=dt, rtol=1e-5, first_substep=h0)
    tt, xx = ca.SX.sym("t"), ca.SX.sym("x", 3)
    jac = ca.Function("lag_jacobian", [tt, xx], [ca.jacobian(rhs(tt, xx), xx)])

    def t_matrix(t, x):
        T = np.zeros((3, 3))
        T[2] = np.asarray(jac(t, x))[2]
        return T

    want, accepted, rejected = adaptive_run(
        lambda t, y: np.asarray(rhs(t, y)).ravel(),
        t_matrix,
        x0,
        dt,
        steps,
        1e-5,
        1e-5,
        h0,
        norm=str(chosen["norm"]),
        controller=str(chosen["controller"]),
        dense=bool(chosen["dense"]),
    )
    assert (res.substeps, res.rejected) == (accepted, rejected) and accepted > steps
    np.testing.assert_allclose(res.x, want, rtol=0, atol=1e-11)


def test_full_jacobian_block_follows_the_numpy_reference(cache):
    """T = the whole Jacobian (a stiff block of every row): the driver's sparse LU, its order of
    pivots and its replayed elimination give the NumPy reference's steps (numpy.linalg.solve)."""
    from rled.codegen.schemes import adaptive_run

    rhs, x0 = _lagged_pendulum()
    problem = ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(0, 3)), stiff_row=0)
    sim = compile_simulator(problem, name="adaptive_lag_full", cache_dir=cache)
    dt, steps, h0 = 1e-2, 30, 1e-4
    res = sim.run(x0, horizon=steps * dt, dt=dt, rtol=1e-6, first_substep=h0)
    want, accepted, rejected = adaptive_run(
        lambda t, y: np.asarray(rhs(t, y)).ravel(),
        lambda t, x: _pendulum_jacobian(x),
        x0,
        dt,
        steps,
        1e-6,
        1e-6,
        h0,
        norm="max",
        controller="elementary",
        dense=False,
    )
    assert (res.substeps, res.rejected) == (accepted, rejected) and accepted > steps
    np.testing.assert_allclose(res.x, want, rtol=0, atol=1e-11)


def _rodas_problem() -> tuple[ClosedLoopProblem, ca.Function, np.ndarray]:
    """The lagged pendulum for Rodas5P: the whole Jacobian and df/dt in ``stiff``."""
    from rled.codegen.sim_problem import rosenbrock_jacobian

    rhs, x0 = _lagged_pendulum()
    return ClosedLoopProblem(rhs=rhs, stiff=rosenbrock_jacobian(rhs), method="rodas5p"), rhs, x0


def _pendulum_time_derivative(t: float) -> np.ndarray:
    """d rhs / d t of the lagged pendulum by hand (its forcing sin(5 t))."""
    return np.array([0.0, 0.0, 5e3 * np.cos(5 * t)])


def _forced_decay(t: float, x: np.ndarray) -> np.ndarray:
    """A mildly stiff, time-dependent test problem (Prothero-Robinson with a nonlinear coupling)."""
    return np.array([-50.0 * (x[0] - np.sin(t)) + np.cos(t) + 0.1 * x[1] ** 2, -x[0] * x[1] + np.cos(2 * t)])


@pytest.mark.slow
def test_rodas5p_is_order_five_and_its_dense_output_order_four():
    """The NumPy step of Rodas5P with the exact J and f_t (by hand): global order 5 by step halving
    against SciPy's Radau at 1e-13, the dense output at mid-step of local order about 4."""
    from scipy.integrate import solve_ivp

    from rled.codegen.schemes import RODAS5P

    def jac(t: float, x: np.ndarray) -> np.ndarray:
        return np.array([[-50.0, 0.2 * x[1]], [-x[1], -x[0]]])

    def f_t(t: float, x: np.ndarray) -> np.ndarray:
        return np.array([50.0 * np.cos(t) - np.sin(t), -2.0 * np.sin(2 * t)])

    x0, horizon = np.array([0.0, 1.0]), 1.0
    ref = solve_ivp(
        _forced_decay, (0.0, horizon), x0, method="Radau", rtol=1e-13, atol=1e-14, jac=jac, dense_output=True
    )
    final, middle = [], []
    for steps in (20, 40, 80, 160):  # 50 h from 2.5 down to 0.3
        h, x, worst = horizon / steps, x0.copy(), 0.0
        for i in range(steps):
            t = i * h
            xn, _, U = RODAS5P.step(_forced_decay, t, x, h, jac(t, x), f_t(t, x))
            worst = max(worst, np.abs(RODAS5P.dense(x, xn, U, 0.5) - ref.sol(t + 0.5 * h)).max())
            x = xn
        final.append(np.abs(x - ref.sol(horizon)).max())
        middle.append(worst)
    orders = np.log2(np.array(final[:-1]) / np.array(final[1:]))
    dense = np.log2(np.array(middle[:-1]) / np.array(middle[1:]))
    assert np.all(orders > 4.6) and orders[-1] > 4.85 and np.all(orders < 5.5), (final, orders)
    assert np.all(dense > 3.0) and dense[-1] > 3.8, (middle, dense)


@pytest.mark.slow
def test_rodas5p_c_loop_takes_the_numpy_steps(cache):
    """Loose tolerance, substep capped at and started from dt: the C loop's steps are Rodas5P's NumPy
    steps with J and f_t evaluated at every step's start."""
    from rled.codegen.schemes import RODAS5P

    problem, rhs, x0 = _rodas_problem()
    sim = compile_simulator(problem, name="adaptive_lag_rodas", cache_dir=cache)
    dt = 2e-3
    res = sim.run(x0, horizon=20 * dt, dt=dt, rtol=0.5, atol=0.5, max_substep=dt, first_substep=dt)
    assert res.substeps == 20 and res.rejected == 0
    x, expected = x0.copy(), [x0.copy()]
    for k in range(20):
        t = k * dt
        x, _, _ = RODAS5P.step(_pendulum_numpy, t, x, dt, _pendulum_jacobian(x), _pendulum_time_derivative(t))
        expected.append(x)
    np.testing.assert_allclose(res.x, np.array(expected), rtol=0, atol=1e-12)


@pytest.mark.slow
def test_rodas5p_dense_output_chunks_and_tolerance(cache):
    """Substeps across the grid (fewer than the grid's steps), one call or 37 bit-identical, and the
    error against Radau at 1e-13 within a small multiple of rtol and shrinking with it."""
    from scipy.integrate import solve_ivp

    problem, _, x0 = _rodas_problem()
    sim = compile_simulator(problem, name="adaptive_lag_rodas", cache_dir=cache)
    one = sim.run(x0, horizon=1.0, dt=1e-3, rtol=1e-6, chunks=1)
    many = sim.run(x0, horizon=1.0, dt=1e-3, rtol=1e-6, chunks=37)
    assert np.array_equal(one.x, many.x) and (one.substeps, one.rejected) == (many.substeps, many.rejected)
    assert 10 < one.substeps < 500, one.substeps
    ref = solve_ivp(
        _pendulum_numpy,
        (0.0, 1.0),
        x0,
        method="Radau",
        t_eval=one.t,
        rtol=1e-13,
        atol=1e-14,
        jac=lambda t, x: _pendulum_jacobian(x),
    )
    err = {}
    for rtol in (1e-5, 1e-7):
        res = sim.run(x0, horizon=1.0, dt=1e-3, rtol=rtol)
        err[rtol] = np.abs(res.x - ref.y.T).max()
        assert err[rtol] < 20 * rtol, err
    assert err[1e-7] < err[1e-5] / 20, err


def test_rodas5p_refusals():
    """Rodas5P needs the whole Jacobian with df/dt; a bad method name is refused by name."""
    rhs, _ = _lagged_pendulum()
    with pytest.raises(ValueError, match="needs the exact Jacobian"):
        ClosedLoopProblem(rhs=rhs, method="rodas5p")
    with pytest.raises(ValueError, match=r"stiff\(t, x\) -> \(J, f_t\)"):
        ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(3)), method="rodas5p")
    with pytest.raises(ValueError, match="must be one of"):
        ClosedLoopProblem(rhs=rhs, stiff=stiff_rows(rhs, range(3)), method="rodas4")
