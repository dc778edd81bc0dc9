"""Find the system C compiler and build shared libraries, cached by content hash."""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import logging
import os
import re
import shutil
import stat
import subprocess
import tempfile
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from . import cache_trust, leftovers

T = TypeVar("T")

log = logging.getLogger(__name__)

STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
"""Warnings every emitted unit must compile cleanly under."""

FLOAT_FLAGS: tuple[str, ...] = ("-Wdouble-promotion",)
"""Extra warning for float builds: no float constant may silently promote to double."""

OPTIMISATION_FLAGS: tuple[str, ...] = ("-O2", "-fPIC")

JOBS_ENV = "RLED_BUILD_JOBS"
"""Overrides the number of compiler processes of a multi-source build (default: the CPU count)."""


def build_jobs() -> int:
    """Compiler processes a multi-source build may run at once: ``$RLED_BUILD_JOBS`` or the CPU count."""
    raw = os.environ.get(JOBS_ENV, "").strip()
    if raw:
        try:
            jobs = int(raw)
        except ValueError:
            jobs = 0
        if jobs < 1:
            raise ValueError(f"{JOBS_ENV}={raw!r} must be a positive integer (compiler processes at once)")
        return jobs
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class CompilerNotFoundError(RuntimeError):
    """No C compiler could be found on PATH."""


class CompilationError(RuntimeError):
    """The C compiler rejected a source file."""


def find_compiler() -> str:
    """Return the C compiler to use: ``$CC`` if set, else the first of cc, gcc, clang on PATH."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for candidate in candidates:
        path = shutil.which(candidate)
        if path:
            return path
    hint = (
        f"; CC is set to {os.environ['CC']!r}, which is not an executable: fix or unset CC"
        if os.environ.get("CC")
        else ""
    )
    raise CompilerNotFoundError(
        f"no C compiler found (looked for {', '.join(candidates)} on PATH){hint}; "
        "install one (e.g. `apt-get install gcc`) or set CC to its path"
    )


def find_tool(name: str, env_var: str) -> str:
    """Return the binutils-style tool ``$<env_var>`` if set, else ``name`` found on PATH."""
    candidate = os.environ.get(env_var) or name
    path = shutil.which(candidate)
    if path:
        return path
    raise CompilerNotFoundError(
        f"{candidate!r} not found on PATH; install it (e.g. `apt-get install binutils`) or set {env_var} to its path"
    )


CACHE_ENV = "RLED_CACHE_DIR"
RECORD_NAME = "rled-build.json"
"""Beside each cached library: the hashes of its source and binary, the compiler and flags."""

_fallback_roots: dict[str, Path] = {}


def configured_cache_root() -> Path:
    """The cache directory the environment asks for: ``$RLED_CACHE_DIR`` or ``~/.cache/rled``."""
    root = os.environ.get(CACHE_ENV) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rled"
    )
    return Path(root)


def cache_root() -> Path:
    """Directory holding compiled libraries: ``$RLED_CACHE_DIR`` or ``~/.cache/rled``.

    A directory that cannot be created or written (a file in its place, read-only) is reported
    once per process with a warning naming ``RLED_CACHE_DIR``, and a private temporary cache is
    used instead, so the work goes on (only the reuse across runs is lost).
    """
    path = configured_cache_root()
    problem = _unusable(path)
    if problem is None:
        return path
    key = str(path)
    if key not in _fallback_roots:
        fallback = Path(tempfile.mkdtemp(prefix="rled-cache-"))
        log.warning(
            "the compiled-code cache %s is unusable (%s); set %s to a writable directory. "
            "Using the private temporary cache %s for this run.",
            path,
            problem,
            CACHE_ENV,
            fallback,
        )
        _fallback_roots[key] = fallback
    return _fallback_roots[key]


def _unusable(path: Path) -> str | None:
    """Why ``path`` cannot serve as a cache directory, or None if it can."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".rled-probe-"):
            pass
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


@dataclass(frozen=True)
class BuildResult:
    """A compiled shared library and whether it came from the cache."""

    library: Path
    cached: bool
    key: str


