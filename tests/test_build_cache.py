"""The build cache verifies what sits under its key before loading it (issue 10, defect 3).

Each case builds a real library, damages the cached binary on disk (truncation, flipped bytes,
random bytes, another unit's valid library swapped in, a missing record) and builds and loads it
again in a fresh process, which must print the right numbers, log the damage and rebuild once.
The oracle is numpy's value of the function the unit was emitted from. Processes are separate
because loading a damaged library can kill the process (bus error, illegal instruction).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = r"""
import json, sys
import casadi as ca
from pathlib import Path
from rled.codegen import build, emit, load
kind, out, cache = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
x = ca.SX.sym("x")
expr = ca.sin(x) * 2 if kind == "sin" else ca.cos(x) * 3
unit = emit([ca.Function("f", [x], [expr], ["x"], ["y"])], out, prefix="u")
built = build(unit, cache_dir=cache)
value = float(load(unit, built)["u_f"](0.5))
print(json.dumps({"value": value, "cached": built.cached, "library": str(built.library)}))
"""

EXPECTED = {"sin": 2 * np.sin(0.5), "cos": 3 * np.cos(0.5)}


def _run(kind: str, tmp: Path, cache: Path) -> tuple[subprocess.CompletedProcess, dict | None]:
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, kind, str(tmp / kind), str(cache)], capture_output=True, text=True, timeout=300
    )
    data = json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else None
    return proc, data


def _damage_truncate(lib: Path, other: Path) -> None:
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 3])


def _damage_flip(lib: Path, other: Path) -> None:
    data = bytearray(lib.read_bytes())
    for i in range(len(data) // 4, len(data) // 2, 7):
        data[i] ^= 0xFF
    lib.write_bytes(bytes(data))


def _damage_random(lib: Path, other: Path) -> None:
    lib.write_bytes(np.random.default_rng(0).integers(0, 256, 20000, dtype=np.uint8).tobytes())


def _damage_swap(lib: Path, other: Path) -> None:
    lib.write_bytes(other.read_bytes())  # a valid library with the same symbols, another function


def _damage_swap_with_record(lib: Path, other: Path) -> None:
    lib.write_bytes(other.read_bytes())
    record = "rled-build.json"
    (lib.parent / record).write_bytes((other.parent / record).read_bytes())


def _damage_no_record(lib: Path, other: Path) -> None:
    (lib.parent / "rled-build.json").unlink()
    _damage_swap(lib, other)


@pytest.mark.parametrize(
    "damage",
    [_damage_truncate, _damage_flip, _damage_random, _damage_swap, _damage_swap_with_record, _damage_no_record],
    ids=["truncated", "flipped-bytes", "random-bytes", "other-library", "other-library-and-record", "no-record"],
)
@pytest.mark.slow
def test_damaged_cached_library_is_detected_removed_and_rebuilt(tmp_path, damage):
    cache = tmp_path / "cache"
    proc, first = _run("sin", tmp_path, cache)
    assert proc.returncode == 0, proc.stderr
    assert first["value"] == pytest.approx(EXPECTED["sin"], rel=1e-12)
    proc, other = _run("cos", tmp_path, cache)
    assert proc.returncode == 0, proc.stderr
    assert other["library"] != first["library"]
    lib = Path(first["library"])
    damage(lib, Path(other["library"]))
    before = {p: p.read_bytes() for p in Path(other["library"]).parent.iterdir()}

    proc, again = _run("sin", tmp_path, cache)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
    assert again["value"] == pytest.approx(EXPECTED["sin"], rel=1e-12)
    assert again["cached"] is False, "the damaged entry must be rebuilt"
    assert "damaged" in proc.stderr and lib.name in proc.stderr
    proc, third = _run("sin", tmp_path, cache)
    assert proc.returncode == 0 and third["cached"] is True and "damaged" not in proc.stderr
    # The other unit's entry is untouched.
    assert {p: p.read_bytes() for p in Path(other["library"]).parent.iterdir()} == before


@pytest.mark.slow
def test_cache_record_names_hashes_compiler_and_flags(tmp_path):
    cache = tmp_path / "cache"
    proc, first = _run("sin", tmp_path, cache)
    assert proc.returncode == 0, proc.stderr
    lib = Path(first["library"])
    record = json.loads((lib.parent / "rled-build.json").read_text())
    import hashlib

    assert record["binary_sha256"] == hashlib.sha256(lib.read_bytes()).hexdigest()
    assert record["source_sha256"].startswith(lib.parent.name.rsplit("-", 1)[1])
    assert "-Werror" in record["flags"] and Path(record["compiler"]).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["a-file", "under-a-file", "read-only"])
def test_unusable_cache_dir_warns_naming_the_variable_and_works_in_a_private_cache(tmp_path, kind):
    if kind in ("a-file", "under-a-file"):
        bad = tmp_path / "cachefile"
        bad.write_text("not a directory")
        if kind == "under-a-file":
            bad = bad / "sub"
    else:
        if os.geteuid() == 0:
            pytest.skip("root ignores directory permissions")
        bad = tmp_path / "ro"
        bad.mkdir()
        bad.chmod(0o500)
    before = sorted(p.name for p in tmp_path.iterdir())
    script = SCRIPT.replace("cache_dir=cache", "cache_dir=None")
    env = {**os.environ, "RLED_CACHE_DIR": str(bad)}
    try:
        proc = subprocess.run(
            [sys.executable, "-c", script, "sin", str(tmp_path / "sin"), str(bad)],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
    finally:
        if kind == "read-only":
            bad.chmod(0o700)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    assert data["value"] == pytest.approx(EXPECTED["sin"], rel=1e-12)
    assert "RLED_CACHE_DIR" in proc.stderr and str(bad) in proc.stderr
    assert not data["library"].startswith(str(bad))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before + ["sin"])
    assert (tmp_path / "cachefile").read_text() == "not a directory" if kind != "read-only" else True


def test_a_compiler_that_prints_nothing_is_named(tmp_path, monkeypatch):
    import casadi as ca

    from rled.codegen import CompilationError, build, emit

    monkeypatch.setenv("CC", "/bin/false")
    x = ca.SX.sym("x")
    unit = emit([ca.Function("f", [x], [x * 2], ["x"], ["y"])], tmp_path / "u", prefix="u")
    with pytest.raises(CompilationError, match="no diagnostics.*false"):
        build(unit, cache_dir=tmp_path / "cache")


LOADER_SCRIPT = SCRIPT.replace(
    "from rled.codegen import build, emit, load", "from rled.codegen import build_and_load, emit"
).replace(
    'built = build(unit, cache_dir=cache)\nvalue = float(load(unit, built)["u_f"](0.5))',
    'built, functions = build_and_load(unit, cache_dir=cache)\nvalue = float(functions["u_f"](0.5))',
)


@pytest.mark.slow
def test_intact_but_unloadable_cached_library_is_removed_and_rebuilt_once(tmp_path):
    """A library whose record matches its bytes (so the hash check passes) but that the loader
    refuses, as one copied with its record from another machine would be: rebuilt, not trusted."""
    import hashlib

    assert "build_and_load" in LOADER_SCRIPT and "functions[" in LOADER_SCRIPT
    cache = tmp_path / "cache"

    def run() -> tuple[subprocess.CompletedProcess, dict | None]:
        proc = subprocess.run(
            [sys.executable, "-c", LOADER_SCRIPT, "sin", str(tmp_path / "sin"), str(cache)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        return proc, (json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else None)

    proc, first = run()
    assert proc.returncode == 0, proc.stderr
    lib = Path(first["library"])
    junk = np.random.default_rng(1).integers(0, 256, 20000, dtype=np.uint8).tobytes()
    lib.write_bytes(junk)
    record_path = lib.parent / "rled-build.json"
    record = json.loads(record_path.read_text())
    record["binary_sha256"] = hashlib.sha256(junk).hexdigest()  # a consistent record: verify passes
    record_path.write_text(json.dumps(record))

    proc, again = run()
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
    assert again["value"] == pytest.approx(EXPECTED["sin"], rel=1e-12)
    assert again["cached"] is False and "does not load" in proc.stderr and lib.name in proc.stderr
    assert lib.read_bytes() != junk
    proc, third = run()
    assert proc.returncode == 0 and third["cached"] is True and "does not load" not in proc.stderr


def test_parallel_build_links_every_source_under_the_serial_key(tmp_path, monkeypatch):
    """jobs > 1 compiles the sources in separate compiler processes and links them: the library
    computes what each source says (ctypes against numbers derived by hand), its key is the one
    of the one-command build (a cache hit), and a failing source is reported by name."""
    import ctypes

    from rled.codegen.compiler import CompilationError, build_jobs, build_shared

    sources = []
    for i, body in enumerate(("return 2.0 * x;", "return x * x + 1.0;", "return 0.25 - x;")):
        path = tmp_path / f"part{i}.c"
        path.write_text(f"double part{i}(double x);\ndouble part{i}(double x) {{ {body} }}\n")
        sources.append(path)
    parallel = build_shared(sources, name="parts", cache_dir=tmp_path / "cache", jobs=3)
    lib = ctypes.CDLL(str(parallel.library))
    for i, expect in enumerate((3.0, 3.25, -1.25)):
        fn = getattr(lib, f"part{i}")
        fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double]
        assert fn(1.5) == expect
    serial = build_shared(sources, name="parts", cache_dir=tmp_path / "cache", jobs=1)
    assert serial.cached and serial.key == parallel.key and not parallel.cached
    assert not list(parallel.library.parent.glob(".parts-objects-*")), "object directory left behind"

    (tmp_path / "part1.c").write_text("double part1(double x) { return y; }\n")
    with pytest.raises(CompilationError, match="part1.c"):
        build_shared(sources, name="parts", cache_dir=tmp_path / "cache", jobs=2)

    monkeypatch.setenv("RLED_BUILD_JOBS", "3")
    assert build_jobs() == 3
    for bad in ("0", "two"):
        monkeypatch.setenv("RLED_BUILD_JOBS", bad)
        with pytest.raises(ValueError, match=f"RLED_BUILD_JOBS='{bad}' must be a positive integer"):
            build_jobs()
