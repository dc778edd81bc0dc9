"""Find the system C compiler and build shared libraries, cached by content hash."""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

log = logging.getLogger(__name__)

STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
"""Warnings every emitted unit must compile cleanly under."""

FLOAT_FLAGS: tuple[str, ...] = ("-Wdouble-promotion",)
"""Extra warning for float builds: no float constant may silently promote to double."""

OPTIMISATION_FLAGS: tuple[str, ...] = ("-O2", "-fPIC")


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
        f"{candidate!r} not found on PATH; install it (e.g. `apt-get install binutils`) "
        f"or set {env_var} to its path"
    )


def cache_root() -> Path:
    """Directory holding compiled libraries: ``$RLED_CACHE_DIR`` or ``~/.cache/rled``."""
    root = os.environ.get("RLED_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rled"
    )
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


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
) -> BuildResult:
    """Compile C ``sources`` into a shared library named after ``name``, reusing a cached build.

    The cache key hashes the compiler path, the flags and the bytes of every source and of every
    header in ``include_dirs``, so an unchanged function is never recompiled.
    """
    compiler = find_compiler()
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
    key = digest.hexdigest()[:20]
    out_dir = (cache_dir or cache_root()) / f"{name}-{key}"
    library = out_dir / f"lib{name}.so"
    if library.is_file():
        log.debug("build cache hit for %s (%s)", name, key)
        return BuildResult(library=library, cached=True, key=key)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".lib{name}.{os.getpid()}.so"
    cmd = [
        compiler,
        *all_flags,
        "-shared",
        *[f"-I{inc}" for inc in include_dirs],
        *[str(p) for p in source_paths],
        "-o",
        str(tmp),
        *[f"-l{lib}" for lib in libraries],
    ]
    _run_compiler(cmd, ", ".join(p.name for p in source_paths))
    os.replace(tmp, library)  # atomic, so a concurrent build never sees half a library
    return BuildResult(library=library, cached=False, key=key)


def _run_compiler(cmd: list[str], what: str) -> None:
    """Run one compiler command; raise CompilationError with its diagnostics on failure."""
    log.info("compiling %s: %s", what, " ".join(cmd))
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompilationError(
            f"{Path(cmd[0]).name} failed on {what} (exit {proc.returncode}):\n"
            f"{proc.stderr.strip()}"
        )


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