def build_shared(
    sources: Sequence[Path | str],
    *,
    name: str,
    flags: Sequence[str] = STRICT_FLAGS,
    include_dirs: Sequence[Path | str] = (),
    libraries: Sequence[str] = ("m",),
    cache_dir: Path | None = None,
    fresh: bool = False,
    jobs: int = 1,
    compiler: str | None = None,
) -> BuildResult:
    """Compile C ``sources`` into a shared library named after ``name``, reusing a cached build.

    ``compiler`` (a path) replaces :func:`find_compiler` in the key: a library built elsewhere
    with that compiler and shipped into this cache (``studies.sweep``) is then found without a
    compiler here.

    ``fresh=True`` discards any cached entry under the key and compiles again (for a cached
    library whose hash matches its record but that the loader still refuses). ``jobs > 1``
    compiles the sources to objects in up to that many compiler processes at once, largest
    first, then links them (a simulator split into one translation unit per function); the
    library and its cache key are those of the one-command build.

    The cache key hashes the compiler path, the flags and the bytes of every source and of every
    header in ``include_dirs``, so an unchanged function is never recompiled. A cached library is
    reused only after :func:`verify_cached` matches it with its record; a damaged entry (truncated,
    altered, another library under the key, record missing) is logged, removed and rebuilt once.
    """
    compiler = compiler or find_compiler()
    source_paths = [Path(s) for s in sources]
    for path in source_paths:
        if not path.is_file():
            raise FileNotFoundError(f"C source {path} does not exist; emit it before building")
    all_flags = [*flags, *OPTIMISATION_FLAGS]
    digest = hashlib.sha256()
    digest.update(compiler.encode())
    digest.update("\0".join(all_flags + list(libraries)).encode())
    for path in source_paths:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    for inc in include_dirs:
        for header in sorted(Path(inc).glob("*.h")):
            digest.update(header.name.encode())
            digest.update(header.read_bytes())
    source_hash = digest.hexdigest()
    key = source_hash[:20]
    root = cache_dir or cache_root()
    out_dir = root / f"{name}-{key}"
    library = out_dir / f"lib{name}.so"
    record = {
        "name": name,
        "source_sha256": source_hash,
        "compiler": compiler,
        "flags": all_flags,
        "libraries": list(libraries),
    }
    if out_dir.is_dir() and not out_dir.is_symlink():
        _remove_leftovers(out_dir, name)
    if fresh:
        _remove_entry(library)
    elif os.path.lexists(out_dir):
        damage = verify_cached(library, record, root)
        if damage is None:
            log.debug("build cache hit for %s (%s)", name, key)
            return BuildResult(library=library, cached=True, key=key)
        log.warning("cached build %s is damaged or not trusted (%s); removing it and rebuilding", library, damage)
        _remove_entry(library)
    out_dir.mkdir(parents=True, exist_ok=True)
    marker = out_dir / cache_trust.MARKER_SOURCE  # the source hash inside the library (codegen.cache_trust)
    write_atomic(marker, cache_trust.marker_source(source_hash))
    source_paths = [*source_paths, marker]
    tmp = out_dir / f".lib{name}.{os.getpid()}.so"
    includes = [f"-I{inc}" for inc in include_dirs]
    if jobs > 1 and len(source_paths) > 1:
        with tempfile.TemporaryDirectory(prefix=f".{name}-objects-{os.getpid()}-", dir=out_dir) as obj_dir:
            objects = _compile_parallel(compiler, all_flags, includes, source_paths, Path(obj_dir), jobs)
            cmd = [
                compiler,
                *all_flags,
                "-shared",
                *map(str, objects),
                "-o",
                str(tmp),
                *[f"-l{lib}" for lib in libraries],
            ]
            _run_compiler(cmd, f"link of {name}")
    else:
        cmd = [
            compiler,
            *all_flags,
            "-shared",
            *includes,
            *[str(p) for p in source_paths],
            "-o",
            str(tmp),
            *[f"-l{lib}" for lib in libraries],
        ]
        _run_compiler(cmd, ", ".join(p.name for p in source_paths))
    record["binary_sha256"] = file_sha256(tmp)
    record = cache_trust.sign(record, root)
    # The record goes in first: a reader that finds the library finds its record too.
    write_atomic(out_dir / RECORD_NAME, json.dumps(record, indent=2) + "\n")
    os.replace(tmp, library)  # atomic, so a concurrent build never sees half a library
    return BuildResult(library=library, cached=False, key=key)


