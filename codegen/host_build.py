"""Compile emitted units with the system C compiler, load them back, and audit their objects.

* :func:`build` compiles a unit (or plain sources) into a shared library with strict warnings,
  reusing a content-hashed cached build when nothing changed.
* :func:`load` reloads the unit's functions from the library with ``casadi.external``.
  ``casadi.external`` always passes ``double`` buffers, so a ``float`` unit is built together with
  a small host-only shim giving each function a double interface around the float code.
* :func:`check_no_heap` compiles sources to objects and reads their undefined symbols with
  ``nm -u``: none may be an allocator (malloc, calloc, realloc, free, ...).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict, Union, Unpack

import casadi as ca

from .compiler import (
    FLOAT_FLAGS,
    OPTIMISATION_FLAGS,
    STRICT_FLAGS,
    BuildResult,
    build_shared,
    cache_root,
    compile_object,
    find_tool,
    load_verified,
)
from .emitter import HEAP_FUNCTIONS, EmittedUnit, check_real, write_if_changed

if TYPE_CHECKING:
    from .capi import CapiUnit

log = logging.getLogger(__name__)

FLOAT_STRICT_FLAGS: tuple[str, ...] = (*FLOAT_FLAGS, "-Wfloat-conversion")
"""Added to float builds: no silent float->double promotion and no double->float narrowing."""

HOST_INTERFACE_SUFFIX = "_rled_host_interface"
"""Marker symbol exported by the double-interface shim of a float unit."""

Buildable = Union[EmittedUnit, "CapiUnit", Sequence[Path | str]]


class HeapAllocationError(ValueError):
    """An object file references a dynamic-memory allocator."""


def strict_flags(real: str, flags: Sequence[str] | None = None) -> tuple[str, ...]:
    """``flags`` (default :data:`STRICT_FLAGS`) plus the float warnings when ``real='float'``."""
    base = tuple(STRICT_FLAGS if flags is None else flags)
    if check_real(real) == "float":
        base += tuple(f for f in FLOAT_STRICT_FLAGS if f not in base)
    return base


class BuildOptions(TypedDict, total=False):
    """The keyword options of :func:`build` (``build_and_load``'s ``**build_options``)."""

    name: str | None
    flags: Sequence[str] | None
    real: str | None
    include_dirs: Sequence[Path | str]
    cache_dir: Path | None
    host_interface: bool
    fresh: bool
    jobs: int
    compiler: str | None


def build(
    target: Buildable,
    *,
    name: str | None = None,
    flags: Sequence[str] | None = None,
    real: str | None = None,
    include_dirs: Sequence[Path | str] = (),
    cache_dir: Path | None = None,
    host_interface: bool = True,
    fresh: bool = False,
    jobs: int = 1,
    compiler: str | None = None,
) -> BuildResult:
    """Compile ``target`` into a shared library (cached by content hash) and return the build.

    ``target`` is an :class:`EmittedUnit`, a C-API unit from :mod:`codegen.capi`, or a list of C
    sources (then ``real`` says which warnings apply, default double). Flags default to
    :data:`STRICT_FLAGS`; float builds add :data:`FLOAT_STRICT_FLAGS`. A float
    :class:`EmittedUnit` is built with its double-interface shim unless
    ``host_interface=False`` (then the library has the raw float ABI, unusable by
    ``casadi.external``). ``fresh=True`` discards a cached build and compiles again; ``jobs > 1`` compiles the sources
    in that many compiler processes at once; for ``compiler`` see :func:`codegen.compiler.build_shared`.
    """
    sources, dirs, unit_real, default_name = _resolve(target, cache_dir, host_interface)
    if real is not None and unit_real is not None and check_real(real) != unit_real:
        raise ValueError(
            f"real={real!r} contradicts the unit, which was emitted with real={unit_real!r}; "
            "drop the real argument or re-emit the unit"
        )
    real = unit_real or check_real(real or "double")
    lib_name = name or default_name
    if lib_name is None:
        raise ValueError("name is required when building plain sources; pass name='mylib'")
    return build_shared(
        sources,
        name=lib_name,
        flags=strict_flags(real, flags),
        include_dirs=[*dirs, *include_dirs],
        cache_dir=cache_dir,
        fresh=fresh,
        jobs=jobs,
        compiler=compiler,
    )


def build_and_load(
    unit: EmittedUnit, **build_options: Unpack[BuildOptions]
) -> tuple[BuildResult, dict[str, ca.Function]]:
    """:func:`build` then :func:`load`; a cached library that does not load is rebuilt once."""
    built = build(unit, **build_options)
    fresh_options: BuildOptions = {**build_options, "fresh": True}
    return load_verified(built, lambda library: load(unit, library), lambda: build(unit, **fresh_options))


def _resolve(
    target: Buildable, cache_dir: Path | None, host_interface: bool
) -> tuple[list[Path], list[Path], str | None, str | None]:
    """Sources, include dirs, real type and default library name of a build target."""
    from .capi import CapiUnit  # local import: capi builds on this module

    if isinstance(target, EmittedUnit):
        if target.real == "float" and host_interface:
            return [write_host_shim(target, cache_dir)], [target.out_dir], "float", target.name
        return [target.source], [target.out_dir], target.real, target.name
    if isinstance(target, CapiUnit):
        return list(target.sources), [target.out_dir], target.real, target.prefix
    if isinstance(target, (str, Path)):
        target = [target]
    if not isinstance(target, Sequence) or not target:
        raise TypeError(
            f"cannot build {type(target).__name__}: pass an EmittedUnit, a CapiUnit or a "
            "non-empty list of C source paths"
        )
    paths = [Path(p) for p in target]
    return paths, [], None, None


def load(unit: EmittedUnit, library: BuildResult | Path | str) -> dict[str, ca.Function]:
    """Load every function of ``unit`` from the compiled ``library`` via ``casadi.external``."""
    if not isinstance(unit, EmittedUnit):
        raise TypeError(f"unit must be an EmittedUnit, got {type(unit).__name__}")
    path = Path(library.library if isinstance(library, BuildResult) else library)
    if not path.is_file():
        raise FileNotFoundError(f"library {path} does not exist; build(unit) it first")
    try:
        handle = ctypes.CDLL(str(path.resolve()))
    except OSError as exc:
        raise ValueError(
            f"cannot load library {path}: {exc}; delete it (or its cache entry) and build(unit) again"
        ) from exc
    if unit.real == "float":
        if not hasattr(handle, unit.name + HOST_INTERFACE_SUFFIX):
            raise ValueError(
                f"{path.name} holds float unit {unit.name!r} without its double interface, "
                "which casadi.external would misread; build it with host_interface=True"
            )
    else:
        _check_abi(handle, unit, path)
    return {name: ca.external(name, str(path)) for name in unit.names}


def _check_abi(handle: ctypes.CDLL, unit: EmittedUnit, path: Path) -> None:
    """Refuse a library whose casadi_real/casadi_int sizes differ from casadi.external's."""
    for what, expected in (("real", 8), ("int", ctypes.sizeof(ctypes.c_longlong))):
        symbol = f"{unit.name}_casadi_{what}_size"
        if not hasattr(handle, symbol):
            raise ValueError(f"{path.name} does not contain unit {unit.name!r} ({symbol} missing)")
        size = getattr(handle, symbol)()
        if size != expected:
            raise ValueError(
                f"{path.name} was compiled with sizeof(casadi_{what}) == {size}, but "
                f"casadi.external needs {expected}; rebuild without overriding casadi_{what}"
            )


def write_host_shim(unit: EmittedUnit, cache_dir: Path | None = None) -> Path:
    """Write the double-interface shim of a float ``unit`` (host testing only) and return it.

    The shim includes the unit's ``.c`` with each function renamed ``<name>_f32`` and defines
    ``<name>`` with CasADi's double signature: it converts inputs to float, calls the float code
    with stack buffers of compile-time size and converts the outputs back.
    """
    if unit.real != "float":
        raise ValueError(f"unit {unit.name!r} is double; only float units need a host shim")
    digest = hashlib.sha256(unit.source.read_bytes()).hexdigest()
    renamed = [f"{f.name}{s}" for f in unit.functions for s in ("", "_default_in", "_work", "_work_bytes")]
    lines = [
        f"/* Host-only double interface of the float unit {unit.name} (unit.c sha256 {digest}).",
        " * casadi.external passes double buffers; this converts them to float, runs the float",
        " * code and converts back. Not for firmware: there, compile the unit itself. */",
        *[f"#define {s} {s}_f32" for s in renamed],
        f'#include "{unit.source.name}"',
        *[f"#undef {s}" for s in renamed],
        "",
        f"CASADI_SYMBOL_EXPORT int {unit.name}{HOST_INTERFACE_SUFFIX}(void) {{ return 1; }}",
    ]
    for f in unit.functions:
        lines += _shim_function(f)
    root = (cache_dir or cache_root()) / "shims" / f"{unit.name}-{digest[:16]}"
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{unit.name}_host.c"
    write_if_changed(path, "\n".join(lines) + "\n")
    return path


def _shim_function(f) -> list[str]:
    """C lines of the double-interface wrapper of one float function."""
    n_in, n_out = len(f.nnz_in), len(f.nnz_out)
    off_in = [sum(f.nnz_in[:i]) for i in range(n_in)]
    base = sum(f.nnz_in)
    off_out = [base + sum(f.nnz_out[:i]) for i in range(n_out)]
    w_off = base + sum(f.nnz_out)
    n_buf = max(1, w_off + f.sz_w)
    body = [
        "",
        f"CASADI_SYMBOL_EXPORT int {f.name}(const double** arg, double** res, casadi_int* iw, double* w, int mem) {{",
        f"  float buf[{n_buf}];",
        f"  const float* farg[{max(1, f.sz_arg, n_in)}];",
        f"  float* fres[{max(1, f.sz_res, n_out)}];",
        "  casadi_int k;",
        "  int flag;",
        "  (void)w;",
    ]
    # Every buffer is passed (a null input reads as zeros): units of the C API test no pointer.
    for i in range(n_in):
        body += [
            f"  for (k = 0; k < {f.nnz_in[i]}; ++k) buf[{off_in[i]} + k] = arg[{i}] ? (float)arg[{i}][k] : 0.0f;",
            f"  farg[{i}] = buf + {off_in[i]};",
        ]
    body += [f"  fres[{i}] = buf + {off_out[i]};" for i in range(n_out)]
    body.append(f"  flag = {f.name}_f32(farg, fres, iw, buf + {w_off}, mem);")
    for i in range(n_out):
        body.append(
            f"  if (res[{i}]) for (k = 0; k < {f.nnz_out[i]}; ++k) res[{i}][k] = (double)buf[{off_out[i]} + k];"
        )
    body += [
        "  return flag;",
        "}",
        "",
        f"CASADI_SYMBOL_EXPORT double {f.name}_default_in(casadi_int i) {{",
        f"  return (double){f.name}_default_in_f32(i);",
        "}",
    ]
    for suffix in ("_work", "_work_bytes"):
        body += [
            "",
            f"CASADI_SYMBOL_EXPORT int {f.name}{suffix}(casadi_int *sz_arg, casadi_int* sz_res, "
            "casadi_int *sz_iw, casadi_int *sz_w) {",
            f"  int flag = {f.name}{suffix}_f32(sz_arg, sz_res, sz_iw, sz_w);",
            "  if (sz_w) *sz_w = 0; /* the float work array lives on the shim's stack */",
            "  return flag;",
            "}",
        ]
    return body


# --------------------------------------------------------------------------- heap audit


def undefined_symbols(path: Path | str) -> frozenset[str]:
    """Undefined symbols of an object file or shared library, as ``nm -u`` lists them."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist; compile it first")
    cmd = [find_tool("nm", "NM"), "-u"]
    if path.suffix in (".so", ".dylib"):
        cmd.append("-D")
    proc = subprocess.run([*cmd, str(path)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"nm failed on {path} (exit {proc.returncode}): {proc.stderr.strip()}")
    names = set()
    for line in proc.stdout.splitlines():
        parts = line.split()
        if parts:
            names.add(parts[-1].split("@")[0])
    # Mach-O prefixes C symbols with '_'; keep both spellings comparable.
    return frozenset(names | {n[1:] for n in names if n.startswith("_")})


def check_no_heap(
    target: EmittedUnit | CapiUnit | Path | str | Sequence[Path | str],
    *,
    flags: Sequence[str] | None = None,
    real: str | None = None,
) -> frozenset[str]:
    """Raise :class:`HeapAllocationError` if ``target`` references an allocator; else return
    the union of its undefined symbols.

    ``target`` is a unit (its sources are compiled with ``-c`` to temporary objects with the
    strict flags and ``-O2``), a ``.c`` source, or an already-built ``.o``/``.so``.
    """
    from .capi import CapiUnit

    include: list[Path] = []
    if isinstance(target, EmittedUnit):
        items, include, real = [target.source], [target.out_dir], target.real
    elif isinstance(target, CapiUnit):
        items, include, real = list(target.sources), [target.out_dir], target.real
    elif isinstance(target, (str, Path)):
        items = [Path(target)]
    else:
        items = [Path(p) for p in target]
    all_flags = [*strict_flags(real or "double", flags), *OPTIMISATION_FLAGS]
    found: set[str] = set()
    with tempfile.TemporaryDirectory(prefix="rled-nm-") as tmp:
        for item in items:
            item = Path(item)
            obj = item
            if item.suffix == ".c":
                inc = [*include, item.parent]
                obj = compile_object(item, Path(tmp) / f"{item.stem}.o", flags=all_flags, include_dirs=inc)
            symbols = undefined_symbols(obj)
            heap = sorted(symbols & HEAP_FUNCTIONS)
            if heap:
                raise HeapAllocationError(
                    f"{item.name} references {', '.join(heap)}: emitted code must not allocate; "
                    "find the function that needs memory and replace or expand it"
                )
            found |= symbols
    return frozenset(found)
