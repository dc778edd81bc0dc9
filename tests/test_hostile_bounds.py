"""Hostile inputs, round two (issue 23, defect 8 and P04/P08/P09/E04): every command estimates its
work and refuses beyond a stated limit, naming the option that raises it, before building,
compiling or emulating anything. Through the installed ``rled``; each case asserts the exit
code, the one-line message, that it came back quickly, and a byte-and-mode snapshot of the
sandbox."""

from __future__ import annotations

import os
import re
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from support import rled_command, snapshot

PIL = ["pil", "--robot", "two_link_benchmark", "--law", "full", "--out", "p"]
CASES = [
    (
        "pil-horizon-1e9",
        [*PIL, "--horizon", "1e9"],
        r"--horizon 1e\+09 s at --sampled 0\.001 s is 1e\+12 emulated controller steps, beyond --max-steps 200000; .*raise --max-steps",
    ),
    (
        "pil-sampled-1e-9",
        [*PIL, "--sampled", "1e-9", "--horizon", "0.05"],
        r"is 5e\+07 emulated controller steps, beyond --max-steps",
    ),
    ("pil-raise-bound", [*PIL, "--sampled", "1", "--horizon", "1e9"], r"1e\+09 emulated controller steps.*--max-steps"),
    ("pil-sampled-zero", [*PIL, "--sampled", "0"], r"--sampled must be a positive number of seconds, got 0\.0"),
    ("pil-sampled-nan", [*PIL, "--sampled", "nan"], r"--sampled must be a positive number of seconds, got nan"),
    ("pil-horizon-negative", [*PIL, "--horizon", "-1"], r"--horizon must be a positive number of seconds, got -1\.0"),
    (
        "pil-sampled-above-horizon",
        [*PIL, "--sampled", "1", "--horizon", "0.5"],
        r"--sampled 1 s exceeds --horizon 0\.5 s",
    ),
    ("pil-max-steps-zero", [*PIL, "--max-steps", "0"], r"--max-steps must be a positive integer, got 0"),
    (
        "pil-max-steps-small",
        [*PIL, "--horizon", "0.05", "--max-steps", "10"],
        r"is 50 emulated controller steps, beyond --max-steps 10",
    ),
    (
        "verify-samples-1e8",
        ["verify", "--samples", "100000000"],
        r"--samples 100,000,000 exceeds --max-samples 100,000; lower --samples, or raise --max-samples",
    ),
    ("verify-max-samples-zero", ["verify", "--max-samples", "0"], r"--max-samples must be a positive integer, got 0"),
]


def _rled() -> str:
    exe = rled_command()[0]
    return exe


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


@pytest.mark.slow
@pytest.mark.parametrize("case_id, pattern", [(c[0], c[2]) for c in CASES], ids=[c[0] for c in CASES])
def test_work_is_bounded_before_it_starts(outcomes, case_id, pattern):
    proc, seconds, unchanged = outcomes[case_id]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1 and re.search(pattern, lines[0]), proc.stderr
    assert seconds < 60, f"took {seconds:.0f} s: the bound came after the work"
    assert unchanged, "the sandbox changed"


