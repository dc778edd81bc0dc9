"""The microcontroller targets: CPU and FPU flags, memory map, clock for the load estimate."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Target:
    """A Cortex-M target: compiler flags, which ``casadi_real`` its FPU runs, its memory map."""

    name: str
    cpu: str
    fpu: str
    reals: tuple[str, ...]
    """``casadi_real`` types the FPU executes in hardware (a float FPU cannot run double)."""
    unicorn_cpu: str
    """Name of the CPU model constant in ``unicorn.arm_const`` (UC_CPU_ARM_...)."""
    flash_origin: int = 0x08000000
    flash_kb: int = 1024
    ram_origin: int = 0x20000000
    ram_kb: int = 128
    double_fpu: bool = False
    """The FPU also runs double. Then newlib's float functions compute internally in (hardware)
    double and their huge-argument path uses one libgcc helper (__aeabi_l2d), so the audit of
    a float image checks the objects of the law rather than the linked libraries."""
    clock_hz: float = 168e6
    """Clock of the CPU load estimate (the STM32F4's 168 MHz; 216 MHz for an STM32F7)."""

    fpu_float: str | None = None
    """FPU of float images when it differs (the M7's single-precision configuration: its libm
    is then float code throughout, and the image runs on either M7 variant)."""
    emulated_reals: tuple[str, ...] | None = None
    """``casadi_real`` types the instruction-level emulator runs, when fewer than ``reals``
    (Unicorn's Cortex-M7 model faults on the FPv5 double-precision instructions)."""

    def machine_flags(self, real: str) -> tuple[str, ...]:
        """-mcpu/-mfpu/-mfloat-abi flags (hard-float ABI: floats travel in FPU registers)."""
        fpu = self.fpu_float if real == "float" and self.fpu_float else self.fpu
        return (f"-mcpu={self.cpu}", "-mthumb", f"-mfpu={fpu}", "-mfloat-abi=hard")

    def check_real(self, real: str) -> str:
        """``real`` if this target's FPU runs it, else ValueError naming the alternatives."""
        if real not in self.reals:
            raise ValueError(
                f"target {self.name} has no hardware {real} (its FPU {self.fpu} runs "
                f"{', '.join(self.reals)}); use --real {self.reals[0]} or another target"
            )
        return real

    def check_emulated(self, real: str) -> str:
        """``real`` if the emulator runs this target's image in it (after :meth:`check_real`)."""
        self.check_real(real)
        if self.emulated_reals is not None and real not in self.emulated_reals:
            raise ValueError(
                f"target {self.name} with --real {real}: the emulator's {self.name} model has no {real}-precision "
                f"FPU (it faults on those instructions), so the image cannot be measured; use --real "
                f"{self.emulated_reals[0]}, or emit the sources without --target (rled codegen --real {real})"
            )
        return real


TARGETS: dict[str, Target] = {
    "cortex-m4f": Target("cortex-m4f", "cortex-m4", "fpv4-sp-d16", ("float",), "UC_CPU_ARM_CORTEX_M4"),
    "cortex-m7": Target(
        "cortex-m7",
        "cortex-m7",
        "fpv5-d16",
        ("float", "double"),
        "UC_CPU_ARM_CORTEX_M7",
        ram_kb=256,
        clock_hz=216e6,
        double_fpu=True,
        fpu_float="fpv5-sp-d16",
        emulated_reals=("float",),
    ),
}


def get_target(name: str) -> Target:
    """The target called ``name``, or ValueError listing the known ones."""
    if name not in TARGETS:
        raise ValueError(f"unknown target {name!r}; known targets: {', '.join(TARGETS)}")
    return TARGETS[name]
