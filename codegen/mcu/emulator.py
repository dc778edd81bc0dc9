"""Instruction-level emulation of a firmware image with the Unicorn engine (Cortex-M, FPU on).

:class:`Emulator` loads the ELF's segments at their load addresses, runs the image's own
``Reset_Handler`` (``.data`` copy, ``.bss`` clearing, the CPACR write that enables the FPU) up
to ``main``, then calls the entry points of ``rled_entry.c`` directly: it writes the mailbox,
sets the link register to a breakpoint it owns, and runs until the call returns. Every call
reports the instructions it executed (a per-instruction hook; QEMU folds an IT instruction into
the instructions it predicates, so IT itself is not counted: a few per step) and the stack it used (the stack below
the caller's SP is painted before the call and scanned after it). An image whose startup
leaves the FPU in another mode than the host's IEEE arithmetic (flush-to-zero, default NaN,
directed rounding) is refused, since its results could not match a host build.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from .cross_build import ElfBuild
from .mailbox import MAILBOX

STACK_PAINT = 0xA5
PAINT_BYTES = 8192
"""Depth of the painted stack window: far beyond the 512 B a step may use."""
_RETURN_PAD = 16
_FPSCR_MODE = 0x03C00000
"""FPSCR's DN, FZ and RMode bits: all zero is the host's IEEE mode (see the startup)."""


@dataclass(frozen=True)
class CallResult:
    """What one emulated call did."""

    instructions: int
    stack_bytes: int


def _segments(elf: bytes) -> list[tuple[int, bytes, int]]:
    """(load address, file bytes, memory size) of every PT_LOAD segment of a little-endian ELF32."""
    if elf[:4] != b"\x7fELF" or elf[4] != 1 or elf[5] != 1:
        raise ValueError("not a little-endian 32-bit ELF file")
    phoff = struct.unpack_from("<I", elf, 0x1C)[0]
    phentsize, phnum = struct.unpack_from("<HH", elf, 0x2A)
    out = []
    for i in range(phnum):
        p_type, offset, _vaddr, paddr, filesz, memsz = struct.unpack_from("<6I", elf, phoff + i * phentsize)
        if p_type == 1:
            out.append((paddr, elf[offset : offset + filesz], memsz))
    return out


class Emulator:
    """One emulated core running a firmware image; see the module docstring."""

    def __init__(self, build: ElfBuild) -> None:
        import unicorn
        from unicorn import arm_const

        self.build = build
        fw = build.firmware
        target = fw.target
        self.n = fw.capi.n
        self.nxc = fw.capi.nxc
        self.real = fw.real
        self._fmt = "f" if fw.real == "float" else "d"
        self._dtype = np.float32 if fw.real == "float" else np.float64
        self._rs = 4 if fw.real == "float" else 8
        self._sym = {name: addr for name, (addr, _, _) in build.symbols.items()}
        for needed in ("rled_mailbox", "rled_state", "rled_target_step", "rled_target_init", "main"):
            if needed not in self._sym:
                raise ValueError(f"{build.elf.name} has no symbol {needed!r}; rebuild it with emit_firmware")
        self.state_size = build.symbols["rled_state"][1]
        uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        uc.ctl_set_cpu_model(getattr(arm_const, target.unicorn_cpu))
        flash_size, ram_size = target.flash_kb * 1024, target.ram_kb * 1024
        uc.mem_map(target.flash_origin, flash_size, unicorn.UC_PROT_READ | unicorn.UC_PROT_EXEC)
        uc.mem_map(target.ram_origin, ram_size)
        uc.mem_map(0xE000E000, 0x1000)  # System Control Space: the startup writes CPACR there
        elf = build.elf.read_bytes()
        segments = _segments(elf)
        for addr, data, _ in segments:
            uc.mem_write(addr, data)
        self._flash = (target.flash_origin, flash_size)
        self.stack_top = target.ram_origin + ram_size
        self._return = target.flash_origin + flash_size - _RETURN_PAD
        uc.mem_write(self._return, b"\x00\xbe" * 4)  # bkpt #0: never reached, emulation stops first
        self.uc, self._arm = uc, arm_const
        self._count = 0
        uc.hook_add(unicorn.UC_HOOK_CODE, self._on_instruction)
        vector_sp, reset = struct.unpack("<II", bytes(uc.mem_read(target.flash_origin, 8)))
        uc.reg_write(arm_const.UC_ARM_REG_SP, vector_sp)
        self._count = 0
        uc.emu_start(reset, self._sym["main"], count=1_000_000)
        self.reset_instructions = self._count
        if uc.reg_read(arm_const.UC_ARM_REG_PC) != self._sym["main"]:
            raise RuntimeError(f"the reset handler of {build.elf.name} did not reach main")
        cpacr = struct.unpack("<I", bytes(uc.mem_read(0xE000ED88, 4)))[0]
        if (cpacr >> 20) & 0xF != 0xF:
            raise RuntimeError(f"the startup of {build.elf.name} did not enable the FPU (CPACR={cpacr:#x})")
        fpscr = uc.reg_read(arm_const.UC_ARM_REG_FPSCR)
        if fpscr & _FPSCR_MODE:
            raise RuntimeError(
                f"the startup of {build.elf.name} left FPSCR={fpscr:#x}: flush-to-zero, default NaN "
                "or a rounding mode other than nearest; the host's IEEE arithmetic would differ"
            )
        # Unicorn does not model the SCS, so mirror the CPACR write into the core's register.
        uc.reg_write(arm_const.UC_ARM_REG_C1_C0_2, uc.reg_read(arm_const.UC_ARM_REG_C1_C0_2) | (0xF << 20))
        uc.reg_write(arm_const.UC_ARM_REG_FPEXC, 0x40000000)
        self._sp = vector_sp
        self._off = MAILBOX.offsets(self.n, self._rs)
        mailbox_bytes = build.symbols["rled_mailbox"][1]
        if mailbox_bytes != MAILBOX.size(self.n, self._rs):
            raise ValueError(
                f"{build.elf.name}: rled_mailbox has {mailbox_bytes} bytes, the layout of codegen.mcu.mailbox "
                f"{MAILBOX.size(self.n, self._rs)} for n={self.n}; rebuild the image with emit_firmware"
            )

    # ------------------------------------------------------------------ hooks
    def _on_instruction(self, uc, address: int, size: int, _data) -> None:
        self._count += 1

    # ------------------------------------------------------------------ memory
    def _write_reals(self, addr: int, values) -> None:
        v = np.asarray(values, dtype=self._dtype).ravel()
        self.uc.mem_write(addr, v.tobytes())

    def _read_reals(self, addr: int, k: int) -> np.ndarray:
        return np.frombuffer(bytes(self.uc.mem_read(addr, k * self._rs)), dtype=self._dtype).copy()

    def _mailbox(self, field: str) -> int:
        return self._sym["rled_mailbox"] + self._off[field]

    def state_bytes(self) -> bytes:
        """The controller state struct, byte for byte."""
        return bytes(self.uc.mem_read(self._sym["rled_state"], self.state_size))

    def set_state_bytes(self, data: bytes) -> None:
        """Overwrite the controller state struct (e.g. with a host state of the same layout)."""
        if len(data) != self.state_size:
            raise ValueError(f"state has {self.state_size} bytes, got {len(data)}")
        self.uc.mem_write(self._sym["rled_state"], data)

    def _cur_offset(self) -> int:
        return (2 * max(1, self.nxc) + 4 * self.n + 1) * self._rs

    def xc(self) -> np.ndarray:
        """The controller state xc[cur] (the state struct starts with the double buffer xc[2])."""
        base = self._sym["rled_state"]
        cur = struct.unpack("<i", bytes(self.uc.mem_read(base + self._cur_offset(), 4)))[0]
        return self._read_reals(base + cur * max(1, self.nxc) * self._rs, self.nxc)

    def set_xc(self, xc) -> None:
        """Set the controller state (both halves of the double buffer, so whichever is current)."""
        base = self._sym["rled_state"]
        self._write_reals(base, xc)
        self._write_reals(base + max(1, self.nxc) * self._rs, xc)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """u, Id, dId, Itilde of the last evaluation (fields after the double buffer xc[2])."""
        base, n, rs = self._sym["rled_state"], self.n, self._rs
        start = base + 2 * max(1, self.nxc) * rs
        return {name: self._read_reals(start + k * n * rs, n) for k, name in enumerate(("u", "Id", "dId", "Itilde"))}

    # ------------------------------------------------------------------ calls
    def call(self, symbol: str) -> CallResult:
        """Run the function ``symbol(void)`` to its return; instructions and stack it used."""
        uc, arm = self.uc, self._arm
        sp = self._sp
        uc.mem_write(sp - PAINT_BYTES, bytes([STACK_PAINT]) * PAINT_BYTES)
        uc.reg_write(arm.UC_ARM_REG_SP, sp)
        uc.reg_write(arm.UC_ARM_REG_LR, self._return | 1)
        self._count = 0
        uc.emu_start(self._sym[symbol] | 1, self._return, count=10_000_000)
        if uc.reg_read(arm.UC_ARM_REG_PC) != self._return:
            raise RuntimeError(f"{symbol} did not return within 10^7 instructions")
        painted = bytes(uc.mem_read(sp - PAINT_BYTES, PAINT_BYTES))
        untouched = len(painted) - len(painted.lstrip(bytes([STACK_PAINT])))
        return CallResult(self._count, PAINT_BYTES - untouched)

    def init(self, q0, qd0) -> tuple[int, CallResult]:
        """``<prefix>_init`` on the image's state; (return code, call)."""
        self._write_reals(self._mailbox("q0"), q0)
        self._write_reals(self._mailbox("qd0"), qd0)
        res = self.call("rled_target_init")
        return self.rc(), res

    def step(self, q, dq, current, qd, dqd, ddqd, dddqd, dt: float) -> tuple[int, np.ndarray, CallResult]:
        """One ``<prefix>_step``; (return code, u, call)."""
        self._write_reals(self._mailbox("meas"), np.concatenate([np.ravel(v) for v in (q, dq, current)]))
        self._write_reals(self._mailbox("ref"), np.concatenate([np.ravel(v) for v in (qd, dqd, ddqd, dddqd)]))
        self._write_reals(self._mailbox("dt"), [dt])
        res = self.call("rled_target_step")
        return self.rc(), self._read_reals(self._mailbox("u"), self.n), res

    def rc(self) -> int:
        """Return code of the last init or step."""
        return struct.unpack("<i", bytes(self.uc.mem_read(self._mailbox("rc"), 4)))[0]

    def math(self, name: str, x: float) -> float:
        """The image's own libm function ``name`` (one real argument, hard-float ABI) at ``x``."""
        if name not in self._sym:
            raise ValueError(f"{self.build.elf.name} does not link {name!r}")
        arm = self._arm
        if self.real == "float":
            self.uc.reg_write(arm.UC_ARM_REG_S0, struct.unpack("<I", struct.pack("<f", x))[0])
        else:
            self.uc.reg_write(arm.UC_ARM_REG_D0, struct.unpack("<Q", struct.pack("<d", x))[0])
        self.call(name)
        if self.real == "float":
            return struct.unpack("<f", struct.pack("<I", self.uc.reg_read(arm.UC_ARM_REG_S0)))[0]
        return struct.unpack("<d", struct.pack("<Q", self.uc.reg_read(arm.UC_ARM_REG_D0)))[0]