SIM = [
    "simulate",
    "--robot",
    "two_link_benchmark",
    "--laws",
    "full",
    "--horizon",
    "0.05",
    "--no-progress",
    "--out",
    "o",
]
NOISE_1E300 = (
    "[base]\nhorizon = 0.02\nnoise_dt = 1e-300\ncurrent_noise_std = 0.01\n[sweep]\nsamples = 2\n"
    'laws = ["full"]\n[dimensions]\nkappa = { distribution = "uniform", low = 6.0, high = 8.0 }\n'
)
TINY = (
    '[base]\nhorizon = 0.02\n[sweep]\nsamples = 2\nlaws = ["full"]\n[dimensions]\n'
    'kappa = { distribution = "uniform", low = 6.0, high = 8.0 }\n'
)
MESSAGES = [
    (
        "log-dt-above-horizon",
        [*SIM, "--log-dt", "1"],
        {},
        r"log_dt=1 s exceeds the horizon 0\.05 s, so nothing after the start would be logged; .*--log-dt",
    ),
    (
        "dt-1e-300",
        [*SIM, "--dt", "1e-300"],
        {},
        r"dt=1e-300 s over the horizon 0\.05 s is 5e\+298 steps, beyond the 1e\+11",
    ),
    (
        "noise-dt-zero",
        [*SIM, "--noise-dt", "0", "--current-noise", "0.01"],
        {},
        r"noise_dt must be positive and finite, got 0\.0",
    ),
    (
        "sweep-binary-spec",
        ["sweep", "bin.toml", "--out", "o", "--workers", "0"],
        {"bin.toml": bytes(range(128, 256))},
        r"sweep spec bin\.toml is not UTF-8 text \(byte 0 is 0x80\)",
    ),
    (
        "sweep-dt-1e-300",
        ["sweep", "s.toml", "--out", "o", "--workers", "0"],
        {"s.toml": TINY.replace("horizon = 0.02", "horizon = 0.02\ndt = 1e-300")},
        r"\[base\] does not make a scenario: .*2e\+298 steps",
    ),
    (
        "sweep-horizon-1e9",
        ["sweep", "s.toml", "--out", "o", "--workers", "0", "--horizon", "1e9"],
        {"s.toml": TINY},
        r"\[base\] does not make a scenario: .*dt=0\.0001 s over the horizon 1e\+09 s is 1e\+13 steps",  # the default 1e-4 s
    ),
    (
        "urdf-mass-1e300",
        ["verify", "--robot", "heavy.urdf", "--actuators", "act.json"],
        {
            "heavy.urdf": (
                '<?xml version="1.0"?><robot name="arm"><link name="base"/><link name="l1"><inertial><origin xyz="0.1 0 0"/>'
                '<mass value="1e300"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>'
                '<link name="l2"><inertial><origin xyz="0.1 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" '
                'iyy="0.02" iyz="0" izz="0.02"/></inertial></link><joint name="j1" type="revolute"><parent link="base"/>'
                '<child link="l1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="3"/></joint>'
                '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/>'
                '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="3"/></joint></robot>'
            ),
            "act.json": '{"L": [2e-4, 2e-4], "R": [0.5, 0.5], "Ke": [10, 10], "KN": [10, 10], "J": [1.0, 1.0]}',
        },
        r"joint 'j1'.*mass 1e\+300 kg is beyond 1e\+09 kg.*unit",
    ),
    (
        "urdf-inertia-1e300",
        ["verify", "--robot", "wide.urdf", "--actuators", "act.json"],
        {
            "wide.urdf": (
                '<?xml version="1.0"?><robot name="arm"><link name="base"/><link name="l1"><inertial><origin xyz="0.1 0 0"/>'
                '<mass value="1.0"/><inertia ixx="1e300" ixy="0" ixz="0" iyy="1e300" iyz="0" izz="1e300"/></inertial></link>'
                '<link name="l2"><inertial><origin xyz="0.1 0 0"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" '
                'iyy="0.02" iyz="0" izz="0.02"/></inertial></link><joint name="j1" type="revolute"><parent link="base"/>'
                '<child link="l1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="3"/></joint>'
                '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/>'
                '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="3"/></joint></robot>'
            ),
            "act.json": '{"L": [2e-4, 2e-4], "R": [0.5, 0.5], "Ke": [10, 10], "KN": [10, 10], "J": [1.0, 1.0]}',
        },
        r"joint 'j1'.*principal moment 1e\+300 kg m\^2 is beyond 1e\+09",
    ),
    (
        "urdf-fifo",
        ["verify", "--robot", "fifo.urdf", "--actuators", "act.json"],
        {
            "fifo": None,
            "act.json": '{"L": [2e-4, 2e-4], "R": [0.5, 0.5], "Ke": [10, 10], "KN": [10, 10], "J": [1.0, 1.0]}',
        },
        r"URDF file 'fifo\.urdf' is not a regular file",
    ),
    (
        "urdf-dev-zero",
        ["verify", "--robot", "zero.urdf", "--actuators", "act.json"],
        {
            "zero.urdf": "/dev/zero",
            "act.json": '{"L": [2e-4, 2e-4], "R": [0.5, 0.5], "Ke": [10, 10], "KN": [10, 10], "J": [1.0, 1.0]}',
        },
        r"URDF file 'zero\.urdf' is not a regular file",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("case_id, argv, files, pattern", MESSAGES, ids=[c[0] for c in MESSAGES])
def test_poor_messages_name_the_cause(tmp_path, case_id, argv, files, pattern):
    """Issue 23, defect 10: S22/F25, X10, F29, S27, S13/S35, A22 said something internal or nothing."""
    for name, content in files.items():
        if name == "fifo":
            os.mkfifo(tmp_path / "fifo.urdf")
        elif content == "/dev/zero":
            (tmp_path / name).symlink_to("/dev/zero")
        elif isinstance(content, bytes):
            (tmp_path / name).write_bytes(content)
        else:
            (tmp_path / name).write_text(content)
    before = snapshot(tmp_path) if "fifo" not in files else None
    proc = subprocess.run([_rled(), *argv], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1 and re.search(pattern, lines[0]), proc.stderr
    assert "Traceback" not in proc.stderr and not re.search(r"\d{25}", proc.stderr)
    if before is not None:
        assert snapshot(tmp_path) == before
