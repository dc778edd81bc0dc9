"""rled.codegen.trig: the float units' own sine and cosine, and the pass that shares one call per angle.

Oracles: NumPy's double-precision sin/cos of the same float arguments (their error, ~1e-16, is
nothing at float's 6e-8); hand-written C snippets for the pass (which call must be shared and
which must not).
"""

from __future__ import annotations

import ctypes
import re

import numpy as np
import pytest

from rled.codegen.compiler import build_shared
from rled.codegen.trig import ABS_ERROR_BOUND, EXACT_MAX, SINCOS_C, self_contained_trig

HARNESS = (
    SINCOS_C
    + """
void rled_sincos_many(const float* x, float* s, float* c, int n) {
  int i;
  for (i = 0; i < n; ++i) rled_sincosf(x[i], s + i, c + i);
}
"""
)


@pytest.fixture(scope="module")
def sincos(tmp_path_factory):
    """``sincos(x) -> (s, c)`` of the emitted C, built with the units' strict float flags."""
    src = tmp_path_factory.mktemp("trig") / "rled_trig_harness.c"
    src.write_text(HARNESS)
    built = build_shared(
        [src],
        name="rled_trig_harness",
        cache_dir=src.parent / "cache",
        flags=(
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-Wdouble-promotion",
            "-Wfloat-conversion",
            "-ffp-contract=off",
        ),
    )
    lib = ctypes.CDLL(str(built.library))
    ptr = ctypes.POINTER(ctypes.c_float)

    def run(x):
        x = np.ascontiguousarray(x, dtype=np.float32)
        s, c = np.empty_like(x), np.empty_like(x)
        lib.rled_sincos_many(x.ctypes.data_as(ptr), s.ctypes.data_as(ptr), c.ctypes.data_as(ptr), ctypes.c_int(x.size))
        return s, c

    return run


def dense_arguments() -> np.ndarray:
    """|x| <= 1e4 every ~5e-3 rad, random angles up to EXACT_MAX, the floats next to multiples
    of pi/2 (the worst cancellation of the reduction), and tiny and subnormal values."""
    rng = np.random.default_rng(7)
    grid = np.linspace(-1e4, 1e4, 4_000_001, dtype=np.float64).astype(np.float32)
    wide = rng.uniform(-EXACT_MAX, EXACT_MAX, 1_000_000).astype(np.float32)
    k = np.arange(-65536, 65537, dtype=np.float64)
    near = (k * np.pi / 2).astype(np.float32)
    near = near[np.abs(near) <= EXACT_MAX]
    steps, above, below = [near], near, near
    for _ in range(3):
        above, below = np.nextafter(above, np.float32(np.inf)), np.nextafter(below, np.float32(-np.inf))
        steps += [above, below]
    tiny = np.array([0.0, -0.0, 1e-45, -1e-45, 1e-39, -3e-38, 1.2e-38, 1e-20, -1e-8, 3e-4], dtype=np.float32)
    return np.concatenate([grid, wide, *steps, tiny])


def test_accuracy_against_double_precision_on_a_dense_range(sincos):
    x = dense_arguments()
    s, c = sincos(x)
    xd = x.astype(np.float64)
    err_s, err_c = np.abs(s - np.sin(xd)), np.abs(c - np.cos(xd))
    assert err_s.max() <= ABS_ERROR_BOUND and err_c.max() <= ABS_ERROR_BOUND, (err_s.max(), err_c.max())
    # near zero the sine is relatively accurate too (the reduction is exact there): <= 1 ulp
    small = (np.abs(xd) < 0.5) & (xd != 0)
    ulp = np.spacing(np.abs(np.sin(xd[small])).astype(np.float32)).astype(np.float64)
    assert np.max(np.abs(s[small] - np.sin(xd[small])) / ulp) <= 1.0
    assert np.all(s[x == 0] == 0) and np.all(c[x == 0] == 1)


def test_beyond_the_range_finite_bounded_and_within_the_arguments_resolution(sincos):
    rng = np.random.default_rng(8)
    x = np.concatenate(
        [rng.uniform(EXACT_MAX, 1e7, 20_000), 10.0 ** rng.uniform(7, 38.5, 20_000), [np.finfo(np.float32).max]]
    ).astype(np.float32)
    x = np.concatenate([x, -x])
    s, c = sincos(x)
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(c))
    assert np.all(np.abs(s) <= 1) and np.all(np.abs(c) <= 1)
    assert np.abs(s.astype(np.float64) ** 2 + c.astype(np.float64) ** 2 - 1).max() < 1e-6
    mid = np.abs(x) < 1e7  # the angle moves by a few ulp(x) in the 2 pi fold
    slack = 4 * np.spacing(np.abs(x[mid])).astype(np.float64) + ABS_ERROR_BOUND
    xd = x[mid].astype(np.float64)
    assert np.all(np.abs(s[mid] - np.sin(xd)) <= slack) and np.all(np.abs(c[mid] - np.cos(xd)) <= slack)


def test_nan_and_infinity_give_nan(sincos):
    s, c = sincos(np.array([np.nan, np.inf, -np.inf], dtype=np.float32))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


UNIT = """#include <math.h>
static int casadi_f0(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  casadi_real a0, a1, a2, a3, a4;
  a0=arg[0][0];
  a1=sinf(a0);
  a2=cosf(a0);
  a3=sinf(a0);
  a0=(a0+a1);
  a4=cosf(a0);
  a0=tanf(sinf(a2));
  w[2]=sinf(w[1]);
  res[0][0]=a4;
  return 0;
}
static int casadi_f1(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  casadi_real a0;
  a0=arg[0][0];
  a0=cosf(a0);
  res[0][0]=a0;
  return 0;
}
"""


def test_one_call_per_angle_and_no_libm_trig_left():
    text = self_contained_trig(UNIT)
    body0 = text[text.index("casadi_f0") : text.index("casadi_f1")]
    # sin, cos and sin of the same a0 share call 0; cos of the reassigned a0 is call 1; the
    # nested sinf(a2) goes through the wrapper; nothing is shared with casadi_f1.
    assert body0.count("rled_sincosf(a0, &rled_s0, &rled_c0);") == 1
    assert "a1=rled_s0;" in body0 and "a2=rled_c0;" in body0 and "a3=rled_s0;" in body0
    assert "rled_sincosf(a0, &rled_s1, &rled_c1);" in body0 and "a4=rled_c1;" in body0
    assert "tanf(rled_sinf(a2))" in body0 and "w[2]=rled_sinf(w[1]);" in body0  # not shared: w is memory
    assert "rled_sincosf(a0, &rled_s0, &rled_c0);" in text[text.index("casadi_f1") :]
    assert "static float rled_sinf" in text and "static float rled_cosf" not in text
    assert not re.search(r"(?<![\w.])(sinf|cosf)\(", text)
    assert self_contained_trig("int f(void) { return 0; }\n") == "int f(void) { return 0; }\n"
