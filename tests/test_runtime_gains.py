"""The laws' own C with gains as run-time inputs (``rled codegen --runtime-gains``).

Oracles: the constant-folded law's symbolic step (CasADi's virtual machine) for the paper's
gains, and the constant-folded C of another gain set, compiled with the same strict flags, for
that set. The run-time variant is compiled with the strict flags, loaded back (its CasADi
functions through ``casadi.external``, its C API through ctypes) and compared with both.
"""

from __future__ import annotations

import ctypes
import json
import subprocess

import numpy as np
import pytest
from support import rled_command as _rled
from test_codegen_capi import bind, rel_err

from rled import robot_models
from rled.codegen.capi import emit_capi
from rled.codegen.host_build import build, load
from rled.controllers import Gains, build_law
from rled.studies.jobs.generate import runtime_gains_law

ROBOT = "two_link_benchmark"
OTHER = {
    "kappa": 5.0,
    "gamma": 2.0,
    "Gamma": np.array([9.0, 12.0]),
    "sigma": 0.35,
    "eta": np.array([2e-11, 3e-6, 5e-7]),
    "delta_hat0": np.array([1e-4, 0.5, 4.0]),
}
OTHER_NOMINAL = {"L": [6e-5, 4.5e-5], "R": [1.2, 0.9], "Ke": [15.0, 16.0]}


pytestmark = pytest.mark.usefixtures("private_cache")


@pytest.fixture(scope="module")
def dynamics():
    return robot_models.derive(robot_models.load_robot(ROBOT))


def _inputs(rng: np.random.Generator, n: int, nxc: int, xc0: np.ndarray) -> list[np.ndarray]:
    """q, dq, I, qd, dqd, ddqd, dddqd and an xc near the initial state (w and the estimates moved)."""
    parts = [rng.uniform(-1.0, 1.0, n) for _ in range(7)]
    parts[2] = rng.uniform(-5.0, 5.0, n)
    return [*parts, xc0 + 0.05 * rng.standard_normal(nxc) * (1.0 + np.abs(xc0))]


def _emit_runtime(dyn, law: str, gains: Gains, out, real: str = "double"):
    parametric_law, parameters = runtime_gains_law(dyn, law, gains)
    unit = emit_capi(parametric_law, out, real=real, prefix=f"{ROBOT}_{law}_runtime", parameters=parameters)
    return unit, parameters


def _pack(parameters, values: dict) -> tuple[np.ndarray, np.ndarray]:
    return tuple(
        np.concatenate([np.asarray(values[name], float).ravel() for name, _ in entries])
        for entries in (parameters.step, parameters.initial)
    )  # type: ignore[return-value]  # a generator of two arrays, unpacked by the caller


@pytest.mark.slow
@pytest.mark.parametrize("law", ["full", "torque_level"])
def test_runtime_gains_law_matches_symbolic_and_the_folded_build(dynamics, law, tmp_path):
    paper = Gains.paper()
    unit, parameters = _emit_runtime(dynamics, law, paper, tmp_path / "runtime")
    fns = load(unit.unit, build(unit))
    step, init = fns[unit.unit.function("law").name], fns[unit.unit.function("initial_state").name]
    folded = build_law(law, dynamics, paper)
    n, nxc, dt = folded.n, folded.nxc, 1e-3
    rng = np.random.default_rng(14)
    q0, qd0 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)

    # the paper's gains (the defaults the C API writes) against the symbolic constant-folded law
    p, p0 = _pack(parameters, parameters.defaults)
    xc0 = np.asarray(folded.initial_state_fn(q0, qd0)).ravel()
    assert rel_err(init(q0, qd0, p, p0), xc0) < 1e-13
    for _ in range(3):
        args = _inputs(rng, n, nxc, xc0)
        expect = folded.step(*args)
        got = step(*args, p, dt)
        assert rel_err(got[0], expect[0]) < 1e-12  # u
        assert rel_err(got[1], args[-1] + dt * np.asarray(expect[1]).ravel()) < 1e-12  # xc + dt*dxc
        for k in (2, 3, 4):  # Id, dId, Itilde
            assert rel_err(got[k], expect[k]) < 1e-12

    # another gain set and other nominal motors: the constant-folded C of that set is the oracle
    nominal = dynamics.robot.nominal_actuators.replace(**OTHER_NOMINAL)
    other = paper.replace(**OTHER)
    oracle_law = build_law(law, dynamics, other, nominal)
    oracle_unit = emit_capi(oracle_law, tmp_path / "folded")
    oracle = load(oracle_unit.unit, build(oracle_unit))
    oracle_step = oracle[oracle_unit.unit.function("law").name]
    oracle_init = oracle[oracle_unit.unit.function("initial_state").name]
    values = dict(
        zip(
            ("kappa", "gamma", "Gamma", "sigma", "eta", "delta_hat0"),
            (other.kappa, other.gamma, other.Gamma, other.sigma, other.eta, other.delta_hat0),
            strict=False,
        )
    )
    from rled.controllers.laws import _initial_alpha_hat

    values.update(L0=nominal.L, R0=nominal.R, Ke0=nominal.Ke, alpha_hat0=_initial_alpha_hat(dynamics, other, nominal))
    p, p0 = _pack(parameters, values)
    xc0 = np.asarray(oracle_init(q0, qd0)).ravel()
    assert rel_err(init(q0, qd0, p, p0), xc0) < 1e-13
    changed = 0.0
    for _ in range(3):
        args = _inputs(rng, n, nxc, xc0)
        expect = oracle_step(*args, dt)
        got = step(*args, p, dt)
        for k in range(5):  # u, xc_next, Id, dId, Itilde (check also sums p)
            assert rel_err(got[k], expect[k]) < 1e-12, k
        changed = max(changed, rel_err(expect[0], folded.step(*args)[0]))
    assert changed > 1e-3, "the other gain set must change u, else the comparison proves nothing"


