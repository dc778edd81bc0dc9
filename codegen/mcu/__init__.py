"""Microcontroller targets: cross build of a law's firmware, its audit, and its emulation.

* :mod:`.targets`: Cortex-M4F and Cortex-M7 (flags, memory map, clock);
* :mod:`.firmware`: the project (C API + startup + linker script + entry + Makefile);
* :mod:`.build`: the ELF with strict warnings, the double-precision check, sizes, static stack;
* :mod:`.mailbox`: the mailbox layout, once: the header's struct and the offsets of the two below;
* :mod:`.emulator`: Unicorn emulation of the image, instructions and stack of each call;
* :mod:`.host`: the same portable C built for the host, for bit-for-bit comparison;
* :mod:`.report`: ``target-report.json`` and its table.
"""

from .cross_build import DoublePrecisionError, ElfBuild, build_elf, find_cross_tool
from .emulator import CallResult, Emulator
from .firmware import Firmware, emit_firmware
from .host import HostReference
from .resources import CYCLE_MODEL, report_table, resource_report, write_output
from .targets import TARGETS, Target, get_target

__all__ = [
    "CYCLE_MODEL",
    "TARGETS",
    "CallResult",
    "DoublePrecisionError",
    "ElfBuild",
    "Emulator",
    "Firmware",
    "HostReference",
    "Target",
    "build_elf",
    "emit_firmware",
    "find_cross_tool",
    "get_target",
    "report_table",
    "resource_report",
    "write_output",
]
