"""``python -m benchmarks.target_resources``: firmware resources on the Cortex-M targets.

For the two-link benchmark's three laws on the Cortex-M4F (float) and the ur5 and panda float
laws on the Cortex-M7: .text of the law and of the image, static and measured stack, and the
emulated instructions per step on the states of a host sampled-mode run (1 kHz). For the
two-link laws also the bit-for-bit comparison of the emulated step with the host build of the
same C (with the host's own libm) on 1,000 random and extreme inputs, and the instructions and
stack of those steps. Prints a markdown table; not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from rled import robot_models
from rled.codegen.mcu import Emulator, HostReference, build_elf, emit_firmware
from rled.codegen.mcu.resources import probe_inputs
from rled.controllers import build_law
from rled.studies.jobs.generate import BENCHMARK_LAWS
from rled.studies.jobs.target_build import build_for_target
from rled.studies.scenario.model import arm_scenario, default_gains, paper_scenario


def bit_for_bit(law_name: str, work: Path, inputs: int = 1000) -> dict:
    """Emulated u against the host build of the same C (host libm) on random and extreme inputs."""
    robot = robot_models.load_robot("two_link_benchmark")
    dyn = robot_models.derive(robot)
    law = build_law(law_name, dyn, default_gains(robot))
    fw = emit_firmware(law, work / f"bits_{law_name}", "cortex-m4f")
    emu = Emulator(build_elf(fw))
    host = HostReference(fw)
    q0, qd0 = np.deg2rad([-30.0, -70.0]), np.zeros(2)
    emu.init(q0, qd0), host.init(q0, qd0)
    base, reals = emu.state_bytes(), host.reals()
    differ, rejected, counts, stacks = 0, 0, [], []
    for args in probe_inputs(np.random.default_rng(2026), inputs, n=2):
        emu.set_state_bytes(base)
        host.set_reals(reals)
        rc, u, call = emu.step(*args, 1e-3)
        rc_host, u_host = host.step(*args, 1e-3)
        differ += rc != rc_host or u.tobytes() != u_host.tobytes()
        rejected += rc != 0
        counts.append(call.instructions)
        stacks.append(call.stack_bytes)
    return {
        "inputs": inputs,
        "differ": differ,
        "rejected": rejected,
        "instructions_max": max(counts),
        "stack_max": max(stacks),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0, help="two-link scenario horizon [s]")
    parser.add_argument("--arm-horizon", type=float, default=1.0, help="ur5/panda scenario horizon [s]")
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="rled-target-") as tmp:
        work = Path(tmp)
        jobs = [
            ("two_link_benchmark", law, "cortex-m4f", paper_scenario(horizon=args.horizon), True)
            for law in BENCHMARK_LAWS
        ]
        for robot in ("ur5", "panda"):
            arm = arm_scenario(robot_models.load_robot(robot), horizon=args.arm_horizon)
            jobs += [(robot, law, "cortex-m7", arm, False) for law in BENCHMARK_LAWS]
        for robot, law, target, scenario, compare_bits in jobs:  # bit for bit: the laws of generated/
            start = time.perf_counter()
            built = build_for_target(robot, law, target, work / f"{robot}_{law}_{target}", scenario, real="float")
            row = {"robot": robot, **built.report, "wall_s": time.perf_counter() - start}
            if compare_bits:
                row["bit_for_bit"] = bit_for_bit(law, work)
            rows.append(row)
    print(
        "| robot | law | target | .text law / image [B] | .data / .bss [B] | stack static / measured [B] "
        "| instructions/step min / median / max | bit-for-bit differences, host libm | random+extreme: max instructions / stack [B] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ins, st, tx = r["instructions_per_step"], r["stack_bytes"], r["text_bytes"]
        bits = r.get("bit_for_bit")
        bits_cell = f"{bits['differ']} of {bits['inputs']}" if bits else "–"
        probe_cell = f"{bits['instructions_max']} / {bits['stack_max']}" if bits else "–"
        print(
            f"| {r['robot']} | {r['law']} | {r['target']} | {tx['law']} / {tx['image']} | {r['data_bytes']} / "
            f"{r['bss_bytes']} | {st['static']} / {st['measured']} | {ins['min']} / {ins['median']:g} / {ins['max']} "
            f"| {bits_cell} | {probe_cell} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
