"""codegen.emit / codegen.build against independent oracles.

Oracles: the symbolic CasADi functions evaluated in Python (round trip); the C compiler itself
under strict warnings (-Wdouble-promotion -Wfloat-conversion for float); ``nm -u`` on the
objects (no allocator, no double-precision libm call in a float unit); CasADi's raw float output,
which must fail the same flags (so the post-processing is what makes the unit pass); a
hand-written C file calling malloc (so the heap audit can fail).
"""

from __future__ import annotations

import importlib
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from rled.codegen import compiler
from rled.codegen.compiler import (
    STRICT_FLAGS,
    CompilationError,
    CompilerNotFoundError,
    compile_object,
)
from rled.codegen.emitter import MATH_FUNCTIONS, emit, postprocess, void_unused_parameters
from rled.codegen.host_build import (
    FLOAT_STRICT_FLAGS,
    HeapAllocationError,
    build,
    check_no_heap,
    load,
)

build_mod = importlib.import_module("rled.codegen.host_build")

log = logging.getLogger(__name__)

REALS = ("double", "float")
TOLERANCE = {"double": 1e-12, "float": 1e-4}


pytestmark = pytest.mark.usefixtures("private_cache")


def make_functions() -> list[ca.Function]:
    """Fresh test functions: an SX one with the math that float post-processing must rewrite,
    an MX one (CasADi's auxiliary routines: dense mtimes, norms, QR solve), one pre-prefixed."""
    x, y = ca.SX.sym("x", 2), ca.SX.sym("y", 2)
    A = ca.DM([[1.5, 0.25], [-0.3, 2.0]])
    z = ca.mtimes(A, x) + ca.sin(y) * ca.cos(x[0]) + ca.sqrt(ca.fabs(y) + 0.1) * ca.sign(x)
    w = (
        ca.if_else(x[0] > 0.5, ca.norm_2(x), 1e-3 * y[1])
        + ca.exp(-(x[1] ** 2))
        + ca.atan2(x[0], y[0])
        + ca.fmax(x[0], y[1])
        + ca.tanh(y[0]) / 3.0
    )
    dyn = ca.Function("dyn", [x, y], [z, w], ["x", "y"], ["z", "w"])

    v, M = ca.MX.sym("v", 3), ca.MX.sym("M", 3, 3)
    B = ca.DM([[2.0, 0.1, 0.0], [0.1, 3.0, 0.2], [0.0, 0.2, 4.0]])
    mx = ca.Function(
        "mx",
        [v, M],
        [
            ca.mtimes(M, v) * ca.norm_2(v) + ca.if_else(ca.norm_1(v) > 1, ca.sqrt(ca.fabs(v)), ca.sign(v) * 0.1),
            ca.solve(ca.mtimes(M.T, M) + B, v),
            ca.norm_inf(v) + ca.mmax(v) + ca.dot(v, ca.cos(v)),
        ],
        ["v", "M"],
        ["r", "s", "t"],
    )
    a = ca.SX.sym("a")
    pre = ca.Function("toy_gain", [a], [2.5 * a * a], ["a"], ["g"])
    return [dyn, mx, pre]


def random_inputs(f: ca.Function, rng: np.random.Generator) -> list[np.ndarray]:
    return [rng.uniform(-2.0, 2.0, size=f.size_in(i)) for i in range(f.n_in())]


@pytest.fixture(params=REALS)
def real(request) -> str:
    return request.param


# ------------------------------------------------------------------------------- emission


def test_emit_describes_unit_and_sizes_are_in_the_header(tmp_path):
    unit = emit(make_functions(), tmp_path, prefix="toy", real="double")
    assert unit.names == ("toy_dyn", "toy_mx", "toy_gain")
    assert unit.source == tmp_path / "toy.c" and unit.header == tmp_path / "toy.h"
    header = unit.header.read_text()
    assert header.count("#ifndef TOY_H_INCLUDED") == 1
    for f in unit.functions:
        for kind, value in (("SZ_ARG", f.sz_arg), ("SZ_RES", f.sz_res), ("SZ_IW", f.sz_iw), ("SZ_W", f.sz_w)):
            assert f"#define {f.name.upper()}_{kind} {value}\n" in header
    mx = unit.function("mx")
    assert mx.name_in == ("v", "M") and mx.nnz_in == (3, 9) and mx.sz_w > 0
    assert "_alloc_mem" not in unit.source.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("real", REALS)
