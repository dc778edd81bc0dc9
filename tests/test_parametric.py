"""Parametric compiled closed loops (rled.studies.parametric): numbers at run time, one library.

The oracle is the constant-folded loop of studies.run (every number baked into its C), built
for the same numbers; the parametric forward dynamics is checked against Pinocchio's ABA.
"""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pinocchio as pin
import pytest

import rled.codegen.simulator
from rled.controllers import Gains
from rled.controllers.parametric import ParameterSet
from rled.robot_models import derive, load_robot
from rled.robot_models.dynamics import parametric_forward_dynamics
from rled.robot_models.spatial import model_standard_parameters
from rled.studies.scenario.model import paper_scenario
from rled.studies.simulate.parametric_simulator import ParametricSimulator
from rled.studies.simulate.run import folded_simulators, run_scenario

REL = 1e-12


def _folded_run(scenario, dynamics=None):
    """``run_scenario`` on the constant-folded loops (every number in the C): the oracle."""
    dynamics = dynamics or derive(load_robot(scenario.robot, **dict(scenario.robot_overrides)))
    return run_scenario(scenario, dynamics, simulators=folded_simulators(scenario, dynamics))


def _assert_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Every column within REL of the column's largest magnitude over the run."""
    assert actual.shape == expected.shape, what
    scale = np.max(np.abs(expected), axis=0)
    scale[scale == 0] = 1.0
    err = np.max(np.abs(actual - expected) / scale)
    assert err <= REL, f"{what}: largest relative deviation {err:.3g} > {REL:g}"


def _compare(sim: ParametricSimulator, parametric, folded) -> None:
    np.testing.assert_array_equal(parametric.t, folded.t)
    _assert_close(parametric.x, folded.x, "state")
    _assert_close(parametric.y, folded.y, "outputs")


@pytest.mark.parametrize(
    "law,mode,scheme",
    [
        ("full", "continuous", "exponential"),
        ("simplified", "continuous", "exponential"),
        ("torque_level", "continuous", "exponential"),
        ("full", "sampled", "exponential"),
        ("simplified", "continuous", "rk4"),
    ],
)
@pytest.mark.slow
def test_parametric_matches_constant_folded_for_the_paper(two_link_dynamics, law, mode, scheme):
    """Paper's parameters, 0.1 s: the parametric library reproduces the constant-folded one."""
    extra = {"mode": "sampled", "sample_dt": 1e-4, "dt": 2e-5} if mode == "sampled" else {}
    scenario = paper_scenario(horizon=0.1, laws=(law,), scheme=scheme, **extra)
    sim = ParametricSimulator.build(scenario, law, two_link_dynamics)
    folded = _folded_run(scenario, two_link_dynamics).runs[law].result
    result = sim.run()
    assert result.steps == folded.steps and result.mode == mode
    _compare(sim, result, folded)


@pytest.mark.slow
def test_other_parameter_set_matches_its_constant_folded_build(two_link_dynamics):
    """Load 10 kg, true R +20 %, kappa 6, nominal R0 -10 %: the same library, no recompilation,
    against a constant-folded loop built for exactly these numbers."""
    paper = load_robot("two_link_benchmark")
    true = paper.actuators.scaled(R=1.2)
    nominal = paper.nominal_actuators.scaled(R=0.9)
    base = paper_scenario(horizon=0.1, laws=("full",))
    sim = ParametricSimulator.build(base, "full", two_link_dynamics)
    params = sim.parameters(load_mass=10.0, R=true.R, R0=nominal.R, kappa=6.0)
    result = sim.run(params)

    changed = base.replace(
        robot_overrides={"load_mass": 10.0, "actuators": true, "nominal_actuators": nominal},
        gains=base.gains.replace(kappa=6.0),
    )
    folded = _folded_run(changed).runs["full"].result
    _compare(sim, result, folded)
    paper_run = sim.run()
    assert np.max(np.abs(paper_run.x_final[:6] - result.x_final[:6])) > 1e-6  # the numbers reached the plant


@pytest.mark.slow
def test_boundary_layer_gains_are_run_time_values(two_link_dynamics):
    """epsilon is a parameter of the boundary-layer library: epsilon = 20 A against a folded build
    (the fixed-step scheme, so both take the same steps; the adaptive one is tests/test_adaptive.py's)."""
    base = paper_scenario(horizon=0.05, laws=("full",), gains=Gains.paper(epsilon=50.0), scheme="exponential")
    sim = ParametricSimulator.build(base, "full", two_link_dynamics)
    result = sim.run(sim.parameters(epsilon=20.0, sigma=0.3))
    folded = _folded_run(base.replace(gains=Gains.paper(epsilon=20.0).replace(sigma=0.3)), two_link_dynamics)
    _compare(sim, result, folded.runs["full"].result)


