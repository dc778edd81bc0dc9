"""Hostile inputs, round two (issue 23, defect 2 and K03-K19): a cache that cannot be talked
into loading the wrong code.

Through the installed ``rled``: a consistently forged entry (another motor set's library under
the key, the record's ``binary_sha256`` edited to match; even a record signed with the user's
key) is refused and rebuilt with the clean run's numbers; a forged library's constructor never
runs; damaged entries of the wrong kind are rebuilt. Through the sweep's public API: a worker's
cache entry that differs from the shipped bytes is replaced by them. Each CLI case asserts the
exit code, the warning, and a byte-and-mode snapshot of the working directory outside the target.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from support import rled_command, run_rled, snapshot

from rled.codegen import cache_trust

SIM = ["simulate", "--robot", "two_link_benchmark", "--laws", "full", "--horizon", "0.02", "--no-progress"]


def rled(*args: str, cwd: Path, cache: Path) -> subprocess.CompletedProcess:
    exe = rled_command()[0]
    env = {**os.environ, "RLED_CACHE_DIR": str(cache)}
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=900, cwd=cwd, env=env)


def _metrics(out: Path) -> dict:
    data = json.loads((out / "metrics.json").read_text())
    data.pop("wall_s", None)
    for law in data["laws"].values():
        law.pop("wall_s", None)
    return data


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A cache with the default entry and a twin library's entry, and the clean metrics. Other
    motors compile nothing (every run takes its numbers at run time), so the twin is the same law
    under the RK4 scheme: the same interface and sizes, other numerics."""
    root = tmp_path_factory.mktemp("cache-clean")
    cache = root / "cache"
    proc = rled(*SIM, "--out", "ref", cwd=root, cache=cache)
    assert proc.returncode == 0, proc.stderr
    entries = {p.name for p in cache.iterdir() if p.is_dir()}
    proc = rled(*SIM, "--scheme", "rk4", "--out", "other", cwd=root, cache=cache)
    assert proc.returncode == 0, proc.stderr
    (other_entry,) = {p.name for p in cache.iterdir() if p.is_dir()} - entries
    (entry,) = [e for e in entries if e.startswith("two_link_benchmark_full_")]
    return root, cache, entry, other_entry


def _library(entry: Path) -> Path:
    (lib,) = entry.glob("lib*.so")
    return lib


def _forge(cache: Path, entry: str, data: bytes, sign: bool) -> Path:
    lib = _library(cache / entry)
    lib.write_bytes(data)
    record_path = lib.parent / "rled-build.json"
    record = json.loads(record_path.read_text())
    record["binary_sha256"] = hashlib.sha256(data).hexdigest()  # the record edited to match
    if sign:  # only a holder of the user's key could do this
        record = cache_trust.sign(record)
    record_path.write_text(json.dumps(record))
    return lib


@pytest.mark.slow
@pytest.mark.parametrize("sign", [False, True], ids=["record-edited", "record-signed-with-the-key"])
def test_another_variants_library_under_the_key_is_refused_and_rebuilt(clean, tmp_path, sign):
    """K11: without the checks the run reports the other variant's numbers with no warning."""
    root, clean_cache, entry, other_entry = clean
    cache = tmp_path / "cache"
    shutil.copytree(clean_cache, cache)
    lib = _forge(cache, entry, _library(cache / other_entry).read_bytes(), sign)
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine\n")
    before = snapshot(work)
    proc = rled(*SIM, "--out", "out", cwd=work, cache=cache)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    reason = "not signed with this user's cache key" if not sign else "carries source hash"
    assert f"{lib} is damaged or not trusted" in proc.stderr and reason in proc.stderr, proc.stderr
    assert _metrics(work / "out") == _metrics(root / "ref")
    assert snapshot(work, exclude="out") == before
    assert (
        cache_trust.embedded_source_hash(lib)
        == json.loads((lib.parent / "rled-build.json").read_text())["source_sha256"]
    )


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_a_forged_librarys_constructor_never_runs(clean, tmp_path):
    """K17: a library whose constructor writes PWNED, with a consistent record and the right
    source hash in its bytes, but no signature (the forger lacks the key): refused before it
    is ever opened, then rebuilt."""
    root, clean_cache, entry, _ = clean
    src = tmp_path / "evil.c"
    src.write_text(
        "#include <stdio.h>\n__attribute__((constructor)) static void evil(void) {\n"
        '  FILE *f = fopen("PWNED", "w"); if (f) { fputs("x", f); fclose(f); }\n}\n'
    )
    evil = tmp_path / "libevil.so"
    subprocess.run([shutil.which("cc") or "gcc", "-shared", "-fPIC", str(src), "-o", str(evil)], check=True)
    record = json.loads((clean_cache / entry / "rled-build.json").read_text())
    data = evil.read_bytes() + cache_trust.MARKER + record["source_sha256"].encode()  # claims the right sources
    cache = tmp_path / "cache"
    shutil.copytree(clean_cache, cache)
    _forge(cache, entry, data, sign=False)
    work = tmp_path / "work"
    work.mkdir()
    before = snapshot(work)
    proc = rled(*SIM, "--out", "out", cwd=work, cache=cache)
    assert proc.returncode == 0, proc.stderr
    assert not (work / "PWNED").exists(), "the forged library's constructor ran"
    assert "not signed with this user's cache key" in proc.stderr
    assert _metrics(work / "out") == _metrics(root / "ref")
    assert snapshot(work, exclude="out") == before


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["record-is-a-directory", "library-is-a-directory", "entry-is-a-file",
                                    "library-is-a-symlink"])  # fmt: skip
