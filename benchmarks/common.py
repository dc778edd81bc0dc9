"""Shared pieces of the benchmark cases: settings, timing statistics, tables, the machine,
the C timing harness and a per-run context that derives/builds/emits each thing once."""

from __future__ import annotations

import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# ---------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Settings:
    """Sizes of one benchmark run (``quick`` shrinks everything to about a minute)."""

    quick: bool
    work_dir: Path
    reps: int  # repetitions of every timed comparison
    sim_horizon: float  # case 1, compiled run [s of simulated time]
    sim_dt: float
    python_steps: int  # case 1, steps of the NumPy and VM loops per repetition
    verify_steps: int  # case 1, steps of the trajectory agreement check
    c_target_s: float  # case 2/3, wall time of one timed repetition in the C harness
    pin_calls: int  # case 2, Pinocchio calls per repetition
    build_reps: int  # case 4, cold builds per unit
    memory_steps: int  # case 5
    robots: tuple[str, ...] = ("two_link_benchmark", "ur5", "panda")

    @classmethod
    def create(cls, quick: bool, work_dir: Path) -> Settings:
        if quick:
            return cls(
                quick=True,
                work_dir=work_dir,
                reps=3,
                sim_horizon=1.0,
                sim_dt=1e-5,
                python_steps=300,
                verify_steps=1000,
                c_target_s=0.05,
                pin_calls=2000,
                build_reps=1,
                memory_steps=10**6,
            )
        return cls(
            quick=False,
            work_dir=work_dir,
            reps=5,
            sim_horizon=10.0,
            sim_dt=1e-5,
            python_steps=2000,
            verify_steps=1000,
            c_target_s=0.2,
            pin_calls=20000,
            build_reps=3,
            memory_steps=10**7,
        )


# ---------------------------------------------------------------------------------- statistics


def summary(samples: Sequence[float]) -> dict[str, float]:
    """Median and range of repeated measurements."""
    xs = [float(x) for x in samples]
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def repeat(fn: Callable[[], float], reps: int) -> dict[str, float]:
    """Call ``fn`` (which returns one measurement) ``reps`` times; summary of the results."""
    return summary([fn() for _ in range(reps)])


