"""Hostile inputs (issue 10, defects 5, 7, 8): every case through the real ``rled`` entry point.

Each case asserts the exit code (2 for a failure the user can fix), that the one-line message
names the problem (a regular expression on stderr), that no traceback escapes, and that no file
in the sandbox (the working directory, holding every input and target) changed. A second table
drives the public API with the same kinds of input. Ctrl-C gets its own test (exit 130).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from support import ctrl_c_as_in_a_terminal, rled_command

from rled import robot_models
from rled.controllers import Gains
from rled.studies.jobs.verify import load_gains
from rled.studies.results.owned_output import OutputDirError, owned_output
from rled.studies.scenario.inputs import load_actuators

URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.1 0 0"/><mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.1 0 0"/><mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="{axis}"/>
    <limit lower="-3" upper="3" effort="10" velocity="3"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="3"/></joint>
</robot>
"""
GOOD = dict(mass="1.0", ixx="0.01", iyy="0.02", izz="0.02", axis="0 0 1")
ACTUATORS = '{"L": [2e-4, 2e-4], "R": [0.5, 0.5], "Ke": [10, 10], "KN": [10, 10], "J": [1.0, 1.0]}'

FILES: dict[str, str | bytes] = {
    "arm.urdf": URDF.format(**GOOD),
    "negative_mass.urdf": URDF.format(**{**GOOD, "mass": "-1.0"}),
    "nan_mass.urdf": URDF.format(**{**GOOD, "mass": "nan"}),
    "indefinite.urdf": URDF.format(**{**GOOD, "ixx": "-0.01"}),
    "triangle.urdf": URDF.format(**{**GOOD, "ixx": "0.001", "iyy": "0.001"}),
    "zero_axis.urdf": URDF.format(**{**GOOD, "axis": "0 0 0"}),
    "malformed.urdf": "<robot name='x'><link name='a'>",
    "binary.urdf": bytes(range(256)) * 4,
    "act.json": ACTUATORS,
    "act.toml": "L = [2e-4, 2e-4]\nR = [0.5, 0.5]\nKe = [10, 10]\nKN = [10, 10]\nJ = [1.0, 1.0]\n",
    "act_three.json": ACTUATORS.replace("[1.0, 1.0]", "[1.0, 1.0, 1.0]")
    .replace("[2e-4, 2e-4]", "[2e-4, 2e-4, 2e-4]")
    .replace("[0.5, 0.5]", "[0.5, 0.5, 0.5]")
    .replace("[10, 10]", "[10, 10, 10]"),
    "act_negative_R.json": ACTUATORS.replace('"R": [0.5, 0.5]', '"R": [0.5, -0.5]'),
    "act_missing.json": '{"L": [2e-4, 2e-4], "R": [0.5, 0.5]}',
    "act_unknown.json": ACTUATORS[:-1] + ', "Kt": [1, 1]}',
    "act_string.json": ACTUATORS.replace('"R": [0.5, 0.5]', '"R": ["0.5", 0.5]'),
    "act_malformed.json": '{"L": [2e-4, ',
    "act_nan.json": ACTUATORS.replace('"R": [0.5, 0.5]', '"R": [NaN, 0.5]'),
    "act.txt": ACTUATORS,
    "act_binary.json": b"\xff\xfe\x00\x01" * 64,
    "act_nominal_bad.toml": "L = [2e-4, 2e-4]\nR = [0.5, 0.5]\nKe = [10, 10]\nKN = [10, 10]\nJ = [1.0, 1.0]\n"
    "[nominal]\nR = [0.0, 0.5]\n",
    "gains_bool.json": '{"kappa": true}',
    "gains_string.json": '{"kappa": "8"}',
    "gains_huge.json": '{"gamma": 1e308}',
    "gains_negative.toml": "sigma = -0.2\n",
    "gains_unknown.json": '{"kapa": 8}',
    "gains_malformed.toml": "kappa = = 8\n",
    "gains_binary.json": bytes(range(128, 256)) * 8,
    "gains_list.json": "[1, 2, 3]",
    "gains_short_eta.json": '{"eta": [1e-6, 1e-6]}',
    "afile": "not a directory\n",
}
DIRS = ("gains_dir.json", "dir.urdf", "foreign_out")


