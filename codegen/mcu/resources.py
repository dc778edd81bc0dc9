"""``target-report.json``: sizes, stack and instructions per step of a firmware image."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..emitter import write_if_changed
from .cross_build import ElfBuild
from .emulator import Emulator

CYCLE_MODEL = (
    "cycles = instructions (CPI 1: the Cortex-M4/M7 issue most integer and single-precision "
    "FPU instructions in one cycle; zero-wait-state memory; divisions, square roots, taken "
    "branches and load-use stalls cost more, so this is a lower bound of the cycles)"
)


def write_output(out_dir: Path | str, name: str, text: str) -> Path:
    """Write one output file of the target tools (the one place they write; see issue 10)."""
    path = Path(out_dir) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    write_if_changed(path, text)
    return path


EXTREME_ANGLES = (0.0, -0.0, 1e-45, -1e-39, 1e-30, 2e5, -1.6e7, 1e30, -3.4e38)
"""Joint angles beyond any robot's: zero, subnormal, past the float trig's 2^16 pi/2 range, huge."""


def probe_inputs(rng: np.random.Generator, k: int, n: int = 2) -> list[list[np.ndarray]]:
    """``k`` step inputs ``(q, dq, I, qd, dqd, ddqd, dddqd)`` of ``n`` joints for bit-for-bit and
    resource checks: uniform in [-3, 3] (currents x20); one in four scaled by 1e-3 .. 1e5 per
    entry, one in eight with :data:`EXTREME_ANGLES` as joint angles, one in sixteen scaled by
    1e-40 (subnormal floats)."""
    out = []
    for i in range(k):
        v = rng.uniform(-3, 3, 7 * n)
        if i % 4 == 3:
            v = v * 10.0 ** rng.integers(-3, 6, 7 * n)
        v[2 * n : 3 * n] = v[2 * n : 3 * n] * 20  # currents
        if i % 8 == 7:
            v[:n] = rng.choice(EXTREME_ANGLES, n)
        if i % 16 == 5:
            v = v * 1e-40
        out.append([v[j * n : (j + 1) * n] for j in range(7)])
    return out


def measure_steps(
    emulator: Emulator, samples: Iterable[Sequence[np.ndarray]], dt: float, q0, qd0
) -> tuple[np.ndarray, np.ndarray, int]:
    """Instructions and stack of one step at each sample ``(q, dq, I, qd, dqd, ddqd, dddqd, xc)``.

    The image is initialised at ``(q0, qd0)``, then for each sample its xc is set and one step
    taken. Returns (instructions, stack bytes, return codes that were not OK).
    """
    rc, init = emulator.init(q0, qd0)
    if rc != 0:
        raise RuntimeError(f"the emulated init returned {rc}")
    counts, stacks, failures = [], [], 0
    for sample in samples:
        q, dq, current, qd, dqd, ddqd, dddqd, xc = sample
        emulator.set_xc(xc)
        rc, _, call = emulator.step(q, dq, current, qd, dqd, ddqd, dddqd, dt)
        failures += rc != 0
        counts.append(call.instructions)
        stacks.append(call.stack_bytes)
    return np.array(counts), np.array(stacks), failures


def resource_report(
    build: ElfBuild, law: str, counts: np.ndarray, stacks: np.ndarray, init_stack: int = 0, samples_from: str = ""
) -> dict:
    """The report's dict (keys of issue 12): target, law, elf, text, data, bss, stack, instructions."""
    fw = build.firmware
    static = build.stack_static
    return {
        "target": fw.target.name,
        "law": law,
        "real": fw.real,
        "elf": build.elf.name,
        "text_bytes": {"law": build.law_text_bytes(), "image": build.text_bytes},
        "data_bytes": build.sections.get(".data", 0),
        "bss_bytes": build.sections.get(".bss", 0),
        "stack_bytes": {
            "static": static.get("rled_target_step"),
            "static_unknown_callees": static.get("unknown", []),
            "measured": int(max(int(stacks.max()) if stacks.size else 0, init_stack)),
        },
        "instructions_per_step": {
            "min": int(counts.min()),
            "median": float(np.median(counts)),
            "max": int(counts.max()),
            "samples": int(counts.size),
            "from": samples_from,
        },
        "clock_hz": fw.target.clock_hz,
        "cycle_model": CYCLE_MODEL,
    }


def report_table(report: dict) -> str:
    """The report as a small text table for stdout."""
    ins, st, tx = report["instructions_per_step"], report["stack_bytes"], report["text_bytes"]
    rows = [
        ("target", f"{report['target']} ({report['real']})"),
        ("law", report["law"]),
        ("elf", report["elf"]),
        (".text law / image [B]", f"{tx['law']} / {tx['image']}"),
        (".data / .bss [B]", f"{report['data_bytes']} / {report['bss_bytes']}"),
        ("stack static / measured [B]", f"{st['static']} / {st['measured']}"),
        (
            "instructions/step min/median/max",
            f"{ins['min']} / {ins['median']:g} / {ins['max']} ({ins['samples']} steps)",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def write_report(out_dir: Path | str, report: dict) -> Path:
    """``<out_dir>/target-report.json``."""
    return write_output(out_dir, "target-report.json", json.dumps(report, indent=2) + "\n")