def _compile_parallel(
    compiler: str, flags: Sequence[str], includes: Sequence[str], sources: Sequence[Path], obj_dir: Path, jobs: int
) -> list[Path]:
    """Compile each source to an object in ``obj_dir``, ``jobs`` at once, largest source first."""
    objects = [obj_dir / f"{i}_{p.stem}.o" for i, p in enumerate(sources)]
    order = sorted(range(len(sources)), key=lambda i: -sources[i].stat().st_size)

    def one(i: int) -> None:
        _run_compiler([compiler, *flags, *includes, "-c", str(sources[i]), "-o", str(objects[i])], sources[i].name)

    with ThreadPoolExecutor(max_workers=min(jobs, len(sources))) as pool:
        for _ in pool.map(one, order):  # re-raises the first CompilationError
            pass
    return objects


def verify_cached(library: Path, expected: dict, cache_dir: Path | None = None) -> str | None:
    """What is wrong with the cached ``library`` against its record and ``expected``, or None.

    ``expected`` holds the source hash, compiler, flags and libraries of the build asked for;
    the record beside the library must match them and be signed with this user's key
    (:mod:`codegen.cache_trust`), the library's bytes must hash to the recorded
    ``binary_sha256`` (truncation, flipped bytes, a foreign library), and the library must carry
    the expected source hash inside itself. Nothing is loaded: a library is opened only after
    this returns None. ``cache_dir``: the cache the entry belongs to (the key must lie outside).
    """
    record_path = library.parent / RECORD_NAME
    for path, what in ((library.parent, "entry"), (library, "library"), (record_path, RECORD_NAME)):
        try:
            mode = os.lstat(path).st_mode
        except FileNotFoundError:
            return f"the {what} is missing" if what != RECORD_NAME else f"no {RECORD_NAME} beside it"
        except OSError as exc:
            return f"the {what} cannot be read ({exc.strerror})"
        wanted = stat.S_ISDIR if what == "entry" else stat.S_ISREG
        if not wanted(mode):
            return f"the {what} {path.name} is not a {'directory' if what == 'entry' else 'regular file'}"
    try:
        record = json.loads(record_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"unreadable {RECORD_NAME}: {exc}"
    if not isinstance(record, dict):
        return f"{RECORD_NAME} is not an object"
    for field, value in expected.items():
        if record.get(field) != value:
            return f"recorded {field} {record.get(field)!r} differs from {value!r}"
    if not cache_trust.signed(record, cache_dir or library.parent.parent):
        return (
            f"{RECORD_NAME} is not signed with this user's cache key ({cache_trust.key_path()}): written or "
            "edited by someone else"
        )
    actual = file_sha256(library)
    if record.get("binary_sha256") != actual:
        return f"binary sha256 {actual[:16]}... differs from the recorded {str(record.get('binary_sha256'))[:16]}..."
    embedded = cache_trust.embedded_source_hash(library)
    if embedded != record.get("source_sha256"):
        return (
            f"the library carries source hash {str(embedded)[:16]}..., not the recorded "
            f"{str(record.get('source_sha256'))[:16]}...: it was built from other sources"
        )
    return None


def load_verified(
    built: BuildResult, open_library: Callable[[Path], T], rebuild: Callable[[], BuildResult]
) -> tuple[BuildResult, T]:
    """``open_library(built.library)``; a cached library that fails to open is discarded and rebuilt once.

    The checks of :func:`verify_cached` catch damage and foreign entries, not a library that is
    intact but unusable here (e.g. built on another machine); the loader is the last judge.
    ``rebuild`` compiles afresh (``build_shared(..., fresh=True)``); the fresh library is opened
    through a new name (the loader would otherwise hand back the refused library it already
    mapped under the old one), and a fresh library that still fails raises the loader's error.
    """
    try:
        return built, open_library(built.library)
    except (OSError, ValueError, RuntimeError) as exc:
        if not built.cached:
            raise
        log.warning("cached build %s does not load (%s); removing it and rebuilding", built.library, exc)
    built = rebuild()
    alias = built.library.with_name(f".{built.library.stem}.reload-{os.getpid()}-{next(_RELOADS)}.so")
    try:
        os.link(built.library, alias)
    except OSError:
        shutil.copyfile(built.library, alias)
    try:
        return built, open_library(alias)
    finally:
        alias.unlink(missing_ok=True)  # the mapping stays; the name is not needed after the open


_RELOADS = itertools.count()


def _remove_leftovers(out_dir: Path, name: str) -> None:
    """Build folders and half-written files of compiles that died in ``out_dir`` (by the pid in
    their names, :mod:`codegen.leftovers`)."""
    leftovers.remove_dead_temporaries(out_dir, rf"\.{re.escape(name)}-objects-(\d+)-\w+")
    leftovers.remove_dead_temporaries(out_dir, rf"\.lib{re.escape(name)}(?:\.reload-)?\.?(\d+)(?:-\d+)?\.so")
    leftovers.remove_dead_temporaries(out_dir, r"\.[\w.-]+\.(\d+)\.tmp")


def _remove_entry(library: Path) -> None:
    """Remove a cache entry's library and record, whatever kind of file each has become."""
    entry = library.parent
    if os.path.lexists(entry) and not (entry.is_dir() and not entry.is_symlink()):
        entry.unlink()
        return
    for path in (library, entry / RECORD_NAME):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, read in blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_atomic(path: Path, data: str | bytes | Callable[[Path], object]) -> None:
    """Write ``path`` through a sibling temporary file and an atomic rename, so a concurrent
    reader (of the cache, of a sweep's files) sees the old file or the new one, never half of it.

    ``data``: text (UTF-8), bytes, or ``write(tmp_path)`` that writes the file itself (e.g.
    ``pyarrow.parquet.write_table``). The temporary file is removed if writing fails.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        elif isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            data(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _run_compiler(cmd: list[str], what: str) -> None:
    """Run one compiler command; raise CompilationError with its diagnostics on failure."""
    log.info("compiling %s: %s", what, " ".join(cmd))
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        diagnostics = (
            proc.stderr.strip()
            or proc.stdout.strip()
            or f"(no diagnostics printed; check that {cmd[0]} is a working C compiler, or set CC to one)"
        )
        raise CompilationError(f"{Path(cmd[0]).name} failed on {what} (exit {proc.returncode}):\n{diagnostics}")


def compile_object(
    source: Path | str,
    output: Path | str,
    *,
    flags: Sequence[str] = STRICT_FLAGS,
    include_dirs: Sequence[Path | str] = (),
) -> Path:
    """Compile one C ``source`` to the object file ``output`` (``-c``, not cached)."""
    src, out = Path(source), Path(output)
    if not src.is_file():
        raise FileNotFoundError(f"C source {src} does not exist; emit it before compiling")
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [find_compiler(), *flags, *[f"-I{inc}" for inc in include_dirs]]
    cmd += ["-c", str(src), "-o", str(out)]
    _run_compiler(cmd, src.name)
    return out


def build_executable(
    sources: Sequence[Path | str],
    output: Path | str,
    *,
    flags: Sequence[str] = STRICT_FLAGS,
    include_dirs: Sequence[Path | str] = (),
    libraries: Sequence[str] = ("m",),
) -> Path:
    """Compile and link C ``sources`` into the executable ``output`` (not cached)."""
    paths = [Path(s) for s in sources]
    for path in paths:
        if not path.is_file():
            raise FileNotFoundError(f"C source {path} does not exist; emit it before building")
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        find_compiler(),
        *flags,
        *[f"-I{inc}" for inc in include_dirs],
        *[str(p) for p in paths],
        "-o",
        str(out),
        *[f"-l{lib}" for lib in libraries],
    ]
    _run_compiler(cmd, ", ".join(p.name for p in paths))
    return out