def _params_type(parameters, real):
    fields = [(name, real if size == 1 else real * size) for name, size in (*parameters.step, *parameters.initial)]
    return type("Params", (ctypes.Structure,), {"_fields_": fields})


@pytest.mark.slow
@pytest.mark.parametrize("real", ["double", "float"])
def test_runtime_gains_c_api_defaults_and_changed_gains(dynamics, real, tmp_path):
    """The C API: params_default + init + step equal the constant-folded C API (paper's gains),
    and gains written into the struct change the step as the folded build of those gains does."""
    paper = Gains.paper()
    unit, parameters = _emit_runtime(dynamics, "full", paper, tmp_path / "runtime", real)
    folded_unit = emit_capi(build_law("full", dynamics, paper), tmp_path / "folded", real=real)
    other = paper.replace(kappa=5.0, Gamma=np.array([9.0, 12.0]))
    other_unit = emit_capi(build_law("full", dynamics, other), tmp_path / "other", real=real, prefix="other_full")
    c_real = ctypes.c_float if real == "float" else ctypes.c_double
    Params = _params_type(parameters, c_real)
    tol = 1e-12 if real == "double" else 1e-4

    lib, state, Meas, Ref = bind(unit, build(unit).library)
    getattr(lib, f"{unit.prefix}_init").argtypes = [
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.POINTER(Params),
    ]
    params = Params()
    getattr(lib, f"{unit.prefix}_params_default")(ctypes.byref(params))
    assert params.kappa == pytest.approx(paper.kappa) and list(params.Gamma) == pytest.approx(list(paper.Gamma))
    rng = np.random.default_rng(3)
    n = unit.n
    q0, qd0 = (c_real * n)(*rng.uniform(-1, 1, n)), (c_real * n)(*rng.uniform(-1, 1, n))
    meas = Meas(*[(c_real * n)(*rng.uniform(-1, 1, n)) for _ in range(3)])
    ref = Ref(*[(c_real * n)(*rng.uniform(-1, 1, n)) for _ in range(4)])

    def run(lib, state, init_args) -> np.ndarray:
        assert getattr(lib, f"{init_args[0]}_init")(state, q0, qd0, *init_args[1:]) == 0
        u = (c_real * n)()
        for _ in range(3):
            assert getattr(lib, f"{init_args[0]}_step")(state, ctypes.byref(meas), ctypes.byref(ref), 1e-3, u) == 0
        return np.array(u)

    got = run(lib, state, [unit.prefix, ctypes.byref(params)])
    flib, fstate, _, _ = bind(folded_unit, build(folded_unit).library)
    assert rel_err(got, run(flib, fstate, [folded_unit.prefix])) < tol
    params.kappa, params.Gamma[0], params.Gamma[1] = 5.0, 9.0, 12.0
    got_other = run(lib, state, [unit.prefix, ctypes.byref(params)])
    olib, ostate, _, _ = bind(other_unit, build(other_unit).library)
    assert rel_err(got_other, run(olib, ostate, [other_unit.prefix])) < tol
    assert rel_err(got_other, got) > 1e-3
    assert getattr(lib, f"{unit.prefix}_init")(state, q0, qd0, None) == -1  # ERR_NULL


@pytest.mark.slow
def test_cli_codegen_runtime_gains(tmp_path):
    out = tmp_path / "law"
    proc = subprocess.run(
        [*_rled(), "codegen", "--robot", ROBOT, "--law", "full", "--out", str(out), "--runtime-gains"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    prefix = f"{ROBOT}_full_runtime"
    assert "run-time gains" in proc.stdout and prefix in proc.stdout
    header = (out / f"{prefix}.h").read_text()
    assert f"}} {prefix}_params;" in header and f"void {prefix}_params_default(" in header
    assert "casadi_real Gamma[2];" in header and "casadi_real L0[2];" in header
    assert "--runtime-gains" in json.loads((out / "rled-manifest.json").read_text())["command"]
    make = subprocess.run(["make", "-C", str(out), "run"], capture_output=True, text=True, timeout=600)
    assert make.returncode == 0 and "status=ok" in make.stdout, make.stdout + make.stderr

    for extra in (["--target", "cortex-m4f"], ["--all"]):
        target = tmp_path / "refused"
        args = ["--all"] if extra == ["--all"] else ["--robot", ROBOT, "--law", "full", "--out", str(target), *extra]
        proc = subprocess.run(
            [*_rled(), "codegen", *args, "--runtime-gains"], capture_output=True, text=True, timeout=600
        )
        assert proc.returncode != 0 and "--runtime-gains" in proc.stderr, proc.stderr
        assert not target.exists()