def _cache_listing(root) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
def test_sweep_of_100_load_masses_compiles_nothing_after_the_first(two_link_dynamics, monkeypatch, tmp_path):
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path))
    scenario = paper_scenario(horizon=2e-4, log_dt=1e-4, laws=("full",))
    sim = ParametricSimulator.build(scenario, "full", two_link_dynamics)
    assert not sim.simulator.cached
    before = _cache_listing(tmp_path)
    assert before, "the first build wrote the cache"

    def no_build(*args, **kwargs):
        raise AssertionError("a sample compiled")

    monkeypatch.setattr(rled.codegen.simulator, "build", no_build)
    monkeypatch.setattr(importlib.import_module("rled.codegen.host_build"), "build", no_build)
    finals = []
    for mass in np.linspace(0.0, 60.0, 100):
        finals.append(sim.run(sim.parameters(load_mass=float(mass))).x_final[:6])
    assert _cache_listing(tmp_path) == before
    assert len({tuple(f) for f in finals}) == 100  # every mass gave its own trajectory
    monkeypatch.undo()

    # the cache key does not depend on the values: other gains, loads and motors, the same library
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path))
    other = scenario.replace(gains=scenario.gains.replace(kappa=3.0, gamma=2.0), robot_overrides={"load_mass": 5.0})
    again = ParametricSimulator.build(other, "full", two_link_dynamics)
    assert again.simulator.cached and again.simulator.key == sim.simulator.key
    assert _cache_listing(tmp_path) == before
    # and the scenario's own override is a run-time value of that library
    five = again.run().x_final
    np.testing.assert_array_equal(five, again.run(again.parameters(load_mass=5.0)).x_final)
    assert np.max(np.abs(five[:6] - sim.run(sim.parameters(load_mass=5.0, kappa=3.0, gamma=2.0)).x_final[:6])) == 0.0


def test_parametric_forward_dynamics_matches_pinocchio():
    robot = load_robot("two_link_benchmark", load_mass=12.5)
    model = pin.Model(robot.model)
    fd = parametric_forward_dynamics(load_robot("two_link_benchmark"))  # structure of another load
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v, tau = rng.normal(size=2), rng.normal(size=2), 10 * rng.normal(size=2)
        ours = np.array(fd(q, v, tau, model_standard_parameters(model), robot.actuators.J)).ravel()
        oracle = np.array(pin.aba(model, model.createData(), q, v, tau))
        np.testing.assert_allclose(ours, oracle, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"kappa": -1.0}, "Gains.kappa"),
        ({"Gamma": [15.0, float("nan")]}, "Gains.Gamma"),
        ({"R": [1.0, -2.0]}, "Actuators.R"),
        ({"L0": [1e-3]}, "L0=.*one value per joint"),
        ({"Ke0": [0.0, 1.0]}, "nominal motors.*Actuators.Ke"),
        ({"load_mass": -5.0}, "load_mass"),
        ({"payload": 3.0}, "payload"),
        ({"epsilon": 50.0}, "epsilon"),
        ({"inertial": np.ones(7)}, "standard parameters"),
        ({"inertial": np.full(20, np.inf)}, "inertial"),
    ],
)
def test_invalid_parameters_are_rejected_by_name(two_link_dynamics, overrides, message):
    sim = ParametricSimulator.build(paper_scenario(horizon=1e-3, laws=("full",)), "full", two_link_dynamics)
    with pytest.raises((ValueError, TypeError), match=message):
        sim.run(sim.parameters(**overrides))


