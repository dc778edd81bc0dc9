"""Hostile inputs, round two (issue 23, defect 7 and C11): firmware commands with relative paths,
a combination the emulator cannot run, a broken cross toolchain, through the installed ``rled``.

Each case asserts the exit code, the one-line message (for failures) and a byte-and-mode
snapshot of everything in the working directory outside the target.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from support import rled_command, snapshot

pytestmark = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                                reason="arm-none-eabi-gcc missing: .ci/run installs it")  # fmt: skip

TARGET = ["codegen", "--robot", "two_link_benchmark", "--law", "torque_level", "--target", "cortex-m4f",
          "--horizon", "0.05"]  # fmt: skip


def rled(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    exe = rled_command()[0]
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=900, cwd=cwd, env=env)


def one_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def _user_files(root: Path) -> None:
    (root / "notes.txt").write_text("mine\n")
    (root / "sub").mkdir()


@pytest.mark.slow
@pytest.mark.parametrize("out", ["tgt", "sub/tgt", "./tgt"])
def test_codegen_target_with_a_relative_out_builds(tmp_path, out):
    _user_files(tmp_path)
    before = snapshot(tmp_path)
    proc = rled(*TARGET, "--out", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    target = Path(os.path.normpath(out))
    assert snapshot(tmp_path, exclude=target.as_posix()) == before
    report = json.loads((tmp_path / target / "target-report.json").read_text())
    assert report["elf"].endswith(".elf") and (tmp_path / target / report["elf"]).is_file()


@pytest.mark.slow
def test_pil_with_its_default_out_runs(tmp_path):
    _user_files(tmp_path)
    before = snapshot(tmp_path)
    proc = rled("pil", "--robot", "two_link_benchmark", "--law", "torque_level", "--sampled", "1e-3",
                "--horizon", "0.02", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert snapshot(tmp_path, exclude="rled-pil") == before
    assert json.loads((tmp_path / "rled-pil" / "metrics.json").read_text())["instructions_per_step"]["steps"] == 21


def test_m7_double_is_refused_before_building(tmp_path):
    _user_files(tmp_path)
    before = snapshot(tmp_path)
    proc = rled("-v", "codegen", "--robot", "two_link_benchmark", "--law", "simplified", "--target", "cortex-m7",
                "--real", "double", "--out", "m7", "--horizon", "0.05", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("rled")][-1]
    assert re.search(r"cortex-m7 with --real double: .*no double-precision FPU.*use --real float", line), line
    assert "arm-none-eabi-gcc" not in proc.stderr  # nothing was compiled
    assert snapshot(tmp_path) == before


@pytest.mark.slow
def test_a_broken_cross_nm_is_named_with_the_fix(tmp_path):
    """C11: gcc works, nm fails: one line naming the tool and what to do, exit 2."""
    tools = tmp_path / "tools"
    tools.mkdir()
    for tool in ("gcc", "size", "objdump"):
        (tools / f"arm-none-eabi-{tool}").symlink_to(shutil.which(f"arm-none-eabi-{tool}"))
    nm = tools / "arm-none-eabi-nm"
    nm.write_text("#!/bin/sh\necho 'nm: internal failure' >&2\nexit 3\n")
    nm.chmod(0o755)
    work = tmp_path / "work"
    work.mkdir()
    _user_files(work)
    before = snapshot(work)
    env = {**os.environ, "PATH": f"{tools}{os.pathsep}{os.environ['PATH']}"}
    proc = rled(*TARGET, "--out", "tgt", cwd=work, env=env)
    assert proc.returncode == 2, proc.stderr
    assert re.search(r"arm-none-eabi-nm failed on .*\(exit 3\): nm: internal failure; .*reinstall", one_line(proc))
    assert snapshot(work) == before
