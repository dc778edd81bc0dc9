"""The three-mode Filippov reference of benchmarks/sgn_reference.py against a closed form, and the
default scheme of the sgn laws against that reference (issue 21)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parents[1]


def _reference_module():
    name = "benchmarks_sgn_reference"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "sgn_reference.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


# one motor current, L I' + R I = -rho s with s = sgn(I - A sin(w t)): the equivalent s on the
# surface is -(R A sin(w t) + L A w cos(w t)) / rho, whose amplitude exceeds 1, so the current
# leaves its surface twice a period and reaches it again
R, L, RHO, A, W, I0 = 1.0, 0.1, 1.0, 1.5, 2.0 * math.pi, 0.5


def _closed_form(t_eval: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """I(t) piece by piece: exponentials towards -+rho/R in the sign modes, A sin(w t) on the surface;
    the mode changes by root finding on these closed forms."""
    lam = R / L

    def sign_mode(t0: float, i0: float, m: int):
        return lambda t: -m * RHO / R + (i0 + m * RHO / R) * math.exp(-lam * (t - t0))

    def s_eq(t: float) -> float:
        return -(R * A * math.sin(W * t) + L * A * W * math.cos(W * t)) / RHO

    def first_root(g, t0: float, t1: float) -> float | None:
        grid = np.linspace(t0, t1, int((t1 - t0) / 1e-4) + 2)
        values = [g(t) for t in grid]
        for a, b, ga, gb in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
            if ga == 0.0 or ga * gb < 0.0:
                return brentq(g, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps) if ga != 0.0 else a
        return None

    pieces: list[tuple[float, object]] = []
    events: list[float] = []
    t0, i0, mode, t_end = 0.0, I0, 1, float(t_eval[-1])
    while t0 < t_end:
        if mode == 0:
            pieces.append((t0, lambda t: A * math.sin(W * t)))
            t1 = first_root(lambda t: abs(s_eq(t)) - 1.0, t0 + 1e-5, t_end)
            if t1 is None:
                break
            mode, i0, t0 = int(np.sign(s_eq(t1))), A * math.sin(W * t1), t1
        else:
            current = sign_mode(t0, i0, mode)
            pieces.append((t0, current))
            t1 = first_root(lambda t, c=current: c(t) - A * math.sin(W * t), t0 + 1e-5, t_end)
            if t1 is None:
                break
            i0, t0 = current(t1), t1
            mode = 0 if abs(s_eq(t1)) <= 1.0 else -mode
        events.append(t0)
    starts = np.array([p[0] for p in pieces])
    values = [pieces[int(np.searchsorted(starts, t, side="right")) - 1][1](t) for t in t_eval]
    return np.array(values), events


@pytest.mark.slow
def test_three_mode_reference_matches_the_closed_form_of_a_one_joint_toy():
    reference = _reference_module()
    t, x, s = ca.SX.sym("t"), ca.SX.sym("x"), ca.SX.sym("s")
    rhs = ca.Function("toy_rhs", [t, x, s], [(-R * x - RHO * s) / L])
    surface = ca.Function("toy_surface", [t, x], [x - A * ca.sin(W * t)])
    t_eval = np.linspace(0.0, 2.0, 2001)
    run = reference.ThreeModeReference(rhs, surface, [0]).run(np.array([I0]), t_eval)
    exact, events = _closed_form(t_eval)
    assert len(events) >= 6  # reaching, then leaving and reaching the surface again, each half-period
    assert [e[0] for e in run.events] == pytest.approx(events, abs=1e-9)
    assert np.max(np.abs(run.x[:, 0] - exact)) < 1e-9


@pytest.mark.slow
def test_default_scheme_of_the_full_law_within_its_target_of_the_reference(two_link_dynamics):
    """Over the first 50 ms (the reaching of I(0) = 0 onto I_d(0) ~ -1240 A, then sliding and
    leaving the surface), the full law at the default scheme and step stays within the issue's
    0.005 deg of the three-mode reference (the held step-ahead sign of before was 0.015 deg off)."""
    from rled import controllers
    from rled.studies.scenario.model import paper_scenario
    from rled.studies.simulate.run import run_scenario

    reference = _reference_module()
    scenario = paper_scenario(horizon=0.05, laws=("full",))
    run = run_scenario(scenario, two_link_dynamics).runs["full"]
    law = controllers.build_law("full", two_link_dynamics, scenario.gains)
    loop = controllers.closed_loop(two_link_dynamics, law, controllers.paper_reference(2))
    x0 = loop.initial_state(np.asarray(scenario.q0))
    ref = reference.loop_reference(loop, x0, run.result.t)
    assert len(ref.events) >= 3
    error = np.rad2deg(np.max(np.abs(run.result.x[:, :2] - ref.x[:, :2])))
    assert error <= 0.005