def test_parameter_set_type_is_checked(two_link_dynamics):
    sim = ParametricSimulator.build(paper_scenario(horizon=1e-3, laws=("full",)), "full", two_link_dynamics)
    with pytest.raises(TypeError, match="ParameterSet"):
        sim.run({"kappa": 8.0})  # type: ignore[arg-type]  # the wrong type on purpose: the refusal is tested
    with pytest.raises(ValueError, match="alpha_hat0"):
        ParameterSet(
            gains=Gains.default(2),
            nominal=two_link_dynamics.robot.nominal_actuators,
            actuators=two_link_dynamics.robot.actuators,
            inertial=np.ones(20),
            alpha_hat0=[np.nan],
        )
    with pytest.raises(ValueError, match="parameter .alpha_hat0. has 3 values"):
        sim.run(
            ParameterSet(
                gains=Gains.default(2),
                nominal=two_link_dynamics.robot.nominal_actuators,
                actuators=two_link_dynamics.robot.actuators,
                inertial=np.ones(20),
                alpha_hat0=[1.0, 2.0, 3.0],
            )
        )


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_parametric_matches_constant_folded_on_ur5_and_panda(derived_robot, name):
    """n-DoF: the torque-level law (60 and 70 inertial parameters at run time), 0.02 s."""
    from rled.studies.scenario.model import default_scenario

    robot, dynamics = derived_robot(name)
    scenario = default_scenario(robot, horizon=0.02, laws=("torque_level",), scheme="exponential")
    sim = ParametricSimulator.build(scenario, "torque_level", dynamics)
    assert sim.parametric.layout.size > 60
    _compare(sim, sim.run(), _folded_run(scenario, dynamics).runs["torque_level"].result)


def _rled_simulate(out, *args: str, env: dict | None = None):
    import shutil
    import subprocess
    import sys

    exe = shutil.which("rled") or str(__import__("pathlib").Path(sys.executable).with_name("rled"))
    cmd = [
        exe,
        "simulate",
        "--robot",
        "two_link_benchmark",
        "--laws",
        "full",
        "--horizon",
        "0.1",
        "--out",
        str(out),
        "--no-progress",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)


