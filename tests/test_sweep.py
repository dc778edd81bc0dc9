"""rled sweep: spec parsing, the seeded plan, the simulation adapter, Dask execution, resume, outputs."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from support import ctrl_c_as_in_a_terminal
from support import rled_command as _rled

from rled.studies.sweep import PRESETS, SpecError, load_spec, parse_toml, run_sweep, sample_plan
from rled.studies.sweep.evaluate import SweepScenario, scenario_of
from rled.studies.sweep.store import SweepStore, table_schema

TINY = """
[base]
horizon = 0.02

[sweep]
mode = "monte_carlo"
samples = 3
seed = 11
batch_size = 1
laws = ["simplified", "torque_level"]
metrics = ["rms_error", "max_abs_error", "max_abs_voltage"]

[dimensions]
load_mass = { distribution = "uniform", low = 0.0, high = 60.0 }
rel_R_joint2 = { distribution = "normal", mean = 0.0, std = 0.1 }
rel_Ke = { distribution = "log-uniform", low = 0.01, high = 0.2 }
frequency_scale = [1.0, 3.0]
"""

EVERY_FILE = (
    "results.parquet",
    "summary.json",
    "report.md",
    "sweep.json",
    "figures/box_rms_error.png",
    "figures/box_max_abs_error.png",
    "figures/fraction_diverged.png",
    "figures/error_vs_load_mass.png",
    "figures/error_vs_rel_R_joint2.png",
    "figures/error_vs_rel_Ke.png",
    "figures/error_vs_frequency_scale.png",
)


def _sweep(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([*_rled(), "sweep", *args, "--no-progress"], capture_output=True, text=True, timeout=timeout)


def _sweep_here(*args: str) -> tuple[int, str, str]:
    """``rled sweep`` in this process (same parser and error boundary; saves an interpreter start)."""
    import contextlib
    import io

    from rled.studies.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["sweep", *args, "--no-progress"])
    return code, out.getvalue(), err.getvalue()


def _rows(path: Path) -> list[dict]:
    """The table as rows, NaN made comparable (NaN != NaN would hide equal tables)."""
    rows = pq.read_table(path).to_pylist()
    return [{k: ("NaN" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


@pytest.fixture(scope="module")
def serial_sweep(tmp_path_factory):
    """The tiny spec run serially through the real `rled` entry point."""
    root = tmp_path_factory.mktemp("sweep")
    spec = root / "tiny.toml"
    spec.write_text(TINY)
    out = root / "serial"
    proc = _sweep(str(spec), "--out", str(out), "--workers", "0")
    assert proc.returncode == 0, proc.stderr
    return spec, out, proc


# --- the spec -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, names",
    [
        ("[dimensions]\nload_mas = [1.0]\n", "dimensions.load_mas"),
        (
            '[dimensions]\nload_mass = { distribution = "gamma", low = 0, high = 1 }\n',
            "dimensions.load_mass.distribution",
        ),
        ('[dimensions]\nload_mass = { distribution = "uniform", low = 5.0, high = 1.0 }\n', "dimensions.load_mass"),
        ('[dimensions]\nkappa = { distribution = "normal", mean = 8.0 }\n', "needs std"),
        ('[dimensions]\nkappa = { distribution = "log-uniform", low = 0.0, high = 1.0 }\n', "dimensions.kappa.low"),
        ("[dimensions]\nkappa = { start = 1.0, stop = 2.0 }\n", "num or step"),
        ("[dimensions]\nkappa = []\n", "dimensions.kappa is an empty list"),
        ('[dimensions]\nkappa = [1.0, "x"]\n', "dimensions.kappa[1]"),
        (
            '[sweep]\nmode = "grid"\n[dimensions]\nkappa = { distribution = "uniform", low = 1, high = 2 }\n',
            "grid needs lists",
        ),
        ('[sweep]\nlaws = ["full", "fastest"]\n', "sweep.laws[1]='fastest'"),
        ('[sweep]\nmetrics = ["rms_error", "joy"]\n', "sweep.metrics[1]='joy'"),
        ("[sweep]\nseed = -1\n", "sweep.seed"),
        ("[sweep]\nsamples = 0\n", "sweep.samples"),
        ("[sweep]\nshuffle = true\n", "sweep.shuffle"),
        ("[base]\nhorizon = -1.0\n", "base.horizon"),
        ("[base]\nhorison = 1.0\n", "base.horison"),
        ("[dimensions]\nvoltage_limt = [24.0]\n", "dimensions.voltage_limt"),
        ("[base]\ndelay = 1\n", "base.delay must be true or false"),
        ("[base]\nnoise_seed = 1.5\n", "base.noise_seed"),
        ('[sweep]\nmode = "grid"\nseed = = 3\n', "line 3"),
    ],
)
def test_malformed_spec_names_the_key_or_line(text, names):
    with pytest.raises(SpecError) as info:
        parse_toml(text, name="bad.toml")
    assert names in str(info.value) and "bad.toml" in str(info.value)


def test_presets_parse_and_need_one_library_per_law_and_reference():
    robustness = load_spec("paper-robustness")
    assert robustness.samples == 200 and robustness.horizon == 10.0
    assert robustness.laws == ("full", "simplified", "torque_level")
    names = {d.name for d in robustness.dimensions}
    assert names == {"load_mass"} | {f"rel_{f}_joint{j}" for f in ("L", "R", "Ke", "KN", "J") for j in (1, 2)}
    plan = sample_plan(robustness)
    assert all(0.0 <= s["load_mass"] <= 60.0 and abs(s["rel_R_joint1"]) <= 0.2 for s in plan)
    exact = load_spec("exact-vs-simplified")
    assert exact.laws == ("full", "simplified") and len(sample_plan(exact)) == 8
    limits = load_spec("paper-voltage-limits")
    assert [s["voltage_limit"] for s in sample_plan(limits)] == [0.0, 24.0, 48.0, 100.0, 200.0, 400.0]
    # the limit is a run-time value: one library per law for the whole grid (and for 200 robustness samples)
    from rled.studies.sweep.evaluate import sweep_variants

    assert [v.law for v, _ in sweep_variants(limits, sample_plan(limits))] == ["full", "simplified", "torque_level"]
    assert all(v.imperfections for v, _ in sweep_variants(limits, sample_plan(limits)))
    assert len(sweep_variants(robustness, plan)) == 3 and len(sweep_variants(exact, sample_plan(exact))) == 16
    assert set(PRESETS) == {"paper-robustness", "paper-voltage-limits", "exact-vs-simplified"}


# --- the plan -----------------------------------------------------------------------------------


def test_plan_is_decided_by_spec_and_seed():
    spec = parse_toml(TINY)
    assert sample_plan(spec) == sample_plan(parse_toml(TINY))
    assert sample_plan(spec) != sample_plan(spec.replace(seed=12))
    longer = sample_plan(spec.replace(samples=5))
    assert longer[:3] == sample_plan(spec), "more samples must extend the plan, not reshuffle it"


def test_plan_distributions_have_their_stated_laws():
    text = """
