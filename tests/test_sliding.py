"""The step-ahead (implicit) sign: Filippov's sliding solution without numerical chattering."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from rled.codegen.sim_problem import ClosedLoopProblem, reference_step
from rled.codegen.simulator import compile_simulator
from rled.codegen.sliding import SPLIT_STEPS, equivalent_switched, filippov_hold, implicit_switching_hold


@pytest.fixture()
def toy(tmp_path, monkeypatch):
    """x' = a(t) - rho s with surface sigma = x: reaches 0 at a known time, then slides."""
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    t, x, s = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("s", 1)
    rho = 2.0
    a = 1.0 + 0.5 * ca.sin(3.0 * t)  # |a| < rho: sliding is possible
    dx = ca.vertcat(a - rho * s, x[0])  # x[1] integrates the surface, to see the sliding mode
    rhs = ca.Function("rhs", [t, x, s], [dx], ["t", "x", "s"], ["dx"])
    surface = ca.Function("surface", [t, x], [x[0]], ["t", "x"], ["sigma"])
    outputs = ca.Function("outputs", [t, x, s], [ca.vertcat(s, a / rho)], ["t", "x", "s"], ["y"])
    return rhs, surface, outputs


def test_implicit_hold_slides_exactly(toy):
    rhs, surface, outputs = toy
    hold = implicit_switching_hold(rhs, surface)
    sim = compile_simulator(ClosedLoopProblem(rhs=rhs, hold=hold, outputs=outputs), name="sliding_toy")
    x0 = np.array([-0.5, 0.0])
    result = sim.run(x0, horizon=2.0, dt=1e-3, log_dt=1e-3)
    t, x, y = result.t, result.x, result.y
    reached = t > 0.6  # from -0.5 at speed a + rho >= 2.5: reached before 0.2 s
    assert np.abs(x[reached, 0]).max() < 1e-9, "the surface must be held exactly, without chattering"
    # on the surface s is the equivalent control a/rho (Filippov), here to the step's accuracy
    assert np.abs(y[reached, 0] - y[reached, 1]).max() < 2e-3
    assert np.all(np.abs(y[:, 0]) <= 1.0 + 1e-15)
    # in the reaching phase the sign is saturated, as for sgn
    assert np.all(y[t < 0.1, 0] == -1.0)


def test_held_sign_chatters_where_implicit_does_not(toy):
    rhs, surface, outputs = toy
    held = ca.Function("held", [ca.SX.sym("t"), (xs := ca.SX.sym("x", 2))], [ca.sign(xs[0])])
    sim = compile_simulator(ClosedLoopProblem(rhs=rhs, hold=held, outputs=outputs), name="sliding_toy_held")
    result = sim.run(np.array([-0.5, 0.0]), horizon=2.0, dt=1e-3, log_dt=1e-3)
    late = result.t > 0.6
    amplitude = np.abs(result.x[late, 0]).max()
    assert amplitude > 1e-4  # O(rho dt) chattering of the plain held sign


def test_implicit_hold_matches_python_reference(toy):
    rhs, surface, outputs = toy
    hold = implicit_switching_hold(rhs, surface)
    problem = ClosedLoopProblem(rhs=rhs, hold=hold, outputs=outputs)
    sim = compile_simulator(problem, name="sliding_toy_ref")
    x = np.array([-0.01, 0.0])
    dt = 1e-3
    expected = [x]
    for k in range(50):
        expected.append(reference_step(problem, k * dt, expected[-1], dt))
    result = sim.run(x, horizon=50 * dt, dt=dt, log_dt=dt)
    np.testing.assert_allclose(result.x, np.array(expected), rtol=0, atol=1e-14)


def test_implicit_hold_rejects_mismatched_surface(toy):
    rhs, _, _ = toy
    wrong = ca.Function("wrong", [ca.SX.sym("t"), (xs := ca.SX.sym("x", 2))], [xs])
    with pytest.raises(ValueError, match="surface"):
        implicit_switching_hold(rhs, wrong)


def _filippov_problem(rhs, surface, outputs, split: bool) -> ClosedLoopProblem:
    decay = np.zeros(2)  # no linear part: the exponential scheme is RK4
    return ClosedLoopProblem(
        rhs=equivalent_switched(rhs, rhs, surface, decay, [0]),
        hold=filippov_hold(rhs, surface, decay),
        outputs=equivalent_switched(outputs, rhs, surface, decay, [0]),
        decay=decay,
        split=2 if split else -1,
        split_steps=SPLIT_STEPS if split else 1,
    )


@pytest.mark.slow
def test_filippov_stages_take_the_equivalent_control_and_split_the_reaching_step(toy):
    """On the surface s is a/rho itself (the held sign: to the step's accuracy only), and the step
    in which x reaches 0 (at t* of -0.5 + 3t + (1 - cos 3t)/6 = 0) is split, so the integral of x,
    -t*/3 + 1.5 t*^2 - sin(3 t*)/18, is met to 1e-7 (8.5e-7 off without the split)."""
    rhs, surface, outputs = toy
    t_star = brentq(lambda t: -0.5 + 3.0 * t + (1.0 - math.cos(3.0 * t)) / 6.0, 0.0, 1.0, xtol=1e-15)
    area = -t_star / 3.0 + 1.5 * t_star**2 - math.sin(3.0 * t_star) / 18.0
    x0 = np.array([-0.5, 0.0])
    errors = {}
    for split in (True, False):
        sim = compile_simulator(_filippov_problem(rhs, surface, outputs, split), name=f"sliding_toy_filippov_{split:d}")
        result = sim.run(x0, horizon=2.0, dt=1e-3, log_dt=1e-3)
        late = result.t > 0.6
        assert np.abs(result.y[late, 0] - result.y[late, 1]).max() < 1e-12
        assert np.abs(result.x[late, 0]).max() < 1e-6
        errors[split] = abs(result.x[-1, 1] - area)
    assert errors[True] < 1e-7 < errors[False]


def test_split_step_matches_python_reference(toy):
    """The driver's split step (8 substeps, each with its own hold) is codegen.sim_problem's."""
    rhs, surface, outputs = toy
    problem = _filippov_problem(rhs, surface, outputs, split=True)
    sim = compile_simulator(problem, name="sliding_toy_filippov_ref")
    x, dt = np.array([-0.002, 0.0]), 1e-3  # reaches the surface inside the first step (at ~0.8 ms)
    assert reference_step(problem, 0.0, x, dt)[0] != pytest.approx(
        reference_step(_filippov_problem(rhs, surface, outputs, False), 0.0, x, dt)[0], abs=1e-12
    )
    expected = [x]
    for k in range(50):
        expected.append(reference_step(problem, k * dt, expected[-1], dt))
    result = sim.run(x, horizon=50 * dt, dt=dt, log_dt=dt)
    np.testing.assert_allclose(result.x, np.array(expected), rtol=0, atol=1e-14)
