"""Adding a law is its voltage function plus one registry entry: a toy law defined here runs
through ``rled simulate`` (compiled simulator, metrics, figures, report) and ``rled codegen``
(C that compiles with strict warnings and agrees with the law) without touching any module."""

from __future__ import annotations

import json
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from rled import controllers
from rled.codegen.compiler import STRICT_FLAGS, build_shared
from rled.controllers import LawInputs, LawSpec, LawTerms
from rled.robot_models import load_robot
from rled.studies.cli import main

TOY = "toy_half_emf"


def toy_voltage(c: LawInputs) -> LawTerms:
    """u = R0 I_d + Ke0 (q' + qd') / 2: the torque-level idea with an averaged back-EMF term."""
    return LawTerms(u=c.R0 @ c.loop.Id + 0.5 * (c.Ke0 @ (c.x.dq + c.x.dqd)), dId=ca.DM.zeros(c.x.q.shape[0], 1))


@pytest.fixture()
def toy_law(monkeypatch, tmp_path):
    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    spec = LawSpec(TOY, toy_voltage, "toy law, averaged back-EMF")
    monkeypatch.setitem(controllers.laws.LAWS, TOY, spec)  # the one registry entry (removed afterwards)
    return spec


def test_registry_lists_every_law_once_with_its_properties():
    names = controllers.law_names()
    assert names == ("full", "simplified", "torque_level", "torque_level_desired_velocity", "torque_level_resistive")
    assert controllers.law_names(paper=True, main_reading=True) == ("full", "simplified", "torque_level")
    assert [controllers.law_spec(n).switches for n in names] == [True, True, False, False, False]
    assert [controllers.law_spec(n).exact_dId for n in names] == [True, False, False, False, False]
    with pytest.raises(ValueError, match="already registered"):
        controllers.register_law(controllers.law_spec("full"))
    with pytest.raises(ValueError, match="unknown state parts"):
        LawSpec("bad", toy_voltage, "bad", state_parts=("omega",))


@pytest.mark.slow
def test_toy_law_through_simulate_and_the_report(toy_law, tmp_path, capsys):
    out = tmp_path / "sim"
    rc = main(
        [
            "simulate",
            "--robot",
            "two_link_benchmark",
            "--laws",
            TOY,
            "--horizon",
            "0.02",
            "--dt",
            "1e-5",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["laws"]) == [TOY] and metrics["laws"][TOY]["final_delta_hat"] is None
    assert TOY in (out / "report.md").read_text()
    assert (out / f"diagnostics_{TOY}.png").is_file()
    # Oracle: the logged voltage is the toy formula, evaluated here in NumPy on the logged signals.
    series = np.load(out / f"timeseries_{TOY}.npz")
    n = 2
    robot = load_robot("two_link_benchmark")
    x, y = series["x"], series["y"]
    dq, u, Id, dqd = x[:, n : 2 * n], y[:, :n], y[:, n : 2 * n], y[:, 5 * n : 6 * n]
    nominal = robot.nominal_actuators
    expected = nominal.R * Id + 0.5 * nominal.Ke * (dq + dqd)
    np.testing.assert_allclose(u, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    assert list(series["output_layout"]) == list(controllers.OUTPUT_LAYOUT)


@pytest.mark.slow
def test_toy_law_through_codegen(toy_law, tmp_path, capsys):
    out = tmp_path / "c"
    rc = main(["codegen", "--robot", "two_link_benchmark", "--law", TOY, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    prefix = f"two_link_benchmark_{TOY}"
    assert {f"{prefix}.h", f"{prefix}.c", f"{prefix}_casadi.c", "example_main.c", "Makefile"} <= {
        p.name for p in out.iterdir()
    }
    library = build_shared(
        [out / f"{prefix}_casadi.c"], name=f"{prefix}_test", flags=STRICT_FLAGS, include_dirs=[out]
    ).library
    compiled = ca.external(f"{prefix}_law", str(library))
    rng = np.random.default_rng(5)
    q, dq, current, qd, dqd, ddqd, dddqd = (rng.uniform(-1, 1, 2) for _ in range(7))
    xc = rng.uniform(-1, 1, compiled.size1_in(7))
    u, _, Id, dId, Itilde, _ = (
        np.array(o).ravel() for o in compiled(q, dq, 20 * current, qd, dqd, ddqd, dddqd, xc, 1e-3)
    )
    nominal = load_robot("two_link_benchmark").nominal_actuators
    np.testing.assert_allclose(u, nominal.R * Id + 0.5 * nominal.Ke * (dq + dqd), rtol=1e-12)
    np.testing.assert_allclose(Itilde, 20 * current - Id, rtol=1e-12, atol=1e-12)
    assert np.all(dId == 0)
    if shutil.which("make"):
        proc = subprocess.run(["make", "-s", "run"], cwd=out, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0 and "status=ok" in proc.stdout, proc.stdout + proc.stderr
