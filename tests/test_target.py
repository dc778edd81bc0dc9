"""codegen.mcu: the Cortex-M cross build, its double-precision audit, and its emulation.

Oracles: the host C compiler building the same portable C with the host's own libm (basic
IEEE operations round the same everywhere and the float units compute sine and cosine
themselves, so the results must agree bit for bit: a libm ``sinf`` reintroduced would differ
in the last bits on some inputs); a per-call stack paint against GCC's static call-graph
figure; the toolchain's ``nm`` for the double-precision and libm symbols.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from support import rled_command

from rled.codegen.mcu import DoublePrecisionError, Emulator, HostReference, build_elf, emit_firmware
from rled.codegen.mcu.resources import probe_inputs

pytestmark = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc missing: .ci/run installs it"
)

Q0, QD0 = np.deg2rad([-30.0, -70.0]), np.zeros(2)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def laws(derived_robot):
    from rled.controllers import build_law
    from rled.studies.scenario.model import default_gains

    robot, dyn = derived_robot("two_link_benchmark")
    return lambda name: build_law(name, dyn, default_gains(robot))


@pytest.fixture(scope="module")
def m4f(laws, tmp_path_factory):
    """The two-link laws' cortex-m4f images, each built once for the module: law -> ElfBuild."""
    root = tmp_path_factory.mktemp("m4f")
    return {
        name: build_elf(emit_firmware(laws(name), root / name, "cortex-m4f"))
        for name in ("full", "simplified", "torque_level")
    }


def same_bits(a: bytes, b: bytes) -> bool:
    """Float arrays equal bit for bit, except that any two NaNs match (the default NaN of an
    ARM FPU is positive, of x86 negative; both mean 'not a number' and the API rejects it)."""
    x, y = np.frombuffer(a, np.float32), np.frombuffer(b, np.float32)
    same = x.view(np.uint32) == y.view(np.uint32)
    return bool(np.all(same | (np.isnan(x) & np.isnan(y))))


@pytest.mark.slow
@pytest.mark.parametrize("law_name", ["full", "simplified", "torque_level"])
def test_float_image_builds_clean_without_double_and_fits(law_name, m4f):
    build = m4f[law_name]
    assert not [s for s in build.symbols if s.startswith("__aeabi_d")]
    assert not {"sinf", "cosf", "sin", "cos", "__ieee754_rem_pio2f"} & set(build.symbols)  # the unit's own trig
    assert build.text_bytes <= 10 * 1024, build.sections
    assert 0 < build.law_text_bytes() < build.text_bytes
    assert build.stack_static["rled_target_step"] <= 512
    assert set(build.stack_static["unknown"]) <= {"memset"}  # the static bound covers the law's maths
    from rled.codegen.mcu.cross_build import find_cross_tool

    listing = subprocess.run(
        [find_cross_tool("objdump"), "-d", str(build.elf)], capture_output=True, text=True, check=True
    ).stdout
    assert "vmul.f32" in listing and not re.search(r"\svfn?m[as]\.", listing)  # no fused multiply-add: as on the host
    makefile = (build.firmware.out_dir / "Makefile").read_text()
    for flag in (
        "-std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion",
        "-ffunction-sections",
        "-Wl,--gc-sections",
        "-fno-math-errno",
        "-mfpu=fpv4-sp-d16",
    ):
        assert flag in makefile, flag


def test_makefile_builds_the_same_image(laws, tmp_path):
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    fw = emit_firmware(laws("torque_level"), tmp_path / "fw", "cortex-m4f")
    build = build_elf(fw)
    made = subprocess.run(["make", "-C", str(fw.out_dir), "-B"], capture_output=True, text=True)
    assert made.returncode == 0, made.stdout + made.stderr
    from rled.codegen.mcu.cross_build import read_sections

    assert read_sections(build.elf)[".text"] == build.sections[".text"]


def test_planted_double_operation_fails_the_float_build(laws, tmp_path):
    fw = emit_firmware(laws("torque_level"), tmp_path / "fw", "cortex-m4f")
    source = fw.capi.source
    text = source.read_text()
    # Explicit casts: no warning catches this, only the symbol audit of the image.
    planted = text.replace("  s->steps++;", "  u_out[0] = (casadi_real)((double)u_out[0] * 1.0000001);\n  s->steps++;")
    assert planted != text
    source.write_text(planted)
    with pytest.raises(DoublePrecisionError, match="__aeabi_dmul"):
        build_elf(fw)
    assert not (fw.out_dir / fw.elf_name).exists()


def test_startup_sets_the_hosts_ieee_mode_and_a_flush_to_zero_image_is_refused(m4f, laws, tmp_path):
    from unicorn import arm_const

    emu = Emulator(m4f["torque_level"])
    assert emu.uc.reg_read(arm_const.UC_ARM_REG_FPSCR) & 0x03C00000 == 0  # nearest, no FZ, no DN
    fw = emit_firmware(laws("torque_level"), tmp_path / "fw", "cortex-m4f")
    startup = fw.out_dir / "startup.c"
    text = startup.read_text()
    planted = text.replace('::"r"(0u));', '::"r"(1u << 24)); /* FZ */')
    assert planted != text
    startup.write_text(planted)
    with pytest.raises(RuntimeError, match="flush-to-zero"):
        Emulator(build_elf(fw))


