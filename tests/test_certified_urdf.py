"""``rled verify --certify`` on a URDF robot: the joint box comes from the URDF's limits, and the
certified suprema contain dense samples of the same functions."""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from support import run_rled

from rled import robot_models
from rled.controllers.certification import coriolis_difference
from rled.robot_models import Actuators
from rled.studies.scenario.model import default_scenario

URDF = """<?xml version="1.0"?>
<robot name="arm2">
<link name="base_link"/>
<link name="l1"><inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
<inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/><origin xyz="0 0 0"/>
<axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="100" velocity="3"/></joint>
<link name="l2"><inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
<inertia ixx="0.005" iyy="0.01" izz="0.012" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/>
<axis xyz="0 0 1"/><limit lower="-1.0" upper="2.0" effort="100" velocity="3"/></joint>
</robot>
"""
MOTORS = {"L": [2e-4, 2e-4], "R": [0.8, 0.8], "Ke": [3.0, 3.0], "KN": [3.0, 3.0], "J": [0.05, 0.1]}


@pytest.mark.slow
def test_certify_urdf_uses_its_joint_limits(tmp_path: Path):
    urdf, motors = tmp_path / "arm2.urdf", tmp_path / "motors.json"
    urdf.write_text(URDF)
    motors.write_text(json.dumps(MOTORS))
    out = run_rled("verify", "--robot", str(urdf), "--actuators", str(motors), "--certify", "--budget", "100", "--json")
    assert out.returncode == 0, out.stderr
    cert = json.loads(out.stdout)["certified"]
    assert cert["positivity"]["domain"] == "q2 in [-1, 2]"  # M depends on q2 only, limits from the URDF
    # the arm moves in a horizontal plane: the suprema depend on (q2, t) only, q2 within the URDF's [-1, 2]
    for key in ("sup_norm_B_d", "rho", "varrho"):
        (a, b), (t0, t1) = cert["bounds"][key]["worst_box"][:2]
        assert -1.0 <= a <= b <= 2.0 and 0.0 <= t0 <= t1 <= cert["bounds"]["horizon"], key
    # sup ||B_d|| over the URDF's box and [0, T] against dense samples (closed-form 2 x 2 norms)
    dyn = robot_models.derive(robot_models.load_robot(urdf, actuators=Actuators(**MOTORS)))
    Bd = coriolis_difference(dyn)
    tt = ca.SX.sym("t")
    rng = np.random.default_rng(0)
    S = 20_000
    q = np.vstack([rng.uniform(-1.5, 1.5, S), rng.uniform(-1.0, 2.0, S)])
    horizon = cert["bounds"]["horizon"]
    reference = default_scenario(dyn.robot, horizon=horizon).build_reference(2)
    dq = np.asarray(ca.Function("dq", [tt], [reference.function(tt)[1]]).map(S)(rng.uniform(0, horizon, S)))
    mats = np.moveaxis(np.asarray(Bd.map(S)(q, dq)).reshape(2, 2, -1, order="F"), 2, 0)
    sampled = float(np.linalg.norm(mats, 2, axis=(1, 2)).max())
    e = cert["bounds"]["sup_norm_B_d"]
    assert e["certified"] and sampled <= e["upper"] and math.isfinite(e["lower"])
