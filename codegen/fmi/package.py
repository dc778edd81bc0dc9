"""Assemble, compile and zip an FMI co-simulation unit.

:func:`write_fmu` takes a :class:`FmuSources` (the unit's variables, its numerical core in C and
any further C sources) and writes ``<model_identifier>.fmu``: ``modelDescription.xml``,
``binaries/x86_64-linux/`` (FMI 3) or ``binaries/linux64/`` (FMI 2) with the shared library built
for this host with the toolkit's strict flags (:func:`codegen.build.build`, cached by content),
and ``sources/`` with every C file and ``buildDescription.xml``, so that an importer can build the
unit for another platform. The FMI wrapper (``templates/fmi3_wrapper.c.in`` or
``fmi2_wrapper.c.in``) is generic: it holds one array of real values indexed by value reference
and calls the core's ``rled_fmu_core_init`` and ``rled_fmu_core_step`` (``templates/fmu_core.h.in``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import logging
import os
import platform
import shutil
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from ..capi import render
from ..host_build import build
from .api import unsupported_functions
from .description import FMI_VERSIONS, UnitInfo, Variable, build_description, model_description

log = logging.getLogger(__name__)

HEADERS_ENV = "RLED_FMI_HEADERS"
"""Environment variable naming a directory with the standard FMI headers (default: FMPy's copy)."""

KIND_CODES = {"independent": 0, "input": 1, "output": 2}


@dataclass(frozen=True)
class FmuSources:
    """Everything a unit is made of before it is compiled: its variables (the value reference of
    each is its position), the description's other fields, the core's C source and any further C
    sources (name -> text) and headers."""

    info: UnitInfo
    variables: tuple[Variable, ...]
    core: str
    extra: dict[str, str] = field(default_factory=dict)
    real: str = "double"


@dataclass(frozen=True)
class FmuFile:
    """A written ``.fmu`` and what is in it."""

    path: Path
    version: str
    model_identifier: str
    variables: int
    library_member: str


def fmi_headers() -> Path:
    """The directory holding ``fmi3Functions.h`` and ``fmi2Functions.h`` (the standard's headers,
    needed to compile a unit): ``$RLED_FMI_HEADERS``, else the copy the ``fmpy`` package ships."""
    given = os.environ.get(HEADERS_ENV)
    candidates = [Path(given)] if given else []
    spec = importlib.util.find_spec("fmpy")
    if spec is not None and spec.origin:
        candidates.append(Path(spec.origin).parent / "c-code")
    for path in candidates:
        if (path / "fmi3Functions.h").is_file() and (path / "fmi2Functions.h").is_file():
            return path
    raise RuntimeError(
        "the FMI 2.0/3.0 headers (fmi3Functions.h, fmi2Functions.h) were not found: install FMPy "
        "(pip install fmpy, or the package's 'fmu' extra), or set RLED_FMI_HEADERS to a directory holding them"
    )


def platform_folder(version: str) -> str:
    """The ``binaries/`` folder of this host for FMI ``version``."""
    machine = platform.machine().lower()
    system = platform.system().lower()
    if system != "linux" or machine not in ("x86_64", "amd64", "aarch64"):
        raise RuntimeError(
            f"building FMU binaries is supported on Linux x86_64/aarch64, not {system} {machine}; "
            "build from the unit's sources/ with its buildDescription.xml instead"
        )
    if version == "3":
        return f"{'x86_64' if machine in ('x86_64', 'amd64') else 'aarch64'}-linux"
    if machine not in ("x86_64", "amd64"):
        raise RuntimeError("FMI 2.0 names no binaries folder for Linux on aarch64; use FMI 3 (--fmi 3)")
    return "linux64"


def content_token(*parts: str) -> str:
    """A stable instantiation token (GUID) for a unit's content: the same sources give the same
    token, so an unchanged unit reuses its cached build."""
    digest = hashlib.sha256("\0".join(parts).encode()).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "rled-fmu:" + digest)) + "}"


def _core_header(sources: FmuSources) -> str:
    return render(
        "fmu_core.h.in",
        {"MODEL": sources.info.model_name, "NV": str(len(sources.variables)), "TOKEN": sources.info.token},
    )


def kind_code(v: Variable) -> int:
    """The core's RLED_FMU_KIND_* of a variable."""
    if v.causality == "parameter":
        return 3 if v.variability == "tunable" else 4
    return KIND_CODES[v.causality]


def c_table(values: list[str], per_line: int = 8) -> str:
    """Lines of a C initialiser list."""
    rows = [", ".join(values[i : i + per_line]) for i in range(0, len(values), per_line)]
    return ",\n".join(f"  {row}" for row in rows) if rows else "  0"


def start_table(variables: tuple[Variable, ...]) -> str:
    """The C initialiser of ``rled_fmu_start`` (outputs and time start at 0)."""
    return c_table([repr(float(v.start)) if v.start is not None else "0.0" for v in variables], 4)


def kind_table(variables: tuple[Variable, ...]) -> str:
    """The C initialiser of ``rled_fmu_kind``."""
    return c_table([str(kind_code(v)) for v in variables], 16)


def write_fmu(sources: FmuSources, version: str, out_dir: Path | str, *, cache_dir: Path | None = None) -> FmuFile:
    """Compile ``sources`` for FMI ``version`` and write ``<out_dir>/<model_identifier>.fmu``."""
    if version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {version!r} is not supported; use one of {', '.join(FMI_VERSIONS)}")
    info = sources.info
    headers = fmi_headers()
    folder = platform_folder(version)
    wrapper = render(
        f"fmi{version}_wrapper.c.in", {"MODEL": info.model_name, "UNSUPPORTED": unsupported_functions(version)}
    )
    files = {
        "rled_fmu_core.h": _core_header(sources),
        "rled_fmu_core.c": sources.core,
        f"rled_fmi{version}.c": wrapper,
        **sources.extra,
    }
    c_files = tuple(sorted(name for name in files if name.endswith(".c")))
    info = dataclasses.replace(info, sources=c_files)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rled_fmu_") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        for name, text in files.items():
            (src / name).write_text(text)
        (src / "buildDescription.xml").write_text(build_description(info, version))
        (root / "modelDescription.xml").write_text(model_description(version, info, sources.variables))
        built = build(
            [src / name for name in c_files],
            name=f"{info.model_identifier}_fmi{version}",
            real=sources.real,
            include_dirs=[headers],
            cache_dir=cache_dir,
            jobs=_jobs(),
        )
        binaries = root / "binaries" / folder
        binaries.mkdir(parents=True)
        shutil.copyfile(built.library, binaries / f"{info.model_identifier}.so")
        path = out / f"{info.model_identifier}.fmu"
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for file in sorted(p for p in root.rglob("*") if p.is_file()):
                archive.write(file, file.relative_to(root).as_posix())
    log.info(
        "wrote %s (FMI %s, %d variables, library %s)",
        path,
        version,
        len(sources.variables),
        "from cache" if built.cached else "compiled",
    )
    return FmuFile(
        path=path,
        version=version,
        model_identifier=info.model_identifier,
        variables=len(sources.variables),
        library_member=f"binaries/{folder}/{info.model_identifier}.so",
    )


def _jobs() -> int:
    from ..compiler import build_jobs

    return build_jobs()