def _sandbox(root: Path) -> Path:
    for name, content in FILES.items():
        path = root / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    for name in DIRS:
        (root / name).mkdir()
    (root / "foreign_out" / "results.csv").write_text("1,2,3\n")
    return root


def _snapshot(root: Path) -> dict[str, tuple[bytes | None, int]]:
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[p.relative_to(root).as_posix()] = (p.read_bytes() if p.is_file() else None, st.st_mode)
    return out


RUN = ["--horizon", "0.01", "--no-progress"]
SIM = ["simulate", "--out", "out", *RUN]
REP = ["reproduce", "--out", "out", "--laws", "full", "--no-halving", *RUN]
# (id, argv, regular expression the message must match)
CLI_CASES: list[tuple[str, list[str], str]] = [
    # robots and URDFs
    ("unknown-robot", [*SIM, "--robot", "nosuch"], r"unknown robot 'nosuch'"),
    ("urdf-absent", [*SIM, "--robot", "absent.urdf", "--actuators", "act.json"], r"absent\.urdf.*does not exist"),
    ("urdf-without-actuators", [*SIM, "--robot", "arm.urdf"], r"arm\.urdf.*--actuators"),
    ("verify-urdf-without-actuators", ["verify", "--robot", "arm.urdf"], r"--actuators"),
    (
        "codegen-urdf-without-actuators",
        ["codegen", "--robot", "arm.urdf", "--law", "full", "--out", "out"],
        r"--actuators",
    ),
    (
        "urdf-malformed",
        [*SIM, "--robot", "malformed.urdf", "--actuators", "act.json"],
        r"could not parse URDF.*malformed\.urdf",
    ),
    ("urdf-binary", [*SIM, "--robot", "binary.urdf", "--actuators", "act.json"], r"binary\.urdf"),
    ("urdf-directory", [*SIM, "--robot", "dir.urdf", "--actuators", "act.json"], r"dir\.urdf"),
    (
        "urdf-negative-mass",
        [*SIM, "--robot", "negative_mass.urdf", "--actuators", "act.json"],
        r"joint 'j1'.*mass must be positive",
    ),
    (
        "urdf-nan-mass",
        ["verify", "--robot", "nan_mass.urdf", "--actuators", "act.json"],
        r"joint 'j1'.*mass must be positive and finite",
    ),
    (
        "urdf-indefinite-inertia",
        [*SIM, "--robot", "indefinite.urdf", "--actuators", "act.json"],
        r"joint 'j1'.*positive definite",
    ),
    (
        "urdf-triangle-inequality",
        [*SIM, "--robot", "triangle.urdf", "--actuators", "act.json"],
        r"joint 'j1'.*triangle inequality",
    ),
    ("urdf-zero-axis", [*SIM, "--robot", "zero_axis.urdf", "--actuators", "act.json"], r"joint 'j1'.*axis"),
    # actuators files
    (
        "actuators-absent",
        [*SIM, "--robot", "arm.urdf", "--actuators", "none.json"],
        r"actuators file none\.json does not exist",
    ),
    (
        "actuators-directory",
        [*SIM, "--robot", "arm.urdf", "--actuators", "gains_dir.json"],
        r"gains_dir\.json is not a regular file",
    ),
    ("actuators-count", [*SIM, "--robot", "arm.urdf", "--actuators", "act_three.json"], r"2 joints but 3 motors"),
    (
        "actuators-negative",
        [*SIM, "--robot", "arm.urdf", "--actuators", "act_negative_R.json"],
        r"act_negative_R\.json.*Actuators\.R.*positive",
    ),
    (
        "actuators-missing-key",
        [*SIM, "--robot", "arm.urdf", "--actuators", "act_missing.json"],
        r"missing actuator key.*Ke",
    ),
    (
        "actuators-unknown-key",
        [*SIM, "--robot", "arm.urdf", "--actuators", "act_unknown.json"],
        r"unknown actuator key 'Kt'",
    ),
    ("actuators-string", [*SIM, "--robot", "arm.urdf", "--actuators", "act_string.json"], r"'R' must be a number"),
    (
        "actuators-malformed",
        [*SIM, "--robot", "arm.urdf", "--actuators", "act_malformed.json"],
        r"act_malformed\.json: malformed JSON at line 1",
    ),
    ("actuators-nan", [*SIM, "--robot", "arm.urdf", "--actuators", "act_nan.json"], r"act_nan\.json.*NaN"),
    ("actuators-suffix", [*SIM, "--robot", "arm.urdf", "--actuators", "act.txt"], r"act\.txt.*\.json or \.toml"),
    (
        "actuators-binary",
        ["verify", "--robot", "arm.urdf", "--actuators", "act_binary.json"],
        r"act_binary\.json.*not UTF-8",
    ),
    (
        "actuators-nominal",
        ["verify", "--robot", "arm.urdf", "--actuators", "act_nominal_bad.toml"],
        r"act_nominal_bad\.toml.*Actuators\.R.*positive",
    ),
    ("actuators-wrong-robot", [*SIM, "--robot", "ur5", "--actuators", "act.json"], r"motors|joints"),
    # gains files
    ("gains-absent", ["verify", "--gains", "none.json"], r"gain file none\.json does not exist"),
    ("gains-directory", ["verify", "--gains", "gains_dir.json"], r"gains_dir\.json is not a regular file"),
    ("gains-binary", ["verify", "--gains", "gains_binary.json"], r"gains_binary\.json.*not UTF-8"),
    ("gains-bool", ["verify", "--gains", "gains_bool.json"], r"Gains\.kappa must be a number, got True"),
    ("gains-string", ["verify", "--gains", "gains_string.json"], r"Gains\.kappa must be a number, got '8'"),
    ("gains-huge", ["verify", "--gains", "gains_huge.json"], r"Gains\.gamma=1e\+308 is beyond"),
    ("gains-negative", ["verify", "--gains", "gains_negative.toml"], r"Gains\.sigma must be positive"),
    ("gains-unknown-key", ["verify", "--gains", "gains_unknown.json"], r"unknown gain key 'kapa'"),
    ("gains-malformed", ["verify", "--gains", "gains_malformed.toml"], r"gains_malformed\.toml: malformed TOML"),
    ("gains-not-an-object", ["verify", "--gains", "gains_list.json"], r"expected an object"),
    ("gains-short-vector", ["verify", "--gains", "gains_short_eta.json"], r"Gains\.eta must have 3 entries"),
    ("gains-under-a-file", ["verify", "--gains", "afile/g.json"], r"afile/g\.json does not exist"),
    # output paths
    ("out-is-a-file", ["reproduce", "--out", "afile", *RUN], r"afile exists and is not a directory"),
    (
        "out-foreign",
        ["reproduce", "--out", "foreign_out", *RUN],
        r"foreign_out is not empty and was not created by rled",
    ),
    ("out-under-a-file", ["reproduce", "--out", "afile/sub", *RUN], r"parent afile .*not a directory"),
    ("codegen-out-foreign", ["codegen", "--all", "--out", "foreign_out"], r"foreign_out .*not created by rled"),
    (
        "codegen-out-file",
        ["codegen", "--robot", "two_link_benchmark", "--law", "full", "--out", "afile"],
        r"afile exists and is not a directory",
    ),
    ("codegen-missing-args", ["codegen", "--robot", "two_link_benchmark"], r"needs --robot NAME --law LAW --out DIR"),
    # steps and horizons
    ("horizon-zero", ["reproduce", "--out", "out", "--horizon", "0"], r"horizon must be positive and finite, got 0"),
    ("horizon-negative", ["reproduce", "--out", "out", "--horizon", "-1"], r"horizon must be positive"),
    ("horizon-nan", ["reproduce", "--out", "out", "--horizon", "nan"], r"horizon must be positive and finite, got nan"),
    ("horizon-inf", ["reproduce", "--out", "out", "--horizon", "inf"], r"horizon must be positive and finite, got inf"),
    ("dt-zero", ["reproduce", "--out", "out", "--dt", "0"], r"dt must be positive"),
    (
        "dt-above-horizon",
        ["reproduce", "--out", "out", "--horizon", "0.01", "--dt", "0.5"],
        r"dt=0\.5 s exceeds the horizon 0\.01 s",
    ),
    ("log-dt-not-multiple", [*REP, "--log-dt", "1.5e-4"], r"log_dt=0\.00015 is not an integer multiple of dt"),
    ("log-dt-below-dt", ["reproduce", "--out", "out", "--log-dt", "1e-6"], r"exceeds log_dt"),
    (
        "horizon-huge",
        ["reproduce", "--out", "out", "--laws", "full", "--no-halving", "--horizon", "1e300"],
        r"steps, beyond the 1e\+11 .*--dt|--log-dt",
    ),
    ("sampled-zero", [*REP, "--sampled", "0"], r"sample_dt=0\.0 must be a positive"),
    ("epsilon-negative", [*REP, "--epsilon", "-1"], r"Gains\.epsilon must be positive"),
    ("verify-samples", ["verify", "--samples", "0"], r"--samples must be a positive integer"),
    ("verify-horizon-nan", ["verify", "--horizon", "nan"], r"horizon must be positive and finite"),
]


