"""The main job end to end: closed-loop simulation against SciPy, the CLI through its entry point."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from support import rled_command as _rled

from rled import controllers
from rled.codegen.simulator import SimulationDiverged
from rled.studies.scenario.model import paper_scenario
from rled.studies.simulate.run import run_scenario

REQUIRED_FILES = (
    "fig3_joint1.png",
    "fig4_joint2.png",
    "fig5_joint1_simplified.png",
    "fig6_joint2_simplified.png",
    "metrics.json",
    "report.md",
)


@pytest.fixture(autouse=True)
def _cache_dir(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "rled-cache"))


@pytest.mark.slow
@pytest.mark.parametrize("rtol, bound", [(None, 1e-4), (1e-7, 1e-6)], ids=["default-rtol", "rtol-1e-7"])
def test_compiled_simulation_agrees_with_solve_ivp_on_the_boundary_layer_law(derived_robot, rtol, bound):
    """Independent integrator (LSODA, tight tolerances) on the same smooth closed-loop rhs; the
    compiled adaptive scheme (Rodas5P here) within its tolerance: the default rtol 1e-4 and 1e-7
    (its substeps cross the 2e-6 s grid, so the grid no longer bounds the error)."""
    _, dyn = derived_robot("two_link_benchmark")
    gains = controllers.Gains.paper(epsilon=200.0)
    tolerance = {} if rtol is None else {"rtol": rtol}
    scenario = paper_scenario(horizon=0.05, dt=2e-6, log_dt=1e-3, laws=("full",), gains=gains, **tolerance)
    run = run_scenario(scenario, dynamics=dyn, progress=False).runs["full"]
    loop, p = run.loop, run.result.parameters  # the run's numbers, an input of every function
    assert p.size == loop.n_parameters > 0
    x0 = run.result.x[0]
    np.testing.assert_array_equal(x0[: 2 * dyn.n], np.concatenate([scenario.q0, np.zeros(dyn.n)]))
    sol = solve_ivp(
        lambda t, x: np.array(loop.rhs(t, x, p)).ravel(),
        (0.0, scenario.horizon),
        x0,
        method="LSODA",
        rtol=1e-10,
        atol=1e-10,
        t_eval=run.result.t,
    )
    assert sol.success, sol.message
    q_c = run.result.x[:, : 2 * dyn.n]  # positions and velocities
    q_ref = sol.y.T[:, : 2 * dyn.n]
    scale = np.abs(q_ref).max(axis=0)
    assert np.max(np.abs(q_c - q_ref) / scale) < bound
    currents_c, currents_ref = run.result.x[:, 2 * dyn.n : 3 * dyn.n], sol.y.T[:, 2 * dyn.n : 3 * dyn.n]
    assert np.max(np.abs(currents_c - currents_ref)) < 1e-4 * np.abs(currents_ref).max()


@pytest.mark.slow
def test_diverging_configuration_names_time_and_state(derived_robot):
    """A destabilising gain set diverges; the error names the time and the state, partial log kept."""
    _, dyn = derived_robot("two_link_benchmark")
    bad = controllers.Gains.paper().replace(sigma=1e9)  # adaptation so fast the explicit scheme blows up
    scenario = paper_scenario(horizon=0.2, dt=1e-5, laws=("torque_level",), gains=bad, bound=1e5)
    with pytest.raises(SimulationDiverged) as info:
        run_scenario(scenario, dynamics=dyn, progress=False)
    message = str(info.value)
    assert "t=" in message or "time" in message
    assert info.value.t > 0
    assert info.value.result.t.size >= 1
    assert np.all(np.isfinite(info.value.result.x))


@pytest.mark.slow
def test_cli_reproduce_end_to_end(tmp_path):
    out = tmp_path / "repro"
    proc = subprocess.run(
        [*_rled(), "reproduce", "--out", str(out), "--horizon", "0.4", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    for name in REQUIRED_FILES:
        assert (out / name).is_file(), f"{name} missing; got {sorted(p.name for p in out.iterdir())}"
    assert list(out.glob("*.npz")), "no time series written"
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) >= {"scenario", "laws"}
    assert set(metrics["laws"]) >= {"full", "simplified", "torque_level"}
    for law in metrics["laws"].values():
        for key in ("max_abs_error_deg", "rms_error_deg"):
            assert set(law[key]) == {"0-0.4", "0.2-0.4"}
            assert all(len(v) == 2 and all(np.isfinite(v)) for v in law[key].values())
        for key in (
            "final_alpha_hat",
            "final_delta_hat",
            "max_abs_voltage",
            "max_abs_current_error_after_0.05s",
            "steps",
            "dt",
            "wall_s",
        ):
            assert key in law
    assert metrics["laws"]["full"]["steps"] == round(0.4 / metrics["laws"]["full"]["dt"])
    report = (out / "report.md").read_text()
    assert "Step-halving" in report and "fig3_joint1.png" in report and "observed order" in report
    assert len(metrics["convergence"]["orders"]) == 2 and all(np.isfinite(metrics["convergence"]["orders"]))
    assert "step halving" in proc.stdout


@pytest.mark.slow
def test_cli_simulate_other_robot(tmp_path):
    out = tmp_path / "ur5"
    proc = subprocess.run(
        [
            *_rled(),
            "simulate",
            "--robot",
            "ur5",
            "--laws",
            "simplified",
            "--horizon",
            "0.05",
            "--out",
            str(out),
            "--no-progress",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "metrics.json").is_file() and (out / "tracking_errors.png").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["laws"]["simplified"]["rms_error_deg"]["0-0.05"]) == 6


@pytest.mark.slow
def test_cli_rejects_bad_input():
    proc = subprocess.run(
        [*_rled(), "simulate", "--robot", "no_such_robot", "--horizon", "0.01"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "no_such_robot" in proc.stderr and "two_link_benchmark" in proc.stderr
    proc = subprocess.run(
        [*_rled(), "reproduce", "--horizon", "-1", "--no-halving"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0 and "horizon" in proc.stderr


def test_plot_envelope_keeps_every_bins_extremes_in_time_order():
    """The figures' thinning (plotting only): per bin of samples its min and max, in time order, per column."""
    from rled.studies.results.figures import envelope

    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 10.0, 10001)
    y = np.column_stack([np.cumsum(rng.normal(size=t.size)), np.sin(40 * t) + 0.01 * rng.normal(size=t.size)])
    tt, yy = envelope(t, y, points=500)
    assert tt.shape == yy.shape and tt.shape[1] == 2 and tt.shape[0] < t.size / 5
    size = -(-t.size // 500)
    for j in range(2):
        assert np.all(np.diff(tt[:, j]) >= 0), "not in time order"
        np.testing.assert_array_equal(yy[:, j], y[np.searchsorted(t, tt[:, j]), j])  # samples of the series
        for start in range(0, t.size - size + 1, size):  # a brute-force oracle per bin
            chunk = y[start : start + size, j]
            inside = (tt[:, j] >= t[start]) & (tt[:, j] <= t[start + size - 1])
            assert chunk.min() in yy[inside, j] and chunk.max() in yy[inside, j]
        assert yy[:, j].min() == y[:, j].min() and yy[:, j].max() == y[:, j].max()
    short_t, short_y = envelope(t[:900], y[:900, 0], points=500)
    np.testing.assert_array_equal(short_t, t[:900])
    np.testing.assert_array_equal(short_y, y[:900, 0])