def test_unit_compiles_strict_without_heap(tmp_path, real):
    unit = emit(make_functions(), tmp_path, prefix="toy", real=real)
    # check_no_heap compiles the unit with STRICT_FLAGS (+ float warnings) and -O2
    undefined = check_no_heap(unit)
    double_math = sorted(undefined & MATH_FUNCTIONS)
    float_math = sorted(s for s in undefined if s.endswith("f") and s[:-1] in MATH_FUNCTIONS)
    if real == "float":
        assert not double_math, f"float unit still calls double libm: {double_math}"
        assert float_math, "expected float libm calls (sinf, ...) in the float unit"
    else:
        assert double_math and not float_math


def test_raw_casadi_float_output_fails_the_float_flags(tmp_path):
    """Oracle for the post-processing: without it the same functions do not pass."""
    gen = ca.CodeGenerator("raw", {"with_header": True, "casadi_real": "float"})
    for f in make_functions():
        gen.add(f)
    gen.generate(str(tmp_path) + "/")
    with pytest.raises(CompilationError, match="double-promotion|unused parameter"):
        compile_object(tmp_path / "raw.c", tmp_path / "raw.o", flags=[*STRICT_FLAGS, *FLOAT_STRICT_FLAGS])


def test_regeneration_is_byte_identical_and_path_free(tmp_path):
    a = emit(make_functions(), tmp_path / "a", prefix="toy", real="float")
    b = emit(make_functions(), tmp_path / "elsewhere" / "b", prefix="toy", real="float")
    stamp = a.source.stat().st_mtime_ns
    again = emit(make_functions(), tmp_path / "a", prefix="toy", real="float")
    for pa, pb in ((a.source, b.source), (a.header, b.header)):
        assert pa.read_bytes() == pb.read_bytes()
        assert str(tmp_path) not in pa.read_text()
    assert again == a
    assert a.source.stat().st_mtime_ns == stamp, "unchanged unit must not be rewritten"


@pytest.mark.slow
def test_regeneration_in_another_process_is_byte_identical(tmp_path):
    """Another interpreter (other hash seed, other addresses) emits the same bytes."""
    here = emit(make_functions(), tmp_path / "here", prefix="toy", real="float")
    script = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "from test_codegen_emit import make_functions\n"
        "from rled.codegen.emitter import emit\n"
        "emit(make_functions(), sys.argv[2], prefix='toy', real='float')\n"
    )
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parent), str(tmp_path / "there")], env=env, check=True
    )
    for path in (here.source, here.header):
        assert path.read_bytes() == (tmp_path / "there" / path.name).read_bytes()


# ------------------------------------------------------------------------------- round trip


@pytest.mark.slow
def test_round_trip_matches_symbolic(tmp_path, real):
    functions = make_functions()
    unit = emit(functions, tmp_path, prefix="toy", real=real)
    t0 = time.perf_counter()
    result = build(unit)
    compile_s = time.perf_counter() - t0
    compiled = load(unit, result)
    check_no_heap(result.library)  # the shared library too, via nm -u -D
    rng = np.random.default_rng(7)
    worst = 0.0
    for f in functions:
        c = compiled["toy_" + f.name().removeprefix("toy_")]
        for _ in range(50):
            args = random_inputs(f, rng)
            for expect, got in zip(f.call(args), c.call(args), strict=False):
                e, g = np.asarray(expect).ravel(), np.asarray(got).ravel()
                rel = np.max(np.abs(g - e)) / max(np.max(np.abs(e)), 1e-300)
                worst = max(worst, rel)
    log.info("%s round trip: worst relative error %.3e, compile %.2f s", real, worst, compile_s)
    assert worst <= TOLERANCE[real]
    if real == "float":
        assert worst > 1e-9, "float unit evaluated in double precision?"


@pytest.mark.slow
def test_second_build_is_cached_and_skips_the_compiler(tmp_path, monkeypatch):
    unit = emit(make_functions(), tmp_path, prefix="toy", real="double")
    first = build(unit)
    assert not first.cached
    unit = emit(make_functions(), tmp_path, prefix="toy", real="double")  # re-declared

    def no_compiler(*args, **kwargs):
        raise AssertionError(f"compiler invoked on a cached build: {args[0]}")

    monkeypatch.setattr(compiler.subprocess, "run", no_compiler)
    second = build(unit)
    assert second.cached and second.library == first.library and second.key == first.key


def test_float_library_without_host_interface_is_refused(tmp_path):
    unit = emit(make_functions()[:1], tmp_path, prefix="toy", real="float")
    raw = build(unit, host_interface=False)
    with pytest.raises(ValueError, match="host_interface=True"):
        load(unit, raw)


# ------------------------------------------------------------------------------- errors


def _free() -> ca.Function:
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    return ca.Function("free", [x], [x * p], {"allow_free": True})