@pytest.mark.slow
def test_double_is_refused_on_a_float_only_fpu_and_built_on_the_m7(laws, tmp_path):
    with pytest.raises(ValueError, match="no hardware double"):
        emit_firmware(laws("torque_level"), tmp_path / "m4", "cortex-m4f", real="double")
    build = build_elf(emit_firmware(laws("torque_level"), tmp_path / "m7", "cortex-m7", real="double"))
    assert not [s for s in build.symbols if s.startswith("__aeabi_d")]  # the M7 FPU does double
    fw = emit_firmware(laws("torque_level"), tmp_path / "m7f", "cortex-m7")
    emu = Emulator(build_elf(fw))  # the single-precision M7 configuration: float libm throughout
    assert emu.init(Q0, QD0)[0] == 0 and emu.step(*probe_inputs(np.random.default_rng(3), 1)[0], 1e-3)[0] == 0
    text = fw.capi.source.read_text()
    fw.capi.source.write_text(
        text.replace("  s->steps++;", "  u_out[0] = (casadi_real)sin((double)u_out[0]);\n  s->steps++;")
    )
    with pytest.raises(DoublePrecisionError, match="sin"):
        build_elf(fw)  # and no double slips in


@pytest.mark.slow
@pytest.mark.parametrize("law_name", ["full", "simplified", "torque_level"])
def test_emulated_step_equals_host_build_bit_for_bit(law_name, m4f, tmp_path):
    """1,000 random and extreme inputs: u and the state bit for bit with the host build using the
    host's libm; every step within 1,000 instructions and 512 B of stack (exact counts)."""
    build = m4f[law_name]
    fw = build.firmware
    emu = Emulator(build)
    host = HostReference(fw)
    assert host.routed == ()
    assert emu.init(Q0, QD0)[0] == 0 and host.init(Q0, QD0) == 0
    reals = host.reals()
    assert emu.state_bytes()[: len(reals)] == reals  # init: same xc bit for bit
    base = emu.state_bytes()
    counts, stacks, accepted = [], [], 0
    for inputs in probe_inputs(np.random.default_rng(12), 1000):
        emu.set_state_bytes(base)
        host.set_reals(reals)
        rc_e, u_e, call = emu.step(*inputs, 1e-3)
        rc_h, u_h = host.step(*inputs, 1e-3)
        assert rc_e == rc_h
        assert u_e.tobytes() == u_h.tobytes(), (inputs, u_e, u_h)
        assert same_bits(emu.state_bytes()[: len(reals) - 4], host.reals()[:-4])  # xc, Id, dId, Itilde, check
        accepted += rc_e == 0
        counts.append(call.instructions)
        stacks.append(call.stack_bytes)
    assert accepted > 800  # most steps are evaluated to the end, not rejected early
    assert max(counts) <= 1000, (min(counts), np.median(counts), max(counts))
    # The static call-graph bound is complete (no libm frame): the paint must stay within it
    # plus newlib's memset, and within the 512 B of the issue.
    assert max(stacks) <= min(512, build.stack_static["rled_target_step"] + 16), max(stacks)


def test_emulated_step_on_nan_returns_the_error_code_and_keeps_the_state(m4f):
    emu = Emulator(m4f["simplified"])
    assert emu.init(Q0, QD0)[0] == 0
    inputs = probe_inputs(np.random.default_rng(1), 1)[0]
    rc, u, _ = emu.step(*inputs, 1e-3)
    assert rc == 0 and np.all(np.isfinite(u))
    before = emu.xc().tobytes()
    for field in range(7):
        bad = [v.copy() for v in inputs]
        bad[field][1] = np.nan
        rc, u, _ = emu.step(*bad, 1e-3)
        assert rc == -5 and np.all(u == 0), (field, rc, u)
        assert emu.xc().tobytes() == before  # the controller state; diagnostics hold the failed evaluation
    for dt in (0.0, -1e-3, np.nan, np.inf):
        rc, u, _ = emu.step(*inputs, dt)
        assert rc == -2 and emu.xc().tobytes() == before


@pytest.mark.slow
def test_cli_codegen_target_writes_report(tmp_path):
    exe = rled_command()[0]
    out = tmp_path / "m4"
    proc = subprocess.run(
        [
            exe,
            "codegen",
            "--robot",
            "two_link_benchmark",
            "--law",
            "torque_level",
            "--target",
            "cortex-m4f",
            "--out",
            str(out),
            "--horizon",
            "0.2",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "target-report.json").read_text())
    for key in (
        "target",
        "law",
        "elf",
        "text_bytes",
        "data_bytes",
        "bss_bytes",
        "stack_bytes",
        "instructions_per_step",
    ):
        assert key in report, key
    assert report["target"] == "cortex-m4f" and (out / report["elf"]).is_file()
    ins = report["instructions_per_step"]
    assert 0 < ins["min"] <= ins["median"] <= ins["max"] and ins["samples"] >= 100
    assert "instructions/step" in proc.stdout
    bad = subprocess.run(
        [
            exe,
            "codegen",
            "--robot",
            "two_link_benchmark",
            "--law",
            "full",
            "--target",
            "cortex-m4f",
            "--real",
            "double",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "no hardware double" in bad.stderr