def _rled_exe() -> str:
    exe = rled_command()[0]
    return exe


@pytest.fixture(scope="module")
def sandbox_template(tmp_path_factory):
    return _sandbox(tmp_path_factory.mktemp("hostile"))


def test_the_table_is_large_enough():
    assert len(CLI_CASES) + len(API_CASES) >= 40 and len({c[0] for c in CLI_CASES}) == len(CLI_CASES)


@pytest.fixture(scope="module")
def cli_outcomes(sandbox_template, tmp_path_factory):
    """Every case of the table run once, concurrently (each is an independent process in its own
    sandbox copy, so the order cannot matter): the table is ~60 start-ups of the CLI, which would
    otherwise dominate the suite on a 2-core CI machine."""
    root = tmp_path_factory.mktemp("hostile-cli")

    def run(case: tuple[str, list[str], str]) -> tuple[subprocess.CompletedProcess, bool]:
        sandbox = root / case[0]
        shutil.copytree(sandbox_template, sandbox)
        before = _snapshot(sandbox)
        proc = subprocess.run([_rled_exe(), *case[1]], capture_output=True, text=True, cwd=sandbox, timeout=600)
        return proc, _snapshot(sandbox) == before

    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        return dict(zip((c[0] for c in CLI_CASES), pool.map(run, CLI_CASES), strict=False))


