"""rled.codegen.capi against independent oracles.

Oracles: a toy control law (n = 2) written here from small CasADi expressions, with the same
interface as the controllers' laws, evaluated symbolically and advanced by explicit Euler in
Python; the C compiler under strict warnings; ``nm -u``; ``make``; AddressSanitizer + UBSan
(checked first to really report a planted out-of-bounds write).
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from rled.codegen.capi import CapiUnit, StubPlant, emit_capi
from rled.codegen.compiler import STRICT_FLAGS, build_executable, find_compiler
from rled.codegen.host_build import FLOAT_STRICT_FLAGS, build, check_no_heap
from rled.codegen.nonnull import drop_null_tests

REALS = ("double", "float")
TOLERANCE = {"double": 1e-12, "float": 1e-4}
SANITIZE = ("-O1", "-g", "-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all")


pytestmark = pytest.mark.usefixtures("private_cache")


@dataclass(frozen=True)
class ToyLaw:
    """Same interface as the controllers' laws; its equations are a toy, not the paper's."""

    name: str
    robot_name: str
    n: int
    nxc: int
    step: ca.Function
    initial_state_fn: ca.Function
    state_layout: tuple[tuple[str, int, int], ...]


def make_toy_law() -> ToyLaw:
    """A computed-current law on the stub plant's nominal motor, with a boundary-layer robust
    term, an integral state and an adaptive scalar (sin/cos/sqrt/fabs/sign/if_else/norm_2)."""
    n, nxc = 2, 3
    names = ("q", "dq", "I", "qd", "dqd", "ddqd", "dddqd")
    q, dq, current, qd, dqd, ddqd, dddqd = (ca.SX.sym(k, n) for k in names)
    xc = ca.SX.sym("xc", nxc)
    nu, alpha = xc[0:2], xc[2]
    lam, kt, inertia, r_arm, ke, kc = 10.0, 0.5, 0.05, 1.0, 0.5, 2.0
    gain = ca.DM([[4.0, 0.3], [0.2, 3.0]])
    e, de = qd - q, dqd - dq
    s = de + lam * e
    ns = ca.norm_2(s)
    robust = 0.05 * ca.if_else(ns > 1e-2, s / ns, s / 1e-2)
    i_d = (
        (inertia / kt) * (ddqd + lam * de + 10 * ca.mtimes(gain, s))
        + robust
        + nu
        + 0.01 * alpha * ca.sin(q) * ca.cos(dq)
    )
    di_d = (inertia / kt) * dddqd + 0.01 * alpha * ca.cos(q) * dq + 1e-3 * ca.sign(s) * ca.sqrt(ca.fabs(s) + 1)
    i_tilde = current - i_d
    u = r_arm * i_d + ke * dq - kc * i_tilde + 1e-3 * ca.tanh(i_tilde)
    dxc = ca.vertcat(0.5 * e, 0.1 * ca.dot(s, ca.sin(q)))
    step = ca.Function(
        "step",
        [q, dq, current, qd, dqd, ddqd, dddqd, xc],
        [u, dxc, i_d, di_d, i_tilde],
        ["q", "dq", "I", "qd", "dqd", "ddqd", "dddqd", "xc"],
        ["u", "dxc", "Id", "dId", "Itilde"],
    )
    q0, qd0 = ca.SX.sym("q0", n), ca.SX.sym("qd0", n)
    xc0 = ca.vertcat(0.1 * (qd0 - q0), ca.norm_2(q0) + 0.25)
    init = ca.Function("initial_state", [q0, qd0], [xc0], ["q0", "qd0"], ["xc0"])
    return ToyLaw("full", "toy", n, nxc, step, init, (("nu", 0, 2), ("alpha_hat", 2, 3)))


@pytest.fixture(params=REALS)
def capi(request, tmp_path) -> CapiUnit:
    return emit_capi(make_toy_law(), tmp_path / "gen", real=request.param)


def c_real(real: str):
    return ctypes.c_float if real == "float" else ctypes.c_double


def bind(unit: CapiUnit, library: Path):
    """ctypes view of the C API: (lib, state buffer, meas/ref structure types)."""
    real, n = c_real(unit.real), unit.n
    lib = ctypes.CDLL(str(library))
    p = unit.prefix
    ptr = ctypes.POINTER(real)
    getattr(lib, f"{p}_init").argtypes = [ctypes.c_void_p, ptr, ptr]
    getattr(lib, f"{p}_step").argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, real, ptr]
    for acc in ("Id", "dId", "Itilde", "xc"):
        getattr(lib, f"{p}_{acc}").restype = ptr
        getattr(lib, f"{p}_{acc}").argtypes = [ctypes.c_void_p]
    getattr(lib, f"{p}_state_size").restype = ctypes.c_size_t

    class Meas(ctypes.Structure):
        _fields_ = [("q", real * n), ("dq", real * n), ("I", real * n)]

    class Ref(ctypes.Structure):
        _fields_ = [("qd", real * n), ("dqd", real * n), ("ddqd", real * n), ("dddqd", real * n)]

    state = ctypes.create_string_buffer(getattr(lib, f"{p}_state_size")())
    return lib, state, Meas, Ref


def rel_err(got, expect) -> float:
    got, expect = np.asarray(got, float).ravel(), np.asarray(expect, float).ravel()
    return float(np.max(np.abs(got - expect)) / max(np.max(np.abs(expect)), 1e-300))


# ------------------------------------------------------------------------------- tests


def test_capi_compiles_strict_without_heap(capi):
    undefined = check_no_heap(capi)  # compiles <prefix>.c and the CasADi unit, strict flags, -O2
    assert f"{capi.prefix}_law" in undefined  # the API really calls the generated function
    header = capi.header.read_text()
    assert "#define TOY_FULL_XC_ALPHA_HAT_OFFSET 2" in header
    assert "#define TOY_FULL_XC_ALPHA_HAT_SIZE 1" in header
    assert capi.unit.names == ("toy_full_law", "toy_full_initial_state")


def test_capi_unit_tests_no_pointer_per_element(capi):
    """The C API passes every buffer, so its unit drops CasADi's per-element null tests (the
    values are checked against CasADi in the other tests); an unknown form is refused."""
    text = capi.unit.source.read_text()
    assert "arg[0][0]" in text and not re.search(r"arg\[\d+\]\s*\?|if \(res\[", text)
    assert "must be non-null" in text
    rewritten, count = drop_null_tests("  a1=arg[3]? arg[3][2] : 0;\n  if (res[1]!=0) res[1][0]=a1;\n")
    assert (rewritten, count) == ("  a1=arg[3][2];\n  res[1][0]=a1;\n", 2)
    with pytest.raises(ValueError, match="unknown form"):
        drop_null_tests("  a1=arg[0]?arg[0][1]:0;\n")


def test_capi_step_matches_symbolic_euler(capi):
    law = make_toy_law()
    lib, state, Meas, Ref = bind(capi, build(capi).library)
    real, n, p = c_real(capi.real), capi.n, capi.prefix
    arr = real * n
    rng = np.random.default_rng(3)
    q0, qd0 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    assert getattr(lib, f"{p}_init")(state, arr(*q0), arr(*qd0)) == 0
    xc = np.asarray(law.initial_state_fn(q0, qd0)).ravel()
    worst = rel_err(getattr(lib, f"{p}_xc")(state)[: capi.nxc], xc)
    dt = 1e-3
    for _ in range(20):
        meas = [rng.uniform(-1, 1, n) for _ in range(3)]
        ref = [rng.uniform(-1, 1, n) for _ in range(4)]
        m, r = Meas(*(arr(*v) for v in meas)), Ref(*(arr(*v) for v in ref))
        u = arr()
        assert getattr(lib, f"{p}_step")(state, ctypes.byref(m), ctypes.byref(r), dt, u) == 0
        out = law.step(*meas, *ref, xc)
        xc = xc + dt * np.asarray(out[1]).ravel()
        worst = max(
            worst,
            rel_err(u[:], out[0]),
            rel_err(getattr(lib, f"{p}_Id")(state)[:n], out[2]),
            rel_err(getattr(lib, f"{p}_dId")(state)[:n], out[3]),
            rel_err(getattr(lib, f"{p}_Itilde")(state)[:n], out[4]),
            rel_err(getattr(lib, f"{p}_xc")(state)[: capi.nxc], xc),
        )
    assert worst <= TOLERANCE[capi.real], worst

    # error paths: nothing advances, u is zeroed
    before = getattr(lib, f"{p}_xc")(state)[: capi.nxc]
    u = arr(*([7.0] * n))
    assert getattr(lib, f"{p}_step")(state, ctypes.byref(m), ctypes.byref(r), 0.0, u) == -2
    assert list(u) == [0.0] * n
    m.q[0] = float("nan")
    u = arr(*([7.0] * n))
    assert getattr(lib, f"{p}_step")(state, ctypes.byref(m), ctypes.byref(r), dt, u) == -5
    assert list(u) == [0.0] * n
    assert getattr(lib, f"{p}_xc")(state)[: capi.nxc] == before
    fresh = ctypes.create_string_buffer(len(state))
    assert getattr(lib, f"{p}_step")(fresh, ctypes.byref(m), ctypes.byref(r), dt, u) == -3


def test_example_takes_period_steps_and_motor_constants(tmp_path):
    motors = type("Motors", (), {"L": [5e-5, 6e-5], "R": [1.0, 1.1], "Ke": [16.5, 14.5], "KN": [16.5, 14.5]})()
    plant = StubPlant.from_motors(motors, inertia=[37.2, 8.3], substeps=50)
    unit = emit_capi(make_toy_law(), tmp_path, plant=plant, dt=1e-4, steps=321)
    example = unit.example.read_text()
    for piece in (
        "#define EXAMPLE_DT 0.0001 ",
        "#define EXAMPLE_STEPS 321L ",
        "#define STUB_PLANT_SUBSTEPS 50 ",
        "STUB_KT[TOY_FULL_N] = {16.5, 14.5};",
        "STUB_L[TOY_FULL_N] = {5e-05, 6e-05};",
        "STUB_J[TOY_FULL_N] = {37.2, 8.3};",
    ):
        assert piece in example, piece
    assert "STEPS ?= 321\n" in unit.makefile.read_text()
    with pytest.raises(ValueError, match="dt=0"):
        emit_capi(make_toy_law(), tmp_path, dt=0)


def test_regeneration_is_byte_identical(tmp_path):
    a = emit_capi(make_toy_law(), tmp_path / "a", real="float")
    b = emit_capi(make_toy_law(), tmp_path / "b", real="float")
    names = sorted(p.name for p in a.out_dir.iterdir())
    assert names == sorted(p.name for p in b.out_dir.iterdir())
    assert names == ["Makefile", "example_main.c", "toy_full.c", "toy_full.h", "toy_full_casadi.c", "toy_full_casadi.h"]
    for name in names:
        assert (a.out_dir / name).read_bytes() == (b.out_dir / name).read_bytes(), name


def test_example_loop_builds_with_make_and_runs(capi):
    make = shutil.which("make")
    if make is None:
        pytest.skip("`make` is not installed: the generated Makefile cannot be exercised")
    env = {**os.environ, "CC": find_compiler()}
    env.pop("CFLAGS", None)
    built = subprocess.run([make, "-C", str(capi.out_dir)], env=env, capture_output=True, text=True)
    assert built.returncode == 0, built.stdout + built.stderr
    assert "-Werror -pedantic" in built.stdout
    assert ("-Wdouble-promotion" in built.stdout) == (capi.real == "float")
    ran = subprocess.run(
        [make, "-s", "-C", str(capi.out_dir), "run", "STEPS=1500"], env=env, capture_output=True, text=True, timeout=60
    )
    assert ran.returncode == 0, ran.stdout + ran.stderr
    summary = dict(re.findall(r"(\w+)=(\S+)", ran.stdout))
    assert summary["status"] == "ok" and summary["steps"] == "1500"
    assert float(summary["final_abs_err"]) < 5e-3  # the toy law tracks the stub plant


HARNESS = r"""
/* Sanitizer harness: random, huge, zero and NaN inputs; invariants of the C API. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "@P@.h"

#define N @UP@_N
#define NXC @UP@_NXC
static unsigned long long rng_state = 88172645463325252ULL;
static double uniform(void) {
  rng_state ^= rng_state << 13; rng_state ^= rng_state >> 7; rng_state ^= rng_state << 17;
  return (double)(rng_state >> 11) * (1.0 / 9007199254740992.0);
}
static casadi_real pick(int mode) {
  switch (mode) {
    case 0: return (casadi_real)(4.0 * uniform() - 2.0);
    case 1: return uniform() < 0.5 ? (casadi_real)@HUGE@ : -(casadi_real)@HUGE@;
    case 2: return 0;
    default: return (casadi_real)NAN;
  }
}
static int mode_of(int trial) { return trial < 200 ? 0 : (int)(4.0 * uniform()); }
static void fill(casadi_real* x, int n, int trial) {
  int i;
  for (i = 0; i < n; ++i) x[i] = pick(mode_of(trial));
}

int main(void) {
  static @P@_state s;
  @P@_meas m;
  @P@_ref r;
  casadi_real u[N], q0[N], qd0[N], before[NXC > 0 ? NXC : 1];
  const casadi_real dts[5] = {(casadi_real)1e-3, 0, -1, (casadi_real)NAN, (casadi_real)@HUGE@};
  int trial, i, rc, bad = 0, counts[6] = {0, 0, 0, 0, 0, 0};
  memset(&m, 0, sizeof m);
  memset(&r, 0, sizeof r);
  if (@P@_step(&s, &m, &r, dts[0], u) != @UP@_ERR_NOT_INIT) bad++;
  if (@P@_init(0, q0, qd0) != @UP@_ERR_NULL || @P@_Id(0) != 0) bad++;
  for (trial = 0; trial < 2000; ++trial) {
    if (trial % 100 == 0) {
      fill(q0, N, trial); fill(qd0, N, trial);
      rc = @P@_init(&s, q0, qd0);
      if (rc != @UP@_OK && rc != @UP@_ERR_NONFINITE) bad++;
      if (rc != @UP@_OK && @P@_init(&s, (fill(q0, N, 0), q0), (fill(qd0, N, 0), qd0))) bad++;
    }
    fill(m.q, N, trial); fill(m.dq, N, trial); fill(m.I, N, trial);
    fill(r.qd, N, trial); fill(r.dqd, N, trial); fill(r.ddqd, N, trial); fill(r.dddqd, N, trial);
    memcpy(before, @P@_xc(&s), sizeof(casadi_real) * (size_t)NXC);
    rc = @P@_step(&s, &m, &r, trial < 200 ? dts[0] : dts[(int)(5.0 * uniform())], u);
    if (rc > 0 || rc < -5) { bad++; continue; }
    counts[-rc]++;
    for (i = 0; i < N; ++i) {
      if (rc == @UP@_OK && !isfinite(u[i])) bad++;
      if (rc != @UP@_OK && u[i] != 0) bad++;
    }
    if (rc != @UP@_OK && memcmp(before, @P@_xc(&s), sizeof(casadi_real) * (size_t)NXC)) bad++;
    for (i = 0; i < NXC; ++i) if (!isfinite(@P@_xc(&s)[i])) bad++;
  }
  if (@P@_step(0, &m, &r, dts[0], u) != @UP@_ERR_NULL) bad++;
  if (@P@_step(&s, 0, &r, dts[0], u) != @UP@_ERR_NULL) bad++;
  if (@P@_step(&s, &m, &r, dts[0], 0) != @UP@_ERR_NULL) bad++;
  printf("ok=%d dt=%d nonfinite=%d eval=%d bad=%d\n", counts[0], counts[2], counts[5], counts[4],
         bad);
  return bad != 0 || counts[0] < 200 || counts[2] == 0 || counts[5] == 0;
}
"""


def run_sanitized(cmd: list) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1",
        "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1",
    }
    args = [str(c) for c in cmd]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)


def test_sanitizers_catch_planted_bugs(tmp_path):
    """Oracle for the next test: this toolchain's ASan and UBSan do report under these flags."""
    src = tmp_path / "planted.c"
    src.write_text(
        "__attribute__((noinline)) static int at(const int* p, int i) { return p[i]; }\n"
        "int main(int argc, char** argv) {\n"
        "  int a[4] = {0, 1, 2, 3};\n"
        "  volatile int big = 2147483600;\n"
        "  if (argv[1][0] == 'a') return at(a, argc + 3);  /* stack overflow via a pointer */\n"
        "  return big + argc * 100 > 0;                    /* signed overflow */\n"
        "}\n"
    )
    exe = build_executable([src], tmp_path / "planted", flags=[*STRICT_FLAGS, *SANITIZE])
    for arg, report in (("a", "AddressSanitizer: stack-buffer-overflow"), ("u", "runtime error")):
        proc = run_sanitized([exe, arg])
        assert proc.returncode != 0 and report in proc.stderr, proc.stderr


