"""Drive and sensor imperfections (rled.controllers.imperfections) in the parametric compiled loop.

Oracles: closed forms (a clip never exceeds its bound, quantised angles are whole multiples of
the step, the noise's mean and standard deviation within their sampling error of 0 and the
stated value), the loop compiled without imperfections (all levels off must give the same bits),
and one sample period of the plant re-integrated in Python through CasADi with the command of the
previous sample (the delay).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rled.codegen.sim_problem import _step
from rled.controllers.imperfections import Imperfections
from rled.studies.scenario.model import paper_scenario
from rled.studies.simulate.parametric_simulator import ParametricSimulator

DT = 5e-5


@pytest.fixture(scope="module")
def continuous(two_link_dynamics):
    """The full law, continuous mode, logged at every step: without and with the imperfections."""
    scenario = paper_scenario(horizon=0.1, laws=("full",), dt=DT, log_dt=DT)
    return (
        ParametricSimulator.build(scenario, "full", two_link_dynamics),
        ParametricSimulator.build(scenario, "full", two_link_dynamics, imperfections=True),
    )


@pytest.fixture(scope="module")
def sampled(two_link_dynamics):
    """The full law at 10 kHz (zero-order hold), logged at every sample."""
    scenario = paper_scenario(horizon=0.03, laws=("full",), mode="sampled", sample_dt=1e-4, dt=2e-5, log_dt=1e-4)
    return (
        ParametricSimulator.build(scenario, "full", two_link_dynamics),
        ParametricSimulator.build(scenario, "full", two_link_dynamics, imperfections=True),
    )


@pytest.mark.slow
@pytest.mark.parametrize("which", ["continuous", "sampled"])
def test_all_levels_off_give_the_bits_of_the_loop_without_them(which, request):
    plain, imperfect = request.getfixturevalue(which)
    a, b = plain.run(), imperfect.run()
    assert np.array_equal(a.t, b.t)
    assert np.array_equal(a.x, b.x), "state differs with every level off"
    assert np.array_equal(a.y, b.y[:, : a.y.shape[1]]), "outputs differ with every level off"
    y = imperfect.loop.split_outputs(b.y)
    assert np.array_equal(y["u_applied"], y["u"]) and np.array_equal(y["I_measured"], imperfect.loop.split(b.x)["I"])


def test_saturated_voltage_never_exceeds_its_limit(continuous):
    _, sim = continuous
    limits = np.array([100.0, 60.0])
    result = sim.run(sim.parameters(voltage_limit=tuple(limits)))
    y = sim.loop.split_outputs(result.y)
    assert np.all(np.abs(y["u_applied"]) <= limits), "an applied voltage exceeds its limit"
    clipped = np.abs(y["u"]) > limits
    assert clipped[:, 0].any() and clipped[:, 1].any(), "the test must drive both joints into saturation"
    # the closed form: inside the limit the command passes, outside it is the limit with its sign
    np.testing.assert_array_equal(y["u_applied"], np.clip(y["u"], -limits, limits))


def test_current_never_grows_beyond_its_limit(continuous):
    """At the clamp L I' = R (I_max - I), integrated exactly by the exponential scheme, so |I|
    approaches I_max from inside; the stated tolerance is 1e-9 relative (round-off of the stages)."""
    _, sim = continuous
    limit = 40.0
    free = sim.loop.split(sim.run().x)["I"]
    assert np.abs(free).max() > 2 * limit, "the ideal drive must exceed the limit for the test to mean anything"
    result = sim.run(sim.parameters(current_limit=limit))
    current = sim.loop.split(result.x)["I"]
    assert np.abs(current).max() <= limit * (1 + 1e-9)
    assert np.abs(current).max() > 0.99 * limit, "the limit is never reached"
    y = sim.loop.split_outputs(result.y)
    dq = sim.loop.split(result.x)["dq"]
    p = sim.parameters()
    band = p.actuators.R * limit
    back_emf = p.actuators.Ke * dq
    np.testing.assert_allclose(y["u_applied"], np.clip(y["u"], back_emf - band, back_emf + band), rtol=0, atol=1e-9)


def test_quantised_angles_are_multiples_of_the_step(continuous):
    _, sim = continuous
    counts = 4096
    step = 2 * math.pi / counts
    result = sim.run(sim.parameters(encoder_counts=counts))
    y = sim.loop.split_outputs(result.y)
    q = sim.loop.split(result.x)["q"]
    ratio = y["q_measured"] / step
    assert np.max(np.abs(ratio - np.round(ratio))) < 1e-9 * np.abs(ratio).max()
    assert np.all(np.abs(y["q_measured"] - q) <= step / 2 * (1 + 1e-12))
    assert np.unique(np.round(ratio[:, 0])).size > 10, "the angle must cross many counts"


def test_current_noise_has_its_standard_deviation_and_follows_its_seed(continuous):
    """A new draw every noise_dt = dt (2000 per joint over 0.1 s): mean 0 and standard deviation
    std within 5 standard errors; successive draws uncorrelated; the same seed gives the same
    bits (also split into other chunks), another seed other numbers."""
    _, sim = continuous
    std = 0.5
    levels = {"current_noise_std": std, "noise_dt": DT}
    result = sim.run(sim.parameters(noise_seed=7, **levels))
    noise = (sim.loop.split_outputs(result.y)["I_measured"] - sim.loop.split(result.x)["I"])[:-1] / std
    n = noise.size
    assert abs(noise.mean()) < 5 / math.sqrt(n)
    assert abs(noise.std() - 1.0) < 5 / math.sqrt(2 * n)
    lag = np.corrcoef(noise[:-1, 0], noise[1:, 0])[0, 1]
    assert abs(lag) < 5 / math.sqrt(noise.shape[0]) and abs(
        np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]
    ) < 5 / math.sqrt(noise.shape[0])
    again = sim.run(sim.parameters(noise_seed=7, **levels))
    assert np.array_equal(again.x, result.x) and np.array_equal(again.y, result.y)
    chunked = sim.simulator.run(
        result.x[0],
        horizon=0.1,
        dt=DT,
        log_dt=DT,
        mode="continuous",
        chunks=7,
        bound=_bound(sim),
        decay=sim.parameters().decay(sim.loop.nx),
        parameters=sim.parameters(noise_seed=7, **levels).vector(sim.parametric.layout, dt=DT, mode="continuous"),
    )
    assert np.array_equal(chunked.x, result.x)
    other = sim.run(sim.parameters(noise_seed=8, **levels))
    assert not np.array_equal(other.y, result.y)
    held = sim.run(sim.parameters(noise_seed=7, current_noise_std=std, noise_dt=4 * DT))  # one draw per 4 steps
    # the draws the driver writes into p, as the sensor adds them (to round-off of I + std*draw - I)
    drawn = (sim.loop.split_outputs(held.y)["I_measured"] - sim.loop.split(held.x)["I"])[:400] / std
    same = {"rtol": 0, "atol": 1e-9}
    np.testing.assert_allclose(drawn[1::4], drawn[0::4], **same)
    np.testing.assert_allclose(drawn[3::4], drawn[0::4], **same)
    assert np.min(np.max(np.abs(drawn[4::4] - drawn[0::4][: drawn[4::4].shape[0]]), axis=1)) > 1e-3


def _bound(sim: ParametricSimulator) -> np.ndarray:
    return np.full(sim.loop.nx, 1e6)


def test_delay_applies_the_previous_samples_command(sampled):
    """From each logged sample x_k, the plant integrated over one period with the command the
    controller computed at sample k-1 gives x_(k+1) (and not with the command of sample k)."""
    _, sim = sampled
    result = sim.run(sim.parameters(delay=True))
    problem = sim.simulator.problem
    nxp, dt, every = problem.nxp, 2e-5, 5
    decay = sim.parameters().decay(sim.loop.nx)[:nxp]
    p = sim.parameters(delay=True).vector(sim.parametric.layout, dt=dt, mode="sampled")
    p_plain = sim.parameters().vector(sim.parametric.layout, dt=dt, mode="sampled")

    def command(k: int, x: np.ndarray = result.x, t: np.ndarray = result.t, p: np.ndarray = p) -> np.ndarray:
        return np.asarray(problem.controller(t[k], x[k, :nxp], x[k, nxp:], p)[0]).ravel()

    def period(
        k: int, u: np.ndarray, x: np.ndarray = result.x, t: np.ndarray = result.t, p: np.ndarray = p
    ) -> np.ndarray:
        xp = x[k, :nxp]
        for j in range(every):
            xp = _step(problem.plant, t[k] + j * dt, xp, u, dt, decay, p)
        return xp

    scale = np.maximum(1.0, np.abs(result.x[:, :nxp]).max(axis=0))
    np.testing.assert_allclose(period(0, np.zeros(2)) / scale, result.x[1, :nxp] / scale, rtol=0, atol=1e-10)
    for k in (1, 5, 50, 200):
        np.testing.assert_allclose(period(k, command(k - 1)) / scale, result.x[k + 1, :nxp] / scale, rtol=0, atol=1e-10)
        assert np.max(np.abs(period(k, command(k)) - result.x[k + 1, :nxp]) / scale) > 1e-6
    # without the delay, the command of sample k itself
    plain = sim.run()
    u = command(10, plain.x, plain.t, p_plain)
    xp = period(10, u, plain.x, plain.t, p_plain)
    np.testing.assert_allclose(xp / scale, plain.x[11, :nxp] / scale, rtol=0, atol=1e-10)


def test_imperfections_are_validated_with_the_value_and_the_fix(continuous):
    _, sim = continuous
    with pytest.raises(ValueError, match=r"voltage_limit=-5.0 must be positive"):
        Imperfections(voltage_limit=-5.0)
    with pytest.raises(ValueError, match="encoder_counts=10.5"):
        Imperfections(encoder_counts=10.5)
    with pytest.raises(ValueError, match="needs the sampled mode"):
        sim.run(sim.parameters(delay=True))
    with pytest.raises(ValueError, match="whole multiple of the step"):
        sim.run(sim.parameters(current_noise_std=0.1, noise_dt=1.5 * DT))
    plain = continuous[0]
    with pytest.raises(ValueError, match="need a simulator compiled with them"):
        plain.run(plain.parameters(voltage_limit=24.0))
    with pytest.raises(ValueError, match="needs mode='sampled'"):
        paper_scenario(imperfections=Imperfections(delay=True))


@pytest.mark.slow
def test_rled_simulate_with_drive_limits_and_a_refused_delay(tmp_path):
    """Through the real entry point: the flags reach the simulator, metrics.json states them."""
    import json
    import subprocess

    from support import rled_command as _rled

    out = tmp_path / "limited"
    proc = subprocess.run(
        [
            *_rled(),
            "simulate",
            "--robot",
            "two_link_benchmark",
            "--laws",
            "torque_level",
            "--horizon",
            "0.05",
            "--voltage-limit",
            "48",
            "--current-noise",
            "0.2",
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
    metrics = json.loads((out / "metrics.json").read_text())
    law = metrics["laws"]["torque_level"]
    assert law["max_abs_applied_voltage"] <= 48.0 < law["max_abs_voltage"] and 0 < law["saturated_fraction"] <= 1
    assert metrics["scenario"]["imperfections"]["voltage_limit"] == [48.0]
    assert "drive clamps" in proc.stdout
    proc = subprocess.run(
        [
            *_rled(),
            "simulate",
            "--robot",
            "two_link_benchmark",
            "--horizon",
            "0.01",
            "--delay",
            "--out",
            str(tmp_path / "delayed"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 2 and "needs mode='sampled'" in proc.stderr
    assert not (tmp_path / "delayed").exists()
    proc = subprocess.run(
        [*_rled(), "reproduce", "--horizon", "0.01", "--voltage-limit", "-5", "--out", str(tmp_path / "negative")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 2 and "voltage_limit=-5.0 must be positive" in proc.stderr
    assert not (tmp_path / "negative").exists()