@pytest.mark.slow
@pytest.mark.parametrize("case_id, pattern", [(c[0], c[2]) for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_hostile_cli_input(case_id, pattern, cli_outcomes):
    proc, sandbox_unchanged = cli_outcomes[case_id]
    message = proc.stderr.strip()
    assert proc.returncode == 2, f"exit {proc.returncode}: {proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in message.splitlines() if ln.startswith("rled")]
    assert len(lines) == 1, message
    assert re.search(pattern, lines[0]), f"message does not name the problem: {lines[0]}"
    assert not re.search(r"\d{25}", message), f"an unreadable number in {message}"
    assert sandbox_unchanged, "a file in the sandbox changed"


def test_verbose_shows_the_traceback(sandbox_template, tmp_path):
    proc = subprocess.run(
        [_rled_exe(), "verify", "--gains", "gains_bool.json", "-v"],
        capture_output=True,
        text=True,
        cwd=sandbox_template,
        timeout=600,
    )
    assert proc.returncode == 2 and "Traceback" in proc.stderr and "Gains.kappa" in proc.stderr


@pytest.mark.slow
def test_ctrl_c_exits_130_and_keeps_the_previous_result(sandbox_template, tmp_path):
    sandbox = tmp_path / "sandbox"
    shutil.copytree(sandbox_template, sandbox)
    args = [_rled_exe(), "reproduce", "--out", "out", "--laws", "full", "--no-halving", "--no-progress"]
    first = subprocess.run([*args, "--horizon", "0.01"], capture_output=True, text=True, cwd=sandbox, timeout=600)
    assert first.returncode == 0, first.stderr
    before = _snapshot(sandbox)
    proc = subprocess.Popen(
        [*args, "-v", "--horizon", "30"],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=sandbox,
        preexec_fn=ctrl_c_as_in_a_terminal,
    )
    deadline = time.monotonic() + 300
    for line in proc.stderr:  # wait until the simulation runs, then press Ctrl-C
        if "simulating" in line or time.monotonic() > deadline:
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "interrupted" in err.strip().splitlines()[-1]  # -v (used to see the run start) adds the traceback
    assert _snapshot(sandbox) == before, "the interrupted run changed the previous result"


@pytest.mark.slow
def test_a_compiler_without_diagnostics_is_named(sandbox_template, tmp_path):
    env = {**os.environ, "CC": "/bin/false", "RLED_CACHE_DIR": str(tmp_path / "empty-cache")}
    proc = subprocess.run(
        [_rled_exe(), *REP], capture_output=True, text=True, cwd=sandbox_template, env=env, timeout=600
    )
    assert proc.returncode == 2, proc.stderr
    assert re.search(r"false failed on .*no diagnostics printed.*CC", proc.stderr), proc.stderr
    assert not (sandbox_template / "out").exists()


ACT = robot_models.Actuators(L=[2e-4] * 2, R=[0.5] * 2, Ke=[10.0] * 2, KN=[10.0] * 2, J=[1.0] * 2)
API_CASES: list[tuple[str, object, type[BaseException], str]] = [
    (
        "api-negative-mass",
        lambda d: robot_models.load_robot(d / "negative_mass.urdf", actuators=ACT),
        robot_models.InconsistentRobotError,
        r"joint 'j1'.*mass",
    ),
    (
        "api-from-urdf-zero-axis",
        lambda d: robot_models.from_urdf(d / "zero_axis.urdf", ACT),
        robot_models.InconsistentRobotError,
        r"axis",
    ),
    (
        "api-triangle",
        lambda d: robot_models.load_robot(str(d / "triangle.urdf"), actuators=ACT),
        robot_models.InconsistentRobotError,
        r"triangle",
    ),
    (
        "api-benchmark-negative-load",
        lambda d: robot_models.load_robot("two_link_benchmark", load_mass=-1.0),
        ValueError,
        r"load_mass",
    ),
    ("api-gains-bool", lambda d: Gains.paper().replace(kappa=True), ValueError, r"kappa must be a number"),
    (
        "api-gains-string-vector",
        lambda d: Gains.paper().replace(Gamma=["15", 15]),
        ValueError,
        r"Gamma must be a number",
    ),
    ("api-gains-huge", lambda d: Gains.paper().replace(sigma=1e300), ValueError, r"sigma=1e\+300 is beyond"),
    ("api-load-gains-binary", lambda d: load_gains(d / "gains_binary.json"), ValueError, r"not UTF-8"),
    ("api-load-gains-directory", lambda d: load_gains(d / "gains_dir.json"), ValueError, r"not a regular file"),
    ("api-load-actuators-nan", lambda d: load_actuators(d / "act_nan.json"), ValueError, r"NaN"),
    (
        "api-owned-output-foreign",
        lambda d: owned_output(d / "foreign_out", "t").__enter__(),
        OutputDirError,
        r"not created by rled",
    ),
]


@pytest.mark.parametrize("call, error, pattern", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_hostile_api_input(call, error, pattern, sandbox_template, tmp_path):
    sandbox = tmp_path / "sandbox"
    shutil.copytree(sandbox_template, sandbox)
    before = _snapshot(sandbox)
    with pytest.raises(error, match=pattern):
        call(sandbox)
    assert _snapshot(sandbox) == before


def test_the_valid_files_of_the_table_are_accepted(sandbox_template):
    """The oracle for the table: the same files without the defect load, so each case tests one defect."""
    for name in ("act.json", "act.toml"):
        true, nominal = load_actuators(sandbox_template / name)
        assert np.allclose(true.R, 0.5) and nominal is None
    robot = robot_models.load_robot(sandbox_template / "arm.urdf", actuators=true)
    assert robot.n == 2


@pytest.mark.slow
def test_a_urdf_with_an_actuators_file_runs_through_the_cli(sandbox_template, tmp_path):
    """What --help offers works: a URDF robot with motor data from JSON (verify) and TOML (codegen)."""
    sandbox = tmp_path / "sandbox"
    shutil.copytree(sandbox_template, sandbox)
    proc = subprocess.run(
        [_rled_exe(), "verify", "--robot", "arm.urdf", "--actuators", "act.json", "--json", "--samples", "16"],
        capture_output=True,
        text=True,
        cwd=sandbox,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["robot"] == "arm" and report["n"] == 2
    proc = subprocess.run(
        [
            _rled_exe(),
            "codegen",
            "--robot",
            "arm.urdf",
            "--actuators",
            "act.toml",
            "--law",
            "full",
            "--out",
            "arm_full",
        ],
        capture_output=True,
        text=True,
        cwd=sandbox,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert (sandbox / "arm_full" / "arm_full.h").is_file()
