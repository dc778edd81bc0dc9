"""A law's firmware project for a target: the C API, startup, linker script, entry, Makefile.

:func:`emit_firmware` writes, into one directory, what :func:`codegen.capi.emit_capi` writes
(the API, the CasADi unit, the host example) plus ``startup.c``, ``linker.ld``,
``rled_entry.c/.h`` (the controller state in static storage and a mailbox the emulator fills),
``target_main.c`` (the firmware loop) and a ``Makefile`` for ``arm-none-eabi-gcc`` that
replaces the host example's (which is kept as ``Makefile.host``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..capi import CapiUnit, emit_capi, fill_placeholders, render
from ..emitter import write_if_changed
from .mailbox import MAILBOX
from .targets import Target, get_target

log = logging.getLogger(__name__)

STRICT_TARGET_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-Wdouble-promotion",
    "-Wfloat-conversion",
)
"""Warnings of every target build (the float warnings also for double: they cost nothing)."""

CODE_FLAGS: tuple[str, ...] = (
    "-O2",
    "-ffunction-sections",
    "-fdata-sections",
    "-fno-math-errno",
    "-ffp-contract=off",
    "-fno-schedule-insns",
)
"""See the generated Makefile for why each is there."""

LINK_FLAGS: tuple[str, ...] = (
    "-nostartfiles",
    "-Tlinker.ld",
    "-Wl,--gc-sections",
    "--specs=nano.specs",
    "--specs=nosys.specs",
)

DOUBLE_LIBM: tuple[str, ...] = (
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "exp",
    "log",
    "log10",
    "pow",
    "sqrt",
    "fabs",
    "floor",
    "ceil",
    "fmod",
    "hypot",
    "erf",
    "expm1",
    "log1p",
    "cbrt",
    "trunc",
    "round",
    "fmin",
    "fmax",
    "copysign",
    "__ieee754_rem_pio2",
    "__kernel_sin",
    "__kernel_cos",
)
"""Double-precision maths functions that must not be linked into a float image."""

ENTRY_SOURCES = ("rled_entry.c",)
TARGET_ONLY_SOURCES = ("startup.c", "target_main.c")


@dataclass(frozen=True)
class Firmware:
    """A law's firmware project for one target."""

    target: Target
    capi: CapiUnit
    out_dir: Path
    elf_name: str

    @property
    def real(self) -> str:
        """The firmware's ``casadi_real`` (``double`` or ``float``), its C API's."""
        return self.capi.real

    @property
    def prefix(self) -> str:
        """The prefix of the firmware's C API symbols."""
        return self.capi.prefix

    @property
    def portable_sources(self) -> tuple[Path, ...]:
        """Sources compiled for the host reference too: the API, the CasADi unit, the entry."""
        return (*self.capi.sources, *(self.out_dir / s for s in ENTRY_SOURCES))

    @property
    def sources(self) -> tuple[Path, ...]:
        """Every source of the image."""
        return (*self.portable_sources, *(self.out_dir / s for s in TARGET_ONLY_SOURCES))

    @property
    def cflags(self) -> tuple[str, ...]:
        """The cross compiler's flags: strict warnings, the code flags and the target's machine flags."""
        return (*STRICT_TARGET_FLAGS, *CODE_FLAGS, *self.target.machine_flags(self.real))


def emit_firmware(
    law: Any, out_dir: Path | str, target: Target | str, *, real: str = "float", **capi_options: Any
) -> Firmware:
    """Write the firmware project of ``law`` for ``target`` into ``out_dir``; see the module."""
    target = get_target(target) if isinstance(target, str) else target
    real = target.check_real(real)
    out = Path(out_dir)
    capi = emit_capi(law, out, real=real, **capi_options)
    host_makefile = out / "Makefile.host"
    write_if_changed(host_makefile, capi.makefile.read_text())
    fw = Firmware(target=target, capi=capi, out_dir=out, elf_name=f"{capi.prefix}_{target.name}.elf")
    values = {
        "PREFIX": capi.prefix,
        "UPREFIX": capi.prefix.upper(),
        "TARGET": target.name,
        "CPU": target.cpu,
        "REAL": real,
        "ELF": fw.elf_name,
        "FLASH_ORIGIN": f"0x{target.flash_origin:08X}",
        "FLASH_KB": str(target.flash_kb),
        "RAM_ORIGIN": f"0x{target.ram_origin:08X}",
        "RAM_KB": str(target.ram_kb),
        "CFLAGS": " ".join(fw.cflags),
        "LDFLAGS": " ".join(LINK_FLAGS),
        "SRCS": " ".join(p.name for p in fw.sources),
        "DOUBLE_LIBM_RE": "|".join(DOUBLE_LIBM),
    }
    values["MAILBOX_FIELDS"] = fill_placeholders(MAILBOX.c_fields(), values, "the mailbox layout (codegen.mcu.mailbox)")
    for name, template in (
        ("startup.c", "target_startup.c.in"),
        ("linker.ld", "target_linker.ld.in"),
        ("rled_entry.c", "target_entry.c.in"),
        ("rled_entry.h", "target_entry.h.in"),
        ("target_main.c", "target_main.c.in"),
        ("Makefile", "target_Makefile.in"),
    ):
        write_if_changed(out / name, render(template, values))
    log.info("emitted firmware %s (%s) for %s in %s", capi.prefix, real, target.name, out)
    return fw