@pytest.mark.slow
def test_cli_run_time_parameters_go_through_the_one_parametric_library(two_link_dynamics, tmp_path, private_cache):
    """rled simulate --load-mass/--set: the numbers of test_other_parameter_set_matches_its_constant_folded_build
    through the real entry point, against the constant-folded build of those numbers; a second run with
    other numbers adds nothing to the cache (a cache of the test's own: other test modules fill the
    suite's cache at the same time on other workers)."""
    import json

    paper = load_robot("two_link_benchmark")
    true, nominal = paper.actuators.scaled(R=1.2), paper.nominal_actuators.scaled(R=0.9)
    vector = lambda v: ",".join(repr(float(x)) for x in v)
    proc = _rled_simulate(
        tmp_path / "a",
        "--load-mass",
        "10",
        "--set",
        f"R={vector(true.R)}",
        "--set",
        f"R0={vector(nominal.R)}",
        "--set",
        "kappa=6",
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert metrics["scenario"]["parameters"]["load_mass"] == 10.0 and metrics["scenario"]["parameters"]["kappa"] == 6.0
    logged = np.load(tmp_path / "a" / "timeseries_full.npz")
    base = paper_scenario(horizon=0.1, laws=("full",))
    changed = base.replace(
        robot_overrides={"load_mass": 10.0, "actuators": true, "nominal_actuators": nominal},
        gains=base.gains.replace(kappa=6.0),
    )
    folded = _folded_run(changed).runs["full"].result
    np.testing.assert_array_equal(logged["t"], folded.t)
    _assert_close(logged["x"], folded.x, "state via the CLI")
    _assert_close(logged["y"], folded.y, "outputs via the CLI")

    before = _cache_listing(private_cache)
    proc = _rled_simulate(tmp_path / "b", "--load-mass", "20", "--set", "Gamma=10,12", "--set", "kappa=4")
    assert proc.returncode == 0, proc.stderr
    assert _cache_listing(private_cache) == before, "a run with other numbers compiled"
    other = np.load(tmp_path / "b" / "timeseries_full.npz")["x"]
    assert np.max(np.abs(other[-1, :2] - logged["x"][-1, :2])) > 1e-6  # the numbers reached the plant


@pytest.mark.parametrize(
    "args,message",
    [
        (["--set", "payload=3"], r"--set 'payload=3'.*kappa"),
        (["--set", "kappa=-1"], r"Gains.kappa"),
    ],
)
@pytest.mark.slow
def test_cli_rejects_bad_run_time_parameters(tmp_path, args, message):
    import re

    proc = _rled_simulate(tmp_path / "out", *args)
    assert proc.returncode == 2, proc.stderr
    assert re.search(message, proc.stderr), proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_structural_zeros_are_folded_and_a_run_that_sets_one_is_refused(two_link_dynamics):
    """The planar arm's out-of-plane inertial parameters are structure: folded into the library,
    and a parameter set that makes one non-zero is refused with its name and the fix. A library
    with every inertial parameter at run time (structure=False) gives the same run to 1e-12."""
    from rled.controllers.parametric import inertial_names, structural_zeros

    fixed = structural_zeros(two_link_dynamics)
    assert inertial_names(two_link_dynamics, fixed) == [
        f"joint{j}.{name}" for j in (1, 2) for name in ("my", "mz", "Ixy", "Ixz", "Iyz")
    ]
    scenario = paper_scenario(horizon=0.05, laws=("full",))
    sim = ParametricSimulator.build(scenario, "full", two_link_dynamics)
    assert sim.parametric.fixed_zeros == fixed
    full = ParametricSimulator.build(scenario, "full", two_link_dynamics, structure=False)
    assert full.parametric.fixed_zeros == () and full.simulator.key != sim.simulator.key
    _compare(sim, sim.run(), full.run())
    pi = model_standard_parameters(two_link_dynamics.robot.model).copy()
    pi[fixed[0]] = 0.01
    tilted = dataclasses.replace(sim.parameters(), inertial=pi)
    with pytest.raises(ValueError, match=r"joint1\.my.*0\.01.*keeps them at zero.*structure=False"):
        sim.run(tilted)
    assert np.max(np.abs(full.run(tilted).x - sim.run().x)) > 0  # the full library takes it


def test_the_parameter_arrays_reads_lose_casadis_null_check(two_link_dynamics):
    """The driver passes [p, w] in every call, so its reads are plain loads; every other input
    keeps CasADi's check (the driver passes 0 for inputs and outputs a call does not use)."""
    from rled.codegen.simulator import parameter_reads, simulator_sources

    code = "a0=arg[3]? arg[3][12] : 0;\n  a1=arg[1]? arg[1][0] : 0;\n  a2=arg[13]? arg[13][1] : 0;"
    assert parameter_reads(code) == "a0=arg[3][12];\n  a1=arg[1]? arg[1][0] : 0;\n  a2=arg[13]? arg[13][1] : 0;"
    scenario = paper_scenario(horizon=0.01, laws=("full",))
    sim = ParametricSimulator.build(scenario, "full", two_link_dynamics)
    sources = simulator_sources(sim.simulator.problem, name="probe")
    functions = [text for file, text in sources.items() if file != "probe.c"]
    assert functions and all("arg[3]?" not in text for text in functions)
    assert all("arg[1]?" in text for text in functions)  # the state's reads keep theirs
    assert sum(text.count("arg[3][") for text in functions) > 40


def test_divisions_by_values_of_p_alone_become_products_with_hoisted_reciprocals():
    """x / L in every call becomes x * (1/L) with 1/L computed once per run; a division by an entry
    the driver writes during the run (the sensor noise) stays; the values agree to round-off."""
    import casadi as ca

    from rled.codegen.sim_problem import DriverRows, _hoist

    t, x, s, p = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("s", 0), ca.SX.sym("p", 3)
    dx = ca.vertcat(x[0] / p[0] + t, x[1] / p[2], (x[0] + x[1]) / (p[0] * p[1]), p[1] / x[0])
    f = ca.Function("rled_sim_f_rhs", [t, x, s, p], [dx], ["t", "x", "s", "p"], ["dx"])
    out, hoisted = _hoist({"rhs": f}, 3, DriverRows(noise=2, noise_count=1))
    g = out["rhs"]

    def divisions(fn: ca.Function) -> int:
        return sum(fn.instruction_id(k) == ca.OP_DIV for k in range(fn.n_instructions()))

    assert divisions(f) == 4 and divisions(g) == 2  # x1 / p2 (written) and p1 / x0 (x in the denominator)
    rng = np.random.default_rng(3)
    for _ in range(20):
        tt, xx, pp = rng.normal(), rng.normal(size=2), rng.uniform(0.5, 2.0, size=3)
        w = np.asarray(hoisted(pp)).ravel()
        expected = np.asarray(f(tt, xx, [], pp)).ravel()
        got = np.asarray(g(tt, xx, [], np.concatenate([pp, w]))).ravel()
        np.testing.assert_allclose(got, expected, rtol=1e-14, atol=1e-15)  # a product for a quotient: round-off
        assert np.any(np.isclose(w, 1.0 / pp[0], rtol=1e-15)) and np.any(
            np.isclose(w, 1.0 / (pp[0] * pp[1]), rtol=1e-15)
        )