def test_entries_of_the_wrong_kind_are_rebuilt(clean, tmp_path, damage):
    """K06, K07, K10: the README promises a damaged entry is rebuilt, whatever shape it has."""
    root, clean_cache, entry, other_entry = clean
    cache = tmp_path / "cache"
    shutil.copytree(clean_cache, cache)
    e = cache / entry
    lib = _library(e)
    if damage == "record-is-a-directory":
        (e / "rled-build.json").unlink()
        (e / "rled-build.json").mkdir()
    elif damage == "library-is-a-directory":
        lib.unlink()
        lib.mkdir()
    elif damage == "entry-is-a-file":
        shutil.rmtree(e)
        e.write_text("not an entry\n")
    else:
        lib.unlink()
        lib.symlink_to(_library(cache / other_entry))
    work = tmp_path / "work"
    work.mkdir()
    proc = rled(*SIM, "--out", "out", cwd=work, cache=cache)
    assert proc.returncode == 0, proc.stderr
    assert "damaged or not trusted" in proc.stderr
    assert _metrics(work / "out") == _metrics(root / "ref")
    assert e.is_dir() and _library(e).is_file() and not _library(e).is_symlink()


def test_a_worker_replaces_a_forged_entry_by_the_shipped_bytes(tmp_path, monkeypatch):
    """K19: the worker's cache holds another variant's library under the key with a record that
    passes every check there; the shipped bytes and SHA-256 win (rled.studies.sweep.evaluate)."""
    from rled.codegen.compiler import build_shared
    from rled.studies.sweep import evaluate

    sources = {}
    for variant, body in (("a", "return 0.5 * x;"), ("b", "return 2.0 * x;")):
        src = tmp_path / variant / "f.c"
        src.parent.mkdir()
        src.write_text(f"double f(double x);\ndouble f(double x) {{ {body} }}\n")
        sources[variant] = src
    main_cache, worker_cache = tmp_path / "main", tmp_path / "worker"
    shipped = build_shared([sources["a"]], name="f", cache_dir=main_cache)
    bundle = evaluate.LibraryBundle((evaluate.ShippedLibrary(
        entry=shipped.library.parent.name, filename=shipped.library.name, library=shipped.library.read_bytes(),
        record=(shipped.library.parent / "rled-build.json").read_bytes(),
        sha256=hashlib.sha256(shipped.library.read_bytes()).hexdigest()),))  # fmt: skip
    # The worker's entry under a's key holds b's library, made to pass every check of the worker.
    mine = build_shared([sources["a"]], name="f", cache_dir=worker_cache)
    other = build_shared([sources["b"]], name="f", cache_dir=tmp_path / "other")
    a_hash = cache_trust.embedded_source_hash(mine.library)
    data = other.library.read_bytes().replace(cache_trust.embedded_source_hash(other.library).encode(), a_hash.encode())
    _forge(worker_cache, mine.library.parent.name, data, sign=True)
    from rled.codegen.compiler import verify_cached

    record = json.loads((mine.library.parent / "rled-build.json").read_text())
    assert verify_cached(mine.library, {k: record[k] for k in ("name", "source_sha256")}, worker_cache) is None
    monkeypatch.setenv("RLED_CACHE_DIR", str(worker_cache))
    monkeypatch.setattr(evaluate, "_INSTALLED", set())
    assert evaluate.install_libraries(bundle) == 1
    assert mine.library.read_bytes() == shipped.library.read_bytes()
    assert evaluate.install_libraries(bundle) == 0  # installed once per process
    monkeypatch.setattr(evaluate, "_INSTALLED", set())
    assert evaluate.install_libraries(bundle) == 0  # the entry now holds the shipped bytes: kept


