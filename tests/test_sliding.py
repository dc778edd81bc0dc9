"""The step-ahead (implicit) sign: Filippov's sliding solution without numerical chattering."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rled.codegen.sim_problem import ClosedLoopProblem, reference_step
from rled.codegen.simulator import compile_simulator
from rled.codegen.sliding import implicit_switching_hold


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