@pytest.mark.slow
def test_step_is_clean_under_asan_and_ubsan(capi, tmp_path):
    huge = "1e38" if capi.real == "float" else "1e300"
    harness = tmp_path / "harness.c"
    harness.write_text(HARNESS.replace("@P@", capi.prefix).replace("@UP@", capi.prefix.upper()).replace("@HUGE@", huge))
    flags = [*STRICT_FLAGS, *(FLOAT_STRICT_FLAGS if capi.real == "float" else ()), *SANITIZE]
    exe = build_executable([harness, *capi.sources], tmp_path / "harness", flags=flags, include_dirs=[capi.out_dir])
    proc = run_sanitized([exe])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, proc.stderr
    assert "bad=0" in proc.stdout


# ------------------------------------------------------------------------------- bad laws


def permuted(step: ca.Function) -> ca.Function:
    """``step`` with its inputs (the state still last) and outputs in another order."""
    ins = ("qd", "q", "I", "dddqd", "dq", "ddqd", "dqd", "xc")
    outs = ("Itilde", "u", "dId", "dxc", "Id")
    args = {k: ca.SX.sym(k, step.sparsity_in(k).size1()) for k in ins}
    res = step.call(args)
    return ca.Function("step", [args[k] for k in ins], [res[k] for k in outs], list(ins), list(outs))