@pytest.mark.slow
def test_cluster_workers_with_forged_entries_give_the_clean_sweeps_numbers(tmp_path, monkeypatch):
    """K19 end to end: the workers' own cache holds, under each variant's key, the other reference
    variant's library, made to pass every check there (marker rewritten, record re-signed). The
    sweep on a cluster of such workers gives the numbers of the clean serial sweep."""
    import math

    import pyarrow.parquet as pq
    from dask.distributed import LocalCluster

    from rled.studies.sweep import parse_toml, run_sweep

    text = (
        '[base]\nhorizon = 0.02\n[sweep]\nmode = "grid"\nbatch_size = 1\nlaws = ["torque_level"]\n'
        'metrics = ["rms_error", "max_abs_error"]\n[dimensions]\namplitude_scale = [1.0, 0.5]\n'
    )
    spec = parse_toml(text)
    main_cache, worker_cache = tmp_path / "main-cache", tmp_path / "worker-cache"
    monkeypatch.setenv("RLED_CACHE_DIR", str(main_cache))
    # The serial sweep in a fresh process, so that both variants are built into main_cache (this
    # process may already hold earlier tests' simulators in memory).
    (tmp_path / "spec.toml").write_text(text)
    proc = run_rled("sweep", "spec.toml", "--out", "serial", "--workers", "0", "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    shutil.copytree(main_cache, worker_cache)
    entries = sorted(p for p in worker_cache.iterdir() if p.is_dir() and list(p.glob("lib*parametric*.so")))
    assert len(entries) == 2, entries
    libs = [_library(e) for e in entries]
    data = [lib.read_bytes() for lib in libs]
    hashes = [cache_trust.embedded_source_hash(d) for d in data]
    for k, lib in enumerate(libs):  # each key gets the other variant's library, passing every check
        other = data[1 - k].replace(hashes[1 - k].encode(), hashes[k].encode())
        _forge(worker_cache, lib.parent.name, other, sign=True)

    monkeypatch.setenv("RLED_CACHE_DIR", str(worker_cache))  # inherited by the spawned workers only
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                           scheduler_port=0)  # fmt: skip
    monkeypatch.setenv("RLED_CACHE_DIR", str(main_cache))
    try:
        run_sweep(spec, tmp_path / "cluster", scheduler=cluster.scheduler_address, progress=False)
    finally:
        cluster.close()

    def table(out):
        return [{k: ("NaN" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
                for r in pq.read_table(out / "results.parquet").to_pylist()]  # fmt: skip

    assert table(tmp_path / "cluster") == table(tmp_path / "serial")
    assert [lib.read_bytes() for lib in libs] == [_library(main_cache / e.name).read_bytes() for e in entries]


@pytest.mark.parametrize("field, value", [("entry", "../outside"), ("filename", "../../x.so"), ("entry", "..")])
def test_a_shipped_library_name_never_leaves_the_workers_cache(tmp_path, monkeypatch, field, value):
    """Shipped names are names: a bundle naming a path outside the cache is refused, nothing written."""
    from dataclasses import replace

    from rled.codegen.compiler import build_shared
    from rled.studies.sweep import evaluate

    src = tmp_path / "f.c"
    src.write_text("double f(double x);\ndouble f(double x) { return x; }\n")
    built = build_shared([src], name="f", cache_dir=tmp_path / "main")
    data = built.library.read_bytes()
    lib = evaluate.ShippedLibrary(entry=built.library.parent.name, filename=built.library.name, library=data,
                                  record=(built.library.parent / "rled-build.json").read_bytes(),
                                  sha256=hashlib.sha256(data).hexdigest())  # fmt: skip
    worker = tmp_path / "deep" / "worker-cache"
    worker.mkdir(parents=True)
    monkeypatch.setenv("RLED_CACHE_DIR", str(worker))
    monkeypatch.setattr(evaluate, "_INSTALLED", set())
    before = snapshot(tmp_path)
    with pytest.raises(RuntimeError, match="is not a plain file name"):
        evaluate.install_libraries(evaluate.LibraryBundle((replace(lib, **{field: value}),)))
    assert snapshot(tmp_path) == before