@pytest.mark.parametrize(
    ("functions", "kwargs", "error", "match"),
    [
        ([], {}, ValueError, "empty"),
        (lambda: [make_functions()[0], make_functions()[0]], {}, ValueError, "toy_dyn"),
        (lambda: make_functions()[:1], {"real": "half"}, ValueError, "'half'"),
        ([42], {}, TypeError, "int"),
        (lambda: make_functions()[0], {}, TypeError, "list"),
        (lambda: make_functions()[:1], {"prefix": "1toy"}, ValueError, "'1toy'"),
        (lambda: {"bad name": make_functions()[0]}, {}, ValueError, "'bad name'"),
        (lambda: {"f": make_functions()[2], "f_work": make_functions()[2]}, {}, ValueError, "toy_f_work"),
        (lambda: [_free()], {}, ValueError, "free"),
        (lambda: {"f0": make_functions()[0]}, {}, ValueError, "internal symbol"),
    ],
)
def test_bad_input_names_the_value(tmp_path, functions, kwargs, error, match):
    functions = functions() if callable(functions) else functions
    with pytest.raises(error, match=match):
        emit(functions, tmp_path, **{"prefix": "toy", **kwargs})


def test_constant_out_of_float_range_is_refused(tmp_path):
    x = ca.SX.sym("x")
    f = ca.Function("big", [x], [x * 1e300])
    with pytest.raises(ValueError, match="1.0000000000000001e\\+300"):
        emit([f], tmp_path, prefix="toy", real="float")
    emit([f], tmp_path, prefix="toy", real="double")  # fine in double


@pytest.mark.parametrize("how", ["CC", "PATH"])
def test_missing_compiler_names_the_fix(tmp_path, monkeypatch, how):
    unit = emit(make_functions()[:1], tmp_path, prefix="toy")
    if how == "CC":
        monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
        match = "CC is set to"
    else:
        monkeypatch.delenv("CC", raising=False)
        monkeypatch.setenv("PATH", "")
        match = "install one"
    with pytest.raises(CompilerNotFoundError, match=match):
        build(unit)


def test_heap_audit_catches_malloc(tmp_path):
    src = tmp_path / "leaky.c"
    src.write_text(
        "#include <stdlib.h>\ndouble* leaky(int n) { double* p = malloc((size_t)n * sizeof *p); return p; }\n"
    )
    with pytest.raises(HeapAllocationError, match="malloc"):
        check_no_heap(src)
    obj = compile_object(src, tmp_path / "leaky.o")
    assert "malloc" in build_mod.undefined_symbols(obj)


# ------------------------------------------------------------------------------- post-processing


def test_float_postprocessing_rewrites_code_only():
    code = (
        "/* 1.5 stays, sin(x) stays */\n"
        'const char* s = "2.5 sqrt(";\n'
        "a0=1.5000000000000000e+00; a1=(2.*a3); a2=1e-3; a4=.5; a5=3; a6=a1e5;\n"
        "a7=sqrt( a0)+sin(a1)*casadi_fabs(a2)+fmax(a0,a1)+casadi_sq(a3); x[10]=0;\n"
    )
    out = postprocess(code, "float")
    assert "/* 1.5 stays, sin(x) stays */" in out and '"2.5 sqrt("' in out
    expected = (
        "1.5000000000000000e+00f;",
        "(2.f*a3)",
        "1e-3f;",
        ".5f;",
        "a5=3;",
        "a6=a1e5;",
        "sqrtf( a0)",
        "sinf(a1)",
        "casadi_fabs(a2)",
        "fmaxf(a0,a1)",
        "x[10]=0;",
    )
    for piece in expected:
        assert piece in out, piece
    assert postprocess(code, "double") == code


def test_unused_parameters_are_voided():
    code = (
        '#ifdef __cplusplus\nextern "C" {\n#endif\n'
        "static int f(const double** arg, double** res, long long* iw, double* w, int mem) {\n"
        "  res[0][0] = arg[0][0];\n  return 0;\n}\n"
        "double g(double x) { return x;}\n"
        "static const int s[2] = {1, 2};\n"
        '#ifdef __cplusplus\n} /* extern "C" */\n#endif\n'
    )
    out = void_unused_parameters(code)
    assert "{\n  (void)iw;\n  (void)w;\n  (void)mem;\n  res[0][0]" in out
    assert "(void)arg" not in out and "(void)x" not in out and out.count("(void)") == 3
    # the result compiles under -Wextra -Werror
    path = Path(os.environ["RLED_CACHE_DIR"]) / "voided.c"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(out + "int use(void) { return s[0] + (int)g(1.0) + f(0, 0, 0, 0, 0); }\n")
    compile_object(path, path.with_suffix(".o"))