[sweep]
samples = 4000
seed = 3
[dimensions]
kappa = { distribution = "normal", mean = 8.0, std = 2.0 }
sigma = { distribution = "uniform", low = 0.1, high = 0.3 }
gamma = { distribution = "log-uniform", low = 1.0, high = 100.0 }
Gamma = [10.0, 20.0]
"""
    plan = sample_plan(parse_toml(text))
    kappa, sigma, gamma = (np.array([s[k] for s in plan]) for k in ("kappa", "sigma", "gamma"))
    se = 2.0 / math.sqrt(len(plan))
    assert abs(kappa.mean() - 8.0) < 4 * se and abs(kappa.std() - 2.0) < 0.1
    assert sigma.min() >= 0.1 and sigma.max() <= 0.3 and abs(sigma.mean() - 0.2) < 0.005
    log_gamma = np.log10(gamma)  # log-uniform: uniform in log10 on [0, 2], mean 1, std 2/sqrt(12)
    assert gamma.min() >= 1.0 and gamma.max() <= 100.0
    assert abs(log_gamma.mean() - 1.0) < 0.03 and abs(log_gamma.std() - 2 / math.sqrt(12)) < 0.02
    assert {s["Gamma"] for s in plan} == {10.0, 20.0}


def test_grid_is_the_product_in_spec_order():
    spec = parse_toml(
        '[sweep]\nmode = "grid"\n[dimensions]\nkappa = [1.0, 2.0]\nsigma = { start = 0.1, stop = 0.3, num = 3 }\n'
    )
    plan = sample_plan(spec)
    assert [(s["kappa"], round(s["sigma"], 12)) for s in plan] == [(k, s) for k in (1.0, 2.0) for s in (0.1, 0.2, 0.3)]
    assert len(sample_plan(spec.replace(samples=4))) == 4


# --- the adapter ----------------------------------------------------------------------------------


def test_reference_scales_against_the_closed_form():
    deg = math.pi / 180
    ref = SweepScenario(amplitude_scale=0.5, frequency_scale=3.0).build_reference(2)
    for t in (0.0, 0.3, 1.7):
        qd, dqd, ddqd, _ = ref(t)
        w = 3.0 * 1.26  # the paper's q_d = -90 deg + 52.5 deg (1 - cos 1.26 t), stretched by hand
        assert np.allclose(qd, -90 * deg + 0.5 * 52.5 * deg * (1 - math.cos(w * t)), rtol=0, atol=1e-12)
        assert np.allclose(dqd, 0.5 * 52.5 * deg * w * math.sin(w * t), rtol=0, atol=1e-12)
        assert np.allclose(ddqd, 0.5 * 52.5 * deg * w**2 * math.cos(w * t), rtol=0, atol=1e-12)


def test_adapter_maps_parameters_onto_plant_gains_and_reference():
    params = {
        "load_mass": 33.0,
        "rel_R_joint2": 0.1,
        "rel_Ke": -0.2,
        "kappa": 5.0,
        "Gamma": 7.0,
        "frequency_scale": 2.0,
    }
    scenario, dynamics = scenario_of({"horizon": 0.5, "q0_deg": [-20.0, -60.0]}, ["full"], params)
    actuators = scenario.robot_overrides["actuators"]
    assert np.allclose(actuators.R, [1.5, 1.5 * 1.1]) and np.allclose(actuators.Ke, [25.05 * 0.8, 21.07 * 0.8])
    assert np.allclose(actuators.L, [8e-5, 8e-5]) and scenario.robot_overrides["load_mass"] == 33.0
    assert scenario.gains.kappa == 5.0 and np.allclose(scenario.gains.Gamma, [7.0, 7.0])
    assert scenario.frequency_scale == 2.0 and scenario.horizon == 0.5
    assert np.allclose(np.rad2deg(scenario.q0), [-20.0, -60.0])
    assert "load 33.0 kg" in dynamics.robot.description


@pytest.mark.slow
def test_parametric_rows_match_the_constant_folded_scenario():
    """The oracle: the same sample as a constant-folded scenario (every number compiled into its C)."""
    from rled.studies.results.metrics import law_metrics
    from rled.studies.simulate.run import run_scenario
    from rled.studies.sweep.evaluate import _flatten, evaluate_sample, metric_columns

    base = {"horizon": 0.1, "q0_deg": [-20.0, -60.0]}
    params = {
        "load_mass": 33.0,
        "rel_R_joint2": 0.1,
        "rel_Ke": -0.2,
        "kappa": 5.0,
        "Gamma": 7.0,
        "frequency_scale": 2.0,
    }
    metrics = ("rms_error", "max_abs_error", "max_abs_voltage", "max_abs_current_error")
    columns = metric_columns(metrics, 0.1, 2)
    [row] = evaluate_sample(base, ["full"], metrics, columns, params)
    scenario, dynamics = scenario_of(base, ["full"], params)
    expected = _flatten(
        law_metrics(run_scenario(scenario, dynamics=dynamics, progress=False).runs["full"], 0.1), metrics
    )
    assert row["status"] == "ok"
    for column, value in expected.items():
        assert row[column] == pytest.approx(value, rel=1e-9, abs=1e-12), column


def _count_compiles(monkeypatch) -> list[str]:
    import rled.codegen.compiler

    calls: list[str] = []
    real = rled.codegen.compiler._run_compiler

    def counting(cmd, what):
        calls.append(what)
        return real(cmd, what)

    monkeypatch.setattr(rled.codegen.compiler, "_run_compiler", counting)
    return calls


@pytest.mark.slow
def test_sweep_compiles_each_library_once_and_ships_it_to_a_worker_without_cache(tmp_path, monkeypatch):
    """A cold cache: the libraries are compiled before the first batch, none after (asserted on the
    compiler calls); a worker with its own empty cache and no C compiler runs on the shipped ones."""
    from dask.distributed import LocalCluster

    import rled.studies.sweep.evaluate as evaluate

    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("RLED_BUILD_JOBS", "1")  # one compiler call per library (not one per translation unit)
    monkeypatch.setattr(evaluate, "_SIMULATORS", {})
    monkeypatch.setattr(evaluate, "_INSTALLED", set())
    calls = _count_compiles(monkeypatch)
    at_batch: list[int] = []
    real_batch = evaluate.evaluate_batch

    def recording(task, libraries=None):
        at_batch.append(len(calls))
        return real_batch(task, libraries)

    import rled.studies.sweep.runner as runner

    monkeypatch.setattr(runner, "evaluate_batch", recording)
    # the drive's voltage limit and the current noise are swept too: run-time values like the plant's
    text = (
        TINY.replace("samples = 3", "samples = 4").replace(
            '"max_abs_voltage"]', '"max_abs_voltage", "max_abs_applied_voltage", "saturated_fraction"]'
        )
        + "voltage_limit = [0.0, 60.0]\ncurrent_noise_std = [0.0, 0.3]\n"
    )
    spec = parse_toml(text, name="compile-once")
    outcome = run_sweep(spec, tmp_path / "serial", workers=0, progress=False)
    # two laws x two reference frequencies; the plant, gains, load and drive of the 4 samples are run-time values
    assert outcome.libraries == 4 and outcome.libraries_compiled == 4
    plan = sample_plan(spec)
    assert {s["voltage_limit"] for s in plan} == {0.0, 60.0}, "the seed must draw both limits"
    assert len(calls) == 4 and at_batch == [4] * 4, "a library was compiled after the tasks started"
    expected = _rows(tmp_path / "serial" / "results.parquet")

    worker_cache = tmp_path / "worker_cache"
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        scheduler_port=0,
        dashboard_address=None,
        env={"RLED_CACHE_DIR": str(worker_cache), "CC": str(tmp_path / "no-compiler")},
    ) as cluster:
        shipped = run_sweep(spec, tmp_path / "shipped", scheduler=cluster.scheduler_address, progress=False)
    assert shipped.libraries_compiled == 0 and len(calls) == 4
    assert _rows(tmp_path / "shipped" / "results.parquet") == expected
    limited = [r for r in expected if r["voltage_limit"] == 60.0]
    assert all(r["max_abs_applied_voltage"] <= 60.0 and r["saturated_fraction"] > 0 for r in limited)
    entries = sorted(p.name for p in worker_cache.iterdir() if not p.name.startswith("."))
    assert len(entries) == 4 and all(list((worker_cache / e).glob("lib*.so")) for e in entries)


# --- running ------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_sweep_writes_every_file(serial_sweep):
    spec, out, proc = serial_sweep
    for name in EVERY_FILE:
        assert (out / name).is_file(), f"{name} missing"
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 3 * 2
    columns = set(table.column_names)
    assert {
        "sample",
        "law",
        "load_mass",
        "rel_R_joint2",
        "rel_Ke",
        "frequency_scale",
        "max_abs_voltage",
        "diverged",
    } <= columns
    for j in (1, 2):
        assert {f"rms_error_deg_0.01-0.02_joint{j}", f"max_abs_error_deg_0.01-0.02_joint{j}"} <= columns
    rows = table.to_pylist()
    assert [(r["sample"], r["law"]) for r in rows] == [
        (s, law) for s in range(3) for law in ("simplified", "torque_level")
    ]
    plan = sample_plan(parse_toml(TINY))
    assert all(r["load_mass"] == plan[r["sample"]]["load_mass"] for r in rows)
    assert all(r["status"] == "ok" and np.isfinite(r["rms_error_deg_0.01-0.02_joint1"]) for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == 3 and set(summary["laws"]) == {"simplified", "torque_level"}
    assert summary["comparisons"][0]["paired_samples"] == 3
    report = (out / "report.md").read_text()
    assert "simplified vs torque-level" in report and "figures/box_rms_error.png" in report
    assert "3 samples x 2 laws" in proc.stdout


@pytest.mark.slow
def test_cluster_and_resume_give_the_identical_table(serial_sweep, tmp_path):
    spec_path, serial, _ = serial_sweep
    expected = _rows(serial / "results.parquet")
    spec = load_spec(spec_path)
    outcome = run_sweep(spec, tmp_path / "cluster", workers=2, progress=False)
    assert outcome.batches_run == 3 and outcome.cluster_start_s > 0
    assert _rows(tmp_path / "cluster" / "results.parquet") == expected
    # An interruption leaves the finished batches and nothing else; --resume evaluates the rest.
    resumed = tmp_path / "resumed"
    shutil.copytree(serial, resumed)
    for name in ("results.parquet", "summary.json", "report.md", "batches/batch_00001.parquet"):
        (resumed / name).unlink()
    shutil.rmtree(resumed / "figures")
    (resumed / "batches" / "batch_00002.parquet").write_bytes(b"half a file")  # a damaged batch is redone
    code, stdout, stderr = _sweep_here(str(spec_path), "--out", str(resumed), "--workers", "0", "--resume")
    assert code == 0, stderr
    assert "evaluated 2 of 3 batches" in stdout
    assert _rows(resumed / "results.parquet") == expected


@pytest.mark.slow
def test_scheduler_started_by_the_test_and_gain_heat_map(tmp_path):
    from dask.distributed import LocalCluster

    spec = tmp_path / "gains.toml"
    spec.write_text(
        '[base]\nhorizon = 0.01\n[sweep]\nmode = "grid"\nlaws = ["torque_level"]\n'
        "[dimensions]\nkappa = [6.0, 8.0]\nsigma = [0.2, 0.4]\n"
    )
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://", scheduler_port=0, dashboard_address=None
    ) as cluster:
        proc = _sweep(str(spec), "--out", str(tmp_path / "out"), "--scheduler", cluster.scheduler_address)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    assert (out / "figures" / "heatmap_kappa_sigma_torque_level.png").is_file()
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [(r["kappa"], r["sigma"]) for r in rows] == [(6.0, 0.2), (6.0, 0.4), (8.0, 0.2), (8.0, 0.4)]
    assert all(r["status"] == "ok" for r in rows)


@pytest.mark.slow
def test_diverging_sample_is_a_result(tmp_path):
    spec = tmp_path / "div.toml"
    # L/R 100 times smaller than the paper's: the explicit RK4 step no longer resolves the current
    # loop (the default exponential scheme integrates it exactly, so the base pins RK4).
    spec.write_text(
        '[base]\nhorizon = 0.02\nscheme = "rk4"\n[sweep]\nmode = "grid"\nlaws = ["torque_level"]\n'
        "[dimensions]\nrel_L_joint1 = [0.0, -0.99]\n"
    )
    code, _, stderr = _sweep_here(str(spec), "--out", str(tmp_path / "out"), "--workers", "0")
    assert code == 0, stderr
    ok, bad = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert ok["status"] == "ok" and not ok["diverged"]
    assert bad["diverged"] and bad["status"] == "diverged" and 0 < bad["diverged_at_s"] <= 0.02
    assert "diverged" in bad["reason"] and math.isnan(bad["rms_error_deg_0.01-0.02_joint1"])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["laws"]["torque_level"]["fraction_diverged"] == 0.5


# --- hostile cases --------------------------------------------------------------------------------


@pytest.mark.slow
def test_existing_output_and_mismatched_resume_are_refused(serial_sweep, tmp_path):
    spec, serial, _ = serial_sweep
    before = {p: p.stat().st_mtime_ns for p in serial.rglob("*")}
    code, _, stderr = _sweep_here(str(spec), "--out", str(serial), "--workers", "0")
    assert code == 2 and "already exists" in stderr and "--resume" in stderr
    code, _, stderr = _sweep_here(str(spec), "--out", str(serial), "--workers", "0", "--resume", "--samples", "4")
    assert code == 2 and "another spec or sample count" in stderr
    assert {p: p.stat().st_mtime_ns for p in serial.rglob("*")} == before
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    code, _, stderr = _sweep_here(str(spec), "--out", str(foreign), "--workers", "0", "--resume")
    assert code == 2 and "not a sweep directory" in stderr
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def test_malformed_spec_through_the_cli_writes_nothing(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text('[dimensions]\nload_mass = { distribution = "uniform", low = 1 }\n')
    code, _, stderr = _sweep_here(str(spec), "--out", str(tmp_path / "out"))
    assert code == 2 and "dimensions.load_mass" in stderr and "needs high" in stderr
    assert not (tmp_path / "out").exists()
    spec.write_text('[base]\nmode = "sampled"\n[sweep]\nsamples = 1\n')
    code, _, stderr = _sweep_here(str(spec), "--out", str(tmp_path / "out"))
    assert code == 2 and "[base]" in stderr and "sample_dt" in stderr
    assert not (tmp_path / "out").exists()
    code, _, stderr = _sweep_here("no-such-preset", "--out", str(tmp_path / "out"))
    assert code == 2 and "paper-robustness" in stderr


def test_two_sweeps_cannot_write_one_directory(tmp_path):
    spec = parse_toml(TINY)
    schema = table_schema([d.name for d in spec.dimensions], ["max_abs_voltage"])
    first = SweepStore.open(tmp_path / "out", spec, 3, [(0, 3)], schema, resume=False)
    second = SweepStore.open(tmp_path / "out", spec, 3, [(0, 3)], schema, resume=True)
    with first, pytest.raises(RuntimeError, match="another rled sweep is writing"):
        with second:
            pass
    with second:  # released with the first
        pass


@pytest.mark.slow
def test_ctrl_c_keeps_finished_batches_and_resume_completes(tmp_path, monkeypatch):
    import signal
    import time

    spec = tmp_path / "interrupt.toml"
    # A 3 s horizon: the batches run on libraries compiled before the first one, so they must be
    # long enough (a fraction of a second each) for Ctrl-C to land mid-sweep; twelve of them, since a
    # Ctrl-C can be swallowed (below) and all six of an earlier version once finished first.
    spec.write_text(
        TINY.replace("seed = 11", "seed = 9101")
        .replace('"simplified", ', "")
        .replace("samples = 3", "samples = 12")
        .replace("horizon = 0.02", "horizon = 3.0")
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*_rled(), "sweep", str(spec), "--out", str(out), "--workers", "0", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=ctrl_c_as_in_a_terminal,
    )
    first = out / "batches" / "batch_00000.parquet"
    deadline = time.monotonic() + 300
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert first.exists(), "the first batch never arrived"
    # This process only (a compiler it runs finishes). Repeated like a user's second Ctrl-C: a SIGINT
    # that lands while CasADi generates code can be swallowed by CasADi's own handler.
    while proc.poll() is None:
        os.kill(proc.pid, signal.SIGINT)
        time.sleep(1.0)
    stdout, stderr = proc.communicate(timeout=300)
    kept = sorted(p.name for p in (out / "batches").iterdir())
    # 130 from rled's handler; -SIGINT if a repeated Ctrl-C lands while it shuts down after its message.
    assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, stderr)
    assert "--resume" in stderr and not (out / "results.parquet").exists()
    assert 1 <= len(kept) < 12 and all(name.endswith(".parquet") and not name.startswith(".") for name in kept)
    before = _rows(first)
    code, stdout, stderr = _sweep_here(str(spec), "--out", str(out), "--workers", "0", "--resume")
    assert code == 0, stderr
    assert f"evaluated {12 - len(kept)} of 12 batches" in stdout
    rows = _rows(out / "results.parquet")
    assert [r["sample"] for r in rows] == list(range(12)) and rows[:1] == before