def test_capi_takes_positions_from_the_step_function(tmp_path):
    """The C API reads the law's input/output names from its function: another order, same law."""
    law = make_toy_law()
    unit = emit_capi(dataclasses.replace(law, step=permuted(law.step)), tmp_path / "perm")
    source = unit.source.read_text()
    assert "TOY_FULL_IN_QD, TOY_FULL_IN_Q, TOY_FULL_IN_I," in source
    assert "TOY_FULL_OUT_ITILDE, TOY_FULL_OUT_U, TOY_FULL_OUT_DID, TOY_FULL_OUT_XC_NEXT" in source
    lib, state, Meas, Ref = bind(unit, build(unit).library)
    real, n, p = c_real(unit.real), unit.n, unit.prefix
    arr = real * n
    rng = np.random.default_rng(11)
    q0, qd0 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    assert getattr(lib, f"{p}_init")(state, arr(*q0), arr(*qd0)) == 0
    xc, dt, worst = np.asarray(law.initial_state_fn(q0, qd0)).ravel(), 1e-3, 0.0
    for _ in range(10):
        meas = [rng.uniform(-1, 1, n) for _ in range(3)]
        ref = [rng.uniform(-1, 1, n) for _ in range(4)]
        m, r, u = Meas(*(arr(*v) for v in meas)), Ref(*(arr(*v) for v in ref)), arr()
        assert getattr(lib, f"{p}_step")(state, ctypes.byref(m), ctypes.byref(r), dt, u) == 0
        out = law.step(*meas, *ref, xc)  # the original order is the oracle
        xc = xc + dt * np.asarray(out[1]).ravel()
        worst = max(
            worst,
            rel_err(u[:], out[0]),
            rel_err(getattr(lib, f"{p}_Itilde")(state)[:n], out[4]),
            rel_err(getattr(lib, f"{p}_xc")(state)[: unit.nxc], xc),
        )
    assert worst <= TOLERANCE["double"], worst


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        ({"state_layout": (("nu", 0, 2), ("alpha_hat", 1, 3))}, ValueError, "overlap"),
        ({"state_layout": (("nu", 0, 4),)}, ValueError, "nxc=3"),
        ({"nxc": 4}, ValueError, "'xc'"),
        ({"n": 0}, ValueError, "law.n=0"),
        ({"step": "not a function"}, TypeError, "law.step"),
        ({"name": "bad-name"}, ValueError, "'toy_bad-name'"),
    ],
)
def test_bad_law_is_refused_naming_the_value(tmp_path, change, error, match):
    law = dataclasses.replace(make_toy_law(), **change)
    with pytest.raises(error, match=match):
        emit_capi(law, tmp_path)


def test_law_with_wrong_inputs_or_missing_attribute_is_refused(tmp_path):
    law = make_toy_law()
    x = ca.SX.sym("x", 2)
    wrong = ca.Function("step", [x], [x], ["q"], ["u"])
    with pytest.raises(ValueError, match=r"needs the inputs .*missing \['I', 'dddqd'"):
        emit_capi(dataclasses.replace(law, step=wrong), tmp_path)

    class NoLayout:
        name, robot_name, n, nxc = "full", "toy", 2, 3
        step, initial_state_fn = law.step, law.initial_state_fn

    with pytest.raises(TypeError, match="state_layout"):
        emit_capi(NoLayout(), tmp_path)
    with pytest.raises(ValueError, match="StubPlant.R"):
        StubPlant(R=(1.0, -1.0))
    with pytest.raises(ValueError, match="StubPlant.J has 3 values"):
        emit_capi(law, tmp_path, plant=StubPlant(J=(1.0, 2.0, 3.0)))
