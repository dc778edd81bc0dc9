"""Hostile inputs, round two (issue 23, defect 8 and P04/P08/P09/E04): every command estimates its
work and refuses beyond a stated limit, naming the option that raises it, before building,
compiling or emulating anything. Through the installed ``rled``; each case asserts the exit
code, the one-line message, that it came back quickly, and a byte-and-mode snapshot of the
sandbox."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

PIL = ["pil", "--robot", "two_link_benchmark", "--law", "full", "--out", "p"]
CASES = [
    ("pil-horizon-1e9", [*PIL, "--horizon", "1e9"],
     r"--horizon 1e\+09 s at --sampled 0\.001 s is 1e\+12 emulated controller steps, beyond --max-steps 200000; .*raise --max-steps"),
    ("pil-sampled-1e-9", [*PIL, "--sampled", "1e-9", "--horizon", "0.05"],
     r"is 5e\+07 emulated controller steps, beyond --max-steps"),
    ("pil-raise-bound", [*PIL, "--sampled", "1", "--horizon", "1e9"], r"1e\+09 emulated controller steps.*--max-steps"),
    ("pil-sampled-zero", [*PIL, "--sampled", "0"], r"--sampled must be a positive number of seconds, got 0\.0"),
    ("pil-sampled-nan", [*PIL, "--sampled", "nan"], r"--sampled must be a positive number of seconds, got nan"),
    ("pil-horizon-negative", [*PIL, "--horizon", "-1"], r"--horizon must be a positive number of seconds, got -1\.0"),
    ("pil-sampled-above-horizon", [*PIL, "--sampled", "1", "--horizon", "0.5"], r"--sampled 1 s exceeds --horizon 0\.5 s"),
    ("pil-max-steps-zero", [*PIL, "--max-steps", "0"], r"--max-steps must be a positive integer, got 0"),
    ("pil-max-steps-small", [*PIL, "--horizon", "0.05", "--max-steps", "10"], r"is 50 emulated controller steps, beyond --max-steps 10"),
    ("verify-samples-1e8", ["verify", "--samples", "100000000"],
     r"--samples 100,000,000 exceeds --max-samples 100,000; lower --samples, or raise --max-samples"),
    ("verify-max-samples-zero", ["verify", "--max-samples", "0"], r"--max-samples must be a positive integer, got 0"),
]


def _rled() -> str:
    exe = shutil.which("rled", path=os.path.dirname(sys.executable)) or shutil.which("rled")
    assert exe, "the rled console script is not installed next to this Python"
    return exe


def snapshot(root: Path) -> dict[str, tuple]:
    return {p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else None, p.lstat().st_mode)
            for p in sorted(root.rglob("*"))}  # fmt: skip


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    root = tmp_path_factory.mktemp("bounds")

    def run(case):
        box = root / case[0]
        box.mkdir()
        (box / "notes.txt").write_text("mine\n")
        before = snapshot(box)
        start = time.monotonic()
        proc = subprocess.run([_rled(), *case[1]], capture_output=True, text=True, cwd=box, timeout=300)
        return proc, time.monotonic() - start, snapshot(box) == before

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip((c[0] for c in CASES), pool.map(run, CASES)))


@pytest.mark.parametrize("case_id, pattern", [(c[0], c[2]) for c in CASES], ids=[c[0] for c in CASES])
def test_work_is_bounded_before_it_starts(outcomes, case_id, pattern):
    proc, seconds, unchanged = outcomes[case_id]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1 and re.search(pattern, lines[0]), proc.stderr
    assert seconds < 60, f"took {seconds:.0f} s: the bound came after the work"
    assert unchanged, "the sandbox changed"
