"""codegen.target: the Cortex-M cross build, its double-precision audit, and its emulation.

Oracles: the host C compiler building the same portable C (basic IEEE operations round the
same everywhere, and the law's libm calls are routed to the image's own libm, so the results
must agree bit for bit); a per-call stack paint against GCC's static call-graph figure; the
toolchain's ``nm`` for the double-precision symbols.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from codegen.target import DoublePrecisionError, Emulator, HostReference, build_elf, emit_firmware

pytestmark = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                                reason="arm-none-eabi-gcc missing: .ci/run installs it")  # fmt: skip

Q0, QD0 = np.deg2rad([-30.0, -70.0]), np.zeros(2)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def laws(derived_robot):
    from controllers import build_law
    from studies.scenario import default_gains

    robot, dyn = derived_robot("two_link_benchmark")
    return lambda name: build_law(name, dyn, default_gains(robot))


def random_inputs(rng: np.random.Generator, k: int) -> list[list[np.ndarray]]:
    """Random inputs, one in four scaled by 1e-3 .. 1e5 per entry (extreme values)."""
    out = []
    for i in range(k):
        v = rng.uniform(-3, 3, 14)
        if i % 4 == 3:
            v = v * 10.0 ** rng.integers(-3, 6, 14)
        v[4:6] = v[4:6] * 20  # currents
        out.append([v[2 * j : 2 * j + 2] for j in range(7)])
    return out


def same_bits(a: bytes, b: bytes) -> bool:
    """Float arrays equal bit for bit, except that any two NaNs match (the default NaN of an
    ARM FPU is positive, of x86 negative; both mean 'not a number' and the API rejects it)."""
    x, y = np.frombuffer(a, np.float32), np.frombuffer(b, np.float32)
    same = x.view(np.uint32) == y.view(np.uint32)
    return bool(np.all(same | (np.isnan(x) & np.isnan(y))))


@pytest.mark.parametrize("law_name", ["full", "simplified", "torque_level"])
def test_float_image_builds_clean_without_double_and_fits(law_name, laws, tmp_path):
    fw = emit_firmware(laws(law_name), tmp_path / "fw", "cortex-m4f")
    build = build_elf(fw)
    assert not [s for s in build.symbols if s.startswith("__aeabi_d")]
    assert {"sinf", "cosf"} <= set(build.symbols) and "sin" not in build.symbols
    assert build.text_bytes <= 10 * 1024, build.sections
    assert 0 < build.law_text_bytes() < build.text_bytes
    assert build.stack_static["rled_target_step"] <= 512
    makefile = (tmp_path / "fw" / "Makefile").read_text()
    for flag in ("-std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion",
                 "-ffunction-sections", "-Wl,--gc-sections", "-fno-math-errno", "-mfpu=fpv4-sp-d16"):
        assert flag in makefile, flag  # fmt: skip


def test_makefile_builds_the_same_image(laws, tmp_path):
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    fw = emit_firmware(laws("torque_level"), tmp_path / "fw", "cortex-m4f")
    build = build_elf(fw)
    made = subprocess.run(["make", "-C", str(fw.out_dir), "-B"], capture_output=True, text=True)
    assert made.returncode == 0, made.stdout + made.stderr
    from codegen.target.build import read_sections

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


def test_double_is_refused_on_a_float_only_fpu_and_built_on_the_m7(laws, tmp_path):
    with pytest.raises(ValueError, match="no hardware double"):
        emit_firmware(laws("torque_level"), tmp_path / "m4", "cortex-m4f", real="double")
    build = build_elf(emit_firmware(laws("torque_level"), tmp_path / "m7", "cortex-m7", real="double"))
    assert not [s for s in build.symbols if s.startswith("__aeabi_d")]  # the M7 FPU does double
    fw = emit_firmware(laws("torque_level"), tmp_path / "m7f", "cortex-m7")
    emu = Emulator(build_elf(fw))  # the single-precision M7 configuration: float libm throughout
    assert emu.init(Q0, QD0)[0] == 0 and emu.step(*random_inputs(np.random.default_rng(3), 1)[0], 1e-3)[0] == 0
    text = fw.capi.source.read_text()
    fw.capi.source.write_text(text.replace("  s->steps++;", "  u_out[0] = (casadi_real)sin((double)u_out[0]);\n  s->steps++;"))
    with pytest.raises(DoublePrecisionError, match="sin"):
        build_elf(fw)  # and no double slips in


def test_emulated_step_equals_host_build_bit_for_bit(laws, tmp_path):
    fw = emit_firmware(laws("full"), tmp_path / "fw", "cortex-m4f")
    emu = Emulator(build_elf(fw))
    host = HostReference(fw, libm=emu)
    assert set(host.routed) == {"sinf", "cosf"}
    assert emu.init(Q0, QD0)[0] == 0 and host.init(Q0, QD0) == 0
    reals = host.reals()
    assert emu.state_bytes()[: len(reals)] == reals  # init: same xc bit for bit
    base = emu.state_bytes()
    rng = np.random.default_rng(12)
    stacks = []
    for k, inputs in enumerate(random_inputs(rng, 300)):
        emu.set_state_bytes(base)
        host.set_reals(reals)
        rc_e, u_e, call = emu.step(*inputs, 1e-3)
        rc_h, u_h = host.step(*inputs, 1e-3)
        assert rc_e == rc_h
        assert u_e.tobytes() == u_h.tobytes(), (inputs, u_e, u_h)
        assert same_bits(emu.state_bytes()[: len(reals) - 4], host.reals()[:-4])  # xc, Id, dId, Itilde, check
        if k % 4 != 3:  # moderate inputs; huge angles take newlib's Payne-Hanek path (~680 B)
            stacks.append(call.stack_bytes)
    static = build_elf(fw).stack_static["rled_target_step"]
    # The paint sees the law's frames plus libm's (sinf/cosf: no static figure), so never less
    # than the static frames of the law's path.
    assert static <= max(stacks) <= 512


def test_emulated_step_on_nan_returns_the_error_code_and_keeps_the_state(laws, tmp_path):
    fw = emit_firmware(laws("simplified"), tmp_path / "fw", "cortex-m4f")
    emu = Emulator(build_elf(fw))
    assert emu.init(Q0, QD0)[0] == 0
    inputs = random_inputs(np.random.default_rng(1), 1)[0]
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


def test_cli_codegen_target_writes_report(tmp_path):
    exe = shutil.which("rled", path=os.path.dirname(sys.executable)) or shutil.which("rled")
    out = tmp_path / "m4"
    proc = subprocess.run([exe, "codegen", "--robot", "two_link_benchmark", "--law", "torque_level",
                           "--target", "cortex-m4f", "--out", str(out), "--horizon", "0.2"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "target-report.json").read_text())
    for key in ("target", "law", "elf", "text_bytes", "data_bytes", "bss_bytes", "stack_bytes",
                "instructions_per_step"):
        assert key in report, key  # fmt: skip
    assert report["target"] == "cortex-m4f" and (out / report["elf"]).is_file()
    ins = report["instructions_per_step"]
    assert 0 < ins["min"] <= ins["median"] <= ins["max"] and ins["samples"] >= 100
    assert "instructions/step" in proc.stdout
    bad = subprocess.run([exe, "codegen", "--robot", "two_link_benchmark", "--law", "full", "--target",
                          "cortex-m4f", "--real", "double", "--out", str(tmp_path / "x")],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "no hardware double" in bad.stderr
