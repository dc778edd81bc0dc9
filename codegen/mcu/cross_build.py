"""Build a firmware image with the cross toolchain and audit it: double precision, size, stack.

:func:`build_elf` compiles every source of a :class:`~codegen.mcu.firmware.Firmware` with
the strict flags (plus ``-fstack-usage -fcallgraph-info=su`` for the static stack bound),
links the ELF with ``--gc-sections`` and a map file, and refuses a float image that still
holds a double-precision helper (``__aeabi_d*``) or a double libm function
(:class:`DoublePrecisionError`).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ..compiler import CompilationError, CompilerNotFoundError
from .firmware import DOUBLE_LIBM, LINK_FLAGS, Firmware

log = logging.getLogger(__name__)

TOOLCHAIN_PREFIX = "arm-none-eabi-"
INSTALL_HINT = "install it with `apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi`"
_DOUBLE_SYMBOL = re.compile(r"^(__aeabi_d\w*|" + "|".join(map(re.escape, DOUBLE_LIBM)) + r")$")


class DoublePrecisionError(CompilationError):
    """A float image uses double-precision arithmetic (software helpers or double libm)."""


def find_cross_tool(tool: str) -> str:
    """Path of ``arm-none-eabi-<tool>``, or CompilerNotFoundError with the install command."""
    path = shutil.which(TOOLCHAIN_PREFIX + tool)
    if path is None:
        raise CompilerNotFoundError(f"{TOOLCHAIN_PREFIX}{tool} not found on PATH; {INSTALL_HINT}")
    return path


@dataclass(frozen=True)
class ElfBuild:
    """A linked image and what was measured on it."""

    firmware: Firmware
    elf: Path
    map_file: Path
    sections: dict[str, int]
    symbols: dict[str, tuple[int, int, str]]
    """name -> (address, size, nm type letter)."""
    stack_static: dict[str, int | list[str]]
    """Worst static stack of rled_target_step/init over the call graph, and the callees GCC had
    no stack figure for (library code, counted as 0)."""

    @property
    def text_bytes(self) -> int:
        """Code and read-only data in flash (.isr_vector + .text + .ARM.exidx)."""
        return sum(self.sections.get(s, 0) for s in (".isr_vector", ".text", ".ARM.exidx"))

    def law_text_bytes(self) -> int:
        """Code of the law: the generated API and CasADi functions (``<prefix>_*`` symbols)."""
        p = self.firmware.prefix
        return sum(
            size for name, (_, size, kind) in self.symbols.items() if name.startswith(p + "_") and kind.lower() == "t"
        )


def _run(cmd: list[str], what: str, cwd: Path) -> None:
    log.info("%s: %s", what, " ".join(cmd))
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise CompilationError(
            f"{Path(cmd[0]).name} failed on {what} (exit {proc.returncode}):\n{(proc.stderr or proc.stdout).strip()}"
        )


def build_elf(fw: Firmware) -> ElfBuild:
    """Compile and link ``fw`` into ``<out>/<elf_name>``; audit it (see the module docstring)."""
    gcc = find_cross_tool("gcc")
    out = Path(os.path.abspath(fw.out_dir))  # the tools run in build/: every path they get is absolute
    build_dir = out / "build"
    build_dir.mkdir(exist_ok=True)
    objects = []
    for src in (Path(os.path.abspath(s)) for s in fw.sources):
        obj = build_dir / f"{src.stem}.o"
        cmd = [gcc, *fw.cflags, "-fstack-usage", "-fcallgraph-info=su", f"-I{out}", "-c", str(src), "-o", str(obj)]
        _run(cmd, src.name, build_dir)
        objects.append(obj)
    elf = out / fw.elf_name
    map_file = build_dir / f"{Path(fw.elf_name).stem}.map"
    link = [
        gcc,
        *fw.target.machine_flags(fw.real),
        *LINK_FLAGS,
        f"-Wl,-Map={map_file}",
        *map(str, objects),
        "-lm",
        "-o",
        str(elf),
    ]
    _run(link, fw.elf_name, out)
    symbols = read_symbols(elf)
    if fw.real == "float":
        used = set(symbols)
        if fw.target.double_fpu and not fw.target.fpu_float:  # see Target.double_fpu
            used = set().union(*(undefined_symbols(obj) for obj in objects))
        bad = sorted(name for name in used if _DOUBLE_SYMBOL.match(name))
        if bad:
            elf.unlink()
            raise DoublePrecisionError(
                f"the float image {fw.elf_name} uses double precision: {', '.join(bad)}; find the "
                "double operation in the C sources (the map file says which object pulled each "
                f"symbol in: {map_file}) and make it float"
            )
    return ElfBuild(
        firmware=fw,
        elf=elf,
        map_file=map_file,
        sections=read_sections(elf),
        symbols=symbols,
        stack_static=static_stack(build_dir),
    )


def _tool_output(tool: str, *args: str) -> str:
    """stdout of ``arm-none-eabi-<tool> args``; CompilationError naming the tool when it fails."""
    cmd = [find_cross_tool(tool), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        detail = " ".join((proc.stderr or proc.stdout).split())[:300] or "no diagnostics printed"
        raise CompilationError(f"{cmd[0]} failed on {Path(args[-1]).name} (exit {proc.returncode}): {detail}; the "
                               f"cross toolchain looks broken: reinstall it ({INSTALL_HINT})")  # fmt: skip
    return proc.stdout


def undefined_symbols(obj: Path) -> set[str]:
    """Symbols an object file references but does not define (``nm -u``)."""
    return {line.split()[-1] for line in _tool_output("nm", "-u", str(obj)).splitlines() if line.strip()}


def read_symbols(elf: Path) -> dict[str, tuple[int, int, str]]:
    """Defined symbols of ``elf`` with address, size and type, from ``nm -S``."""
    symbols: dict[str, tuple[int, int, str]] = {}
    for line in _tool_output("nm", "-S", str(elf)).splitlines():
        parts = line.split()
        if len(parts) == 4:
            symbols[parts[3]] = (int(parts[0], 16), int(parts[1], 16), parts[2])
        elif len(parts) == 3 and parts[1] != "U":
            symbols[parts[2]] = (int(parts[0], 16), 0, parts[1])
    return symbols


def read_sections(elf: Path) -> dict[str, int]:
    """Allocated section sizes of ``elf`` (``size -A``)."""
    sizes = {}
    for line in _tool_output("size", "-A", str(elf)).splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_FRAME = re.compile(r"(\d+) bytes \((\w+)\)")
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def static_stack(
    build_dir: Path, roots: tuple[str, ...] = ("rled_target_step", "rled_target_init")
) -> dict[str, int | list[str]]:
    """Worst-case stack of each root over the call graph of GCC's ``-fcallgraph-info=su`` files.

    Functions without a figure (libm, libc: compiled without the option) count 0 and are listed
    under ``"unknown"``; a dynamic or recursive frame raises, as no static bound exists then.
    """
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for ci in sorted(build_dir.glob("*.ci")):
        text = ci.read_text()
        for name, label in _NODE.findall(text):
            frame = _FRAME.search(label)
            if frame:
                size, kind = frame.groups()
                if kind != "static":
                    raise ValueError(f"{name} has a {kind} stack frame ({ci.name}); no static bound")
                frames[name] = int(size)
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    unknown: set[str] = set()

    def worst(fn: str, path: tuple[str, ...]) -> int:
        if fn in path:
            raise ValueError(f"recursion through {fn}: no static stack bound")
        if fn not in frames:
            unknown.add(fn)
            return 0
        return frames[fn] + max((worst(c, (*path, fn)) for c in calls.get(fn, ())), default=0)

    result: dict[str, int | list[str]] = {root: worst(root, ()) for root in roots if root in frames}
    result["unknown"] = sorted(unknown)
    return result