def timed(fn: Callable[[], object]) -> tuple[float, object]:
    """(wall seconds, result) of one call."""
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def ratio(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    """a / b for two summaries: median ratio and the extreme ratios of the ranges."""
    return {"median": a["median"] / b["median"], "min": a["min"] / b["max"], "max": a["max"] / b["min"]}


def loglog_slope(n: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares exponent p of y ~ c n^p."""
    ln, ly = np.log(np.asarray(n, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(ln, ly, 1)[0])


# ---------------------------------------------------------------------------------- formatting


def fmt(x: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits, thousands without exponent."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if x == 0:
        return "0"
    mag = abs(x)
    if mag >= 10**digits:
        return f"{x:,.0f}"
    if mag < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{max(0, digits - 1 - int(math.floor(math.log10(mag))))}f}"


def fmt_range(s: dict[str, float], scale: float = 1.0, digits: int = 3) -> str:
    """``median (min–max)``."""
    return f"{fmt(s['median'] * scale, digits)} ({fmt(s['min'] * scale, digits)}–{fmt(s['max'] * scale, digits)})"


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A markdown table."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


# ---------------------------------------------------------------------------------- machine


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cpu_mhz() -> float | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                return float(line.split(":", 1)[1])
    except (OSError, ValueError):
        pass
    return None


def machine() -> dict[str, object]:
    """What ran the benchmark."""
    import casadi
    import pinocchio

    from rled.codegen.compiler import find_compiler

    cc = find_compiler()
    try:
        cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        cc_version = "unknown"
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    mem_total = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_total = int(line.split()[1]) * 1024
    except OSError:
        pass
    return {
        "cpu": _cpu_model(),
        "cpu_mhz": _cpu_mhz(),
        "cores": os.cpu_count(),
        "cores_usable": affinity,
        "memory_bytes": mem_total,
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "casadi": casadi.__version__,
        "pinocchio": pinocchio.__version__,
        "compiler": cc,
        "compiler_version": cc_version,
    }


# ---------------------------------------------------------------------------------- C harness

HARNESS_FLAGS = ("-O2", "-std=c99")


def _c_array(values: np.ndarray) -> str:
    vals = np.asarray(values, float).ravel()
    return "{" + ", ".join(repr(float(v)) for v in vals) + "}" if vals.size else "{0}"


def harness_source(unit, inputs: dict[str, Sequence[np.ndarray]]) -> str:
    """A C main that times each function of ``unit`` named in ``inputs`` in a tight loop.

    Each function is called on fixed inputs: first a calibration (calls doubled until 20 ms),
    then ``reps`` repetitions of ``target`` seconds each, timed with clock_gettime(MONOTONIC);
    it prints ``TIME <name> <rep> <ns per call>`` and then ``OUT <name> <k> <values...>`` with
    every output's nonzeros for the caller to check against CasADi. The unit is compiled as a
    separate translation unit (no cross-unit inlining), so no call can be optimised away.
    """
    lines = [
        "#define _POSIX_C_SOURCE 199309L",
        "#include <stdio.h>",
        "#include <stdlib.h>",
        "#include <time.h>",
        f'#include "{unit.header.name}"',
        "",
        "static double now(void) {",
        "  struct timespec ts;",
        "  clock_gettime(CLOCK_MONOTONIC, &ts);",
        "  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;",
        "}",
        "",
        "typedef int (*fn_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);",
        "",
        "static void bench(const char* name, fn_t f, const casadi_real** arg, casadi_real** res,",
        "                  casadi_int* iw, casadi_real* w, double target, int reps) {",
        "  long n = 1, i;",
        "  int r;",
        "  double t0, dt;",
        "  for (;;) {",
        "    t0 = now();",
        "    for (i = 0; i < n; ++i) f(arg, res, iw, w, 0);",
        "    dt = now() - t0;",
        "    if (dt > 0.02 || n > (1L << 40)) break;",
        "    n *= 2;",
        "  }",
        "  n = (long)(n * target / dt) + 1;",
        "  for (r = 0; r < reps; ++r) {",
        "    t0 = now();",
        "    for (i = 0; i < n; ++i) f(arg, res, iw, w, 0);",
        "    dt = now() - t0;",
        '    printf("TIME %s %d %.6e %ld\\n", name, r, dt / (double)n * 1e9, n);',
        "  }",
        "}",
        "",
    ]
    main = [
        "int main(int argc, char** argv) {",
        "  double target = argc > 1 ? atof(argv[1]) : 0.2;",
        "  int reps = argc > 2 ? atoi(argv[2]) : 5;",
        "  int k;",
    ]
    for fname, args in inputs.items():
        f = unit.function(fname)
        sym = f.name
        m = f.macro
        if len(args) != len(f.nnz_in):
            raise ValueError(f"{sym} takes {len(f.nnz_in)} inputs, got {len(args)}")
        for i, a in enumerate(args):
            if np.asarray(a).size != f.nnz_in[i]:
                raise ValueError(f"{sym} input {i} needs {f.nnz_in[i]} values, got {np.asarray(a).size}")
            lines.append(f"static casadi_real {sym}_in{i}[{max(1, f.nnz_in[i])}] = {_c_array(a)};")
        for i, nnz in enumerate(f.nnz_out):
            lines.append(f"static casadi_real {sym}_out{i}[{max(1, nnz)}];")
        lines += [
            f"static const casadi_real* {sym}_arg[{m}_SZ_ARG + 1];",
            f"static casadi_real* {sym}_res[{m}_SZ_RES + 1];",
            f"static casadi_int {sym}_iw[{m}_SZ_IW + 1];",
            f"static casadi_real {sym}_w[{m}_SZ_W + 1];",
            "",
        ]
        main += [f"  {sym}_arg[{i}] = {sym}_in{i};" for i in range(len(f.nnz_in))]
        main += [f"  {sym}_res[{i}] = {sym}_out{i};" for i in range(len(f.nnz_out))]
        main.append(f'  bench("{sym}", {sym}, {sym}_arg, {sym}_res, {sym}_iw, {sym}_w, target, reps);')
        for i, nnz in enumerate(f.nnz_out):
            main += [
                f'  printf("OUT {sym} {i}");',
                f'  for (k = 0; k < {nnz}; ++k) printf(" %.17g", (double){sym}_out{i}[k]);',
                '  printf("\\n");',
            ]
    main += ["  return 0;", "}"]
    return "\n".join(lines + main) + "\n"


@dataclass
class HarnessResult:
    ns: dict[str, dict[str, float]]  # per C symbol
    calls: dict[str, int]
    outputs: dict[str, list[np.ndarray]]
    build_s: float


def run_harness(
    unit, obj: Path, inputs: dict[str, Sequence[np.ndarray]], out_dir: Path, target_s: float, reps: int
) -> HarnessResult:
    """Write, compile (-O2, linked with the unit's object) and run the timing harness."""
    from rled.codegen.compiler import find_compiler

    out_dir.mkdir(parents=True, exist_ok=True)
    src = out_dir / f"{unit.name}_{unit.real}_harness.c"
    exe = out_dir / f"{unit.name}_{unit.real}_harness"
    src.write_text(harness_source(unit, inputs))
    cmd = [find_compiler(), *HARNESS_FLAGS, f"-I{unit.out_dir}", str(src), str(obj), "-o", str(exe), "-lm"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    build_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"harness build failed: {' '.join(cmd)}\n{proc.stderr}")
    proc = subprocess.run([str(exe), repr(target_s), str(reps)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"harness {exe} failed (exit {proc.returncode}): {proc.stderr}")
    times: dict[str, list[float]] = {}
    calls: dict[str, int] = {}
    outputs: dict[str, list[np.ndarray]] = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if parts[0] == "TIME":
            times.setdefault(parts[1], []).append(float(parts[3]))
            calls[parts[1]] = int(parts[4])
        elif parts[0] == "OUT":
            outputs.setdefault(parts[1], []).append(np.array([float(v) for v in parts[3:]]))
    return HarnessResult(ns={k: summary(v) for k, v in times.items()}, calls=calls, outputs=outputs, build_s=build_s)


def casadi_nonzeros(f, args: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The nonzeros of every output of the CasADi function ``f`` at ``args`` (C order)."""
    out = f.call([np.asarray(a, float) for a in args])
    return [np.array(o.nonzeros(), float) for o in out]


def max_rel_error(got: Sequence[np.ndarray], want: Sequence[np.ndarray]) -> float:
    """Largest |got - want| over all outputs, relative to the largest |want| of that output."""
    worst = 0.0
    for g, w in zip(got, want, strict=False):
        if w.size == 0:
            continue
        scale = max(float(np.max(np.abs(w))), 1e-300)
        worst = max(worst, float(np.max(np.abs(g - w))) / scale)
    return worst


# ---------------------------------------------------------------------------------- context


@dataclass
class Context:
    """Things several cases need, made once per run (first use is timed and recorded)."""

    settings: Settings
    _dynamics: dict[str, object] = field(default_factory=dict)
    _laws: dict[tuple[str, str], object] = field(default_factory=dict)
    _units: dict[tuple[str, str, str], object] = field(default_factory=dict)
    _objects: dict[tuple[str, str, str], tuple[Path, float]] = field(default_factory=dict)

    def dynamics(self, robot: str):
        if robot not in self._dynamics:
            from rled import robot_models

            self._dynamics[robot] = robot_models.derive(robot_models.load_robot(robot))
        return self._dynamics[robot]

    def law(self, robot: str, law: str):
        key = (robot, law)
        if key not in self._laws:
            from rled import controllers
            from rled.studies.scenario.model import default_gains

            dyn = self.dynamics(robot)
            self._laws[key] = controllers.build_law(law, dyn, default_gains(dyn.robot))
        return self._laws[key]

    def unit(self, robot: str, name: str, real: str, functions: dict[str, object]):
        """Emit ``functions`` as unit ``<robot-short>_<name>`` (cached per robot/name/real)."""
        from rled.codegen.emitter import emit

        key = (robot, name, real)
        if key not in self._units:
            short = {"two_link_benchmark": "twolink"}.get(robot, robot)
            out = self.settings.work_dir / "units" / real
            self._units[key] = emit(functions, out, prefix=f"{short}_{name}", real=real)
        return self._units[key]

    def object(self, unit) -> tuple[Path, float]:
        """The unit compiled to an object with the library's strict flags and -O2: (path, seconds)."""
        from rled.codegen.compiler import OPTIMISATION_FLAGS, compile_object
        from rled.codegen.host_build import strict_flags

        key = (unit.name, unit.real, str(unit.source))
        if key not in self._objects:
            obj = unit.out_dir / f"{unit.name}.o"
            t0 = time.perf_counter()
            compile_object(
                unit.source, obj, flags=[*strict_flags(unit.real), *OPTIMISATION_FLAGS], include_dirs=[unit.out_dir]
            )
            self._objects[key] = (obj, time.perf_counter() - t0)
        return self._objects[key]


def object_size(obj: Path) -> dict[str, int]:
    """text/data/bss of an object (``size``), and its file size."""
    from rled.codegen.compiler import find_tool

    out = {"file_bytes": obj.stat().st_size}
    try:
        proc = subprocess.run([find_tool("size", "SIZE"), str(obj)], capture_output=True, text=True)
        text, data, bss = proc.stdout.splitlines()[1].split()[:3]
        out.update(text=int(text), data=int(data), bss=int(bss))
    except (OSError, IndexError, ValueError, RuntimeError):
        pass
    return out
