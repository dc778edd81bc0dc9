"""rled tune: the spec's refusals, the CMA-ES wiring on a known optimum, reproducibility (serial, two
workers, interrupted and resumed), compile-once, and tuned gains files that the other commands load."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from support import run_rled

from rled.studies.sweep import SpecError
from rled.studies.sweep.store import SweepStore
from rled.studies.tune import PRESETS, load_tune_spec, parse_tune_toml, run_tune
from rled.studies.tune.objective import Outcome, statistic
from rled.studies.tune.tuning import history_schema, tune_loop

TINY = """
[base]
horizon = 0.05
voltage_limit = 100.0

[dimensions]
load_mass = { distribution = "uniform", low = 0.0, high = 60.0 }
rel_R = { distribution = "uniform", low = -0.2, high = 0.2 }

[tune]
laws = ["simplified", "torque_level"]
budget = 12
samples = 4
seed = 3
popsize = 4
holdout_samples = 4

[objective]
metric = "rms_error"
statistic = "cvar"
alpha = 0.5

[constraints]
max_abs_current = { max = 200.0 }
saturated_fraction = { max = 0.5, mode = "penalty" }

[gains]
kappa = { low = 2.0, high = 40.0 }
Gamma = { low = 2.0, high = 100.0 }
sigma = { low = 0.02, high = 2.0 }
"""


CERTIFY_BUDGET = 8
"""Boxes per enclosure of the report's certified verification in the tiny tuning: far too few for the gap."""


def _tune_here(*args: str) -> tuple[int, str, str]:
    """``rled tune`` through the real parser and error boundary, in this process."""
    from rled.studies.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["tune", *args, "--no-progress"])
    return code, out.getvalue(), err.getvalue()


def _rows(path: Path) -> list[dict]:
    rows = pq.read_table(path).to_pylist()
    return [{k: ("NaN" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


@pytest.fixture(scope="module")
def serial_tune(tmp_path_factory):
    """The tiny spec tuned serially by the installed `rled` (with rled verify in the report)."""
    root = tmp_path_factory.mktemp("tune")
    spec = root / "tiny.toml"
    spec.write_text(TINY)
    out = root / "serial"
    proc = run_rled(
        "tune", str(spec), "--out", str(out), "--workers", "0", "--no-progress",
        "--certify-budget", str(CERTIFY_BUDGET),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return spec, out, proc


# --- the spec -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, names",
    [
        (
            ("kappa = { low = 2.0, high = 40.0 }", "kappa = { low = 5.0, high = 5.0 }"),
            "gains.kappa: low=5.0 is not below high=5.0",
        ),
        (
            ("kappa = { low = 2.0, high = 40.0 }", "kapa = { low = 2.0, high = 40.0 }"),
            "gains.kapa is not a tunable gain",
        ),
        (('metric = "rms_error"', 'metric = "rms_eror"'), "objective.metric='rms_eror'"),
        (("max_abs_current = {", "peak_torque = {"), "constraints.peak_torque is not a metric"),
        (('statistic = "cvar"', 'statistic = "median"'), "objective.statistic='median'"),
        (("alpha = 0.5", "alpha = 1.5"), "objective.alpha=1.5"),
        (("budget = 12", "budget = 0"), "tune.budget"),
        (
            ("[gains]", '[dimensions.kappa]\ndistribution = "uniform"\nlow = 1.0\nhigh = 2.0\n[gains]'),
            "dimensions.kappa is a gain",
        ),
        (('laws = ["simplified", "torque_level"]', 'laws = ["simplified", "fastest"]'), "tune.laws[1]='fastest'"),
    ],
)
def test_malformed_spec_names_the_key(change, names):
    old, new = change
    assert old in TINY
    with pytest.raises(SpecError) as info:
        parse_tune_toml(TINY.replace(old, new), name="bad.toml")
    assert names in str(info.value) and str(info.value).startswith("bad.toml:")


@pytest.mark.parametrize(
    "old, new, names",
    [
        ("kappa = { low = 2.0, high = 40.0 }", "kappa = { low = 40.0, high = 2.0 }", "an empty range"),
        (
            "sigma = { low = 0.02, high = 2.0 }",
            "sigmaa = { low = 0.02, high = 2.0 }",
            "gains.sigmaa is not a tunable gain",
        ),
        ('metric = "rms_error"', 'metric = "max_abs_voltage"', "objective.metric='max_abs_voltage'"),
    ],
)
def test_refused_spec_through_the_cli_is_one_line_exit_2_and_writes_nothing(tmp_path, old, new, names):
    spec = tmp_path / "bad.toml"
    spec.write_text(TINY.replace(old, new))
    code, stdout, stderr = _tune_here(str(spec), "--out", str(tmp_path / "out"), "--workers", "0")
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and stderr.startswith("rled tune: error: ") and names in stderr
    assert not (tmp_path / "out").exists()


def test_presets_parse_and_cover_the_issue():
    assert {"fair-comparison-100V", "fair-comparison-48V"} <= set(PRESETS)
    for name in PRESETS:
        spec = load_tune_spec(name)
        assert spec.budget >= 1 and spec.samples >= 1 and spec.held_out_seed != spec.seed
    for volts in (100, 48):
        spec = load_tune_spec(f"fair-comparison-{volts}V")
        assert spec.laws == ("full", "simplified", "torque_level") and spec.budget >= 200
        assert spec.sweep.base["voltage_limit"] == float(volts)
        assert {d.name for d in spec.sweep.dimensions} >= {"load_mass", "rel_R_joint1", "rel_J_joint2"}
    ur5 = [load_tune_spec(n) for n in PRESETS if load_tune_spec(n).sweep.base.get("robot") == "ur5"]
    assert ur5 and all("epsilon" in s.sweep.base or "epsilon" in s.tuned_gains() for s in ur5)


def test_statistics_against_hand_computed_values():
    spec = parse_tune_toml(TINY)
    values = np.array([1.0, 4.0, 2.0, 3.0])
    assert statistic(values, spec.objective) == 3.5  # CVaR(0.5): the mean of the worst two, (4 + 3) / 2
    mean = spec.objective.__class__(statistic="mean")
    worst = spec.objective.__class__(statistic="worst")
    assert statistic(values, mean) == 2.5 and statistic(values, worst) == 4.0
    assert math.isnan(statistic(np.array([1.0, np.nan]), mean))


# --- the optimiser wiring on a synthetic objective ---------------------------------------------------

SYNTHETIC = """
[tune]
laws = ["full"]
budget = 400
samples = 1
seed = 7
popsize = 8
[gains]
kappa = { low = 1.0, high = 100.0, scale = "log" }
gamma = { low = 1.0, high = 10.0, scale = "linear" }
sigma = { low = 0.01, high = 1.0, scale = "log" }
"""
OPTIMUM = {"kappa": 20.0, "gamma": 4.0, "sigma": 0.05}


def _synthetic(candidates):
    """A quadratic bowl in the gains' normalised coordinates, its minimum at OPTIMUM (value 0)."""
    out = []
    for _law, g in candidates:
        f = (
            math.log(g["kappa"] / OPTIMUM["kappa"]) ** 2
            + ((g["gamma"] - OPTIMUM["gamma"]) / 3.0) ** 2
            + math.log(g["sigma"] / OPTIMUM["sigma"]) ** 2
        )
        out.append(Outcome(f, {}, True, 0, f))
    return out


def _synthetic_store(spec, out, resume=False):
    total = -(-spec.budget // 8)
    return SweepStore.open(
        out,
        spec,
        spec.samples,
        [(g, g + 1) for g in range(total)],
        history_schema(spec),
        resume,
        tool="rled tune",
        rows_are_samples=False,  # a batch is a generation, as in tuning.open_state
    )


@pytest.mark.slow
def test_cma_finds_a_known_optimum_and_a_resumed_search_replays_it(tmp_path):
    spec = parse_tune_toml(SYNTHETIC)
    with _synthetic_store(spec, tmp_path / "full") as store:
        assert tune_loop(spec, store, _synthetic, progress=False) == (50, 400)
        history = store.results().to_pylist()
    best = min(history, key=lambda r: r["fitness"])
    for name, value in OPTIMUM.items():
        assert best[name] == pytest.approx(value, rel=1e-3), name
    assert best["fitness"] < 1e-6
    # interrupted after 5 generations, then resumed: the same candidates, bit for bit
    calls = {"n": 0}

    def interrupted(candidates):
        calls["n"] += 1
        if calls["n"] > 5:
            raise KeyboardInterrupt
        return _synthetic(candidates)

    with _synthetic_store(spec, tmp_path / "part") as store, pytest.raises(KeyboardInterrupt):
        tune_loop(spec, store, interrupted, progress=False)
    with _synthetic_store(spec, tmp_path / "part", resume=True) as store:
        assert tune_loop(spec, store, _synthetic, progress=False) == (45, 360)
        assert store.results().to_pylist() == history


@pytest.mark.slow
def test_every_law_searches_with_the_same_random_stream(tmp_path):
    """Common random numbers: two laws on the same landscape (the synthetic bowl ignores the law) get
    the same candidates and fitness, generation by generation, so a gap between tuned laws is the
    laws', not the optimiser seed's (full and simplified track within 1e-6 deg at equal gains)."""
    spec = parse_tune_toml(SYNTHETIC.replace('laws = ["full"]', 'laws = ["full", "simplified"]').replace("400", "24"))
    with _synthetic_store(spec, tmp_path / "crn") as store:
        tune_loop(spec, store, _synthetic, progress=False)
        rows = store.results().to_pylist()
    per_law = {
        law: [{k: v for k, v in r.items() if k != "law"} for r in rows if r["law"] == law]
        for law in ("full", "simplified")
    }
    assert len(per_law["full"]) == 24 and per_law["full"] == per_law["simplified"]
    assert len({r["kappa"] for r in per_law["full"]}) == 24  # a search, not one point repeated


# --- the real thing, tiny --------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_tune_writes_every_file(serial_tune):
    spec_path, out, proc = serial_tune
    spec = load_tune_spec(spec_path)
    for name in (
        "history.parquet",
        "comparison.parquet",
        "summary.json",
        "report.md",
        "rled-manifest.json",
        "figures/convergence.png",
        "figures/heldout_errors.png",
        "figures/error_vs_peak_voltage.png",
        "tuned-gains/simplified.toml",
        "tuned-gains/torque_level.toml",
    ):
        assert (out / name).is_file(), name
    history = pq.read_table(out / "history.parquet")
    assert history.column_names[:6] == ["law", "generation", "candidate", "kappa", "Gamma", "sigma"]
    assert {"objective", "max_abs_current", "saturated_fraction", "feasible", "fitness"} <= set(history.column_names)
    rows = history.to_pylist()
    assert sorted((r["law"], r["candidate"]) for r in rows) == [(law, c) for law in spec.laws for c in range(12)]
    for r in rows:  # every candidate inside its box
        for g in spec.gains[r["law"]]:
            assert g.low <= r[g.name] <= g.high
    comparison = pq.read_table(out / "comparison.parquet").to_pylist()
    assert sorted({(r["law"], r["gain_set"]) for r in comparison}) == [
        (law, s) for law in spec.laws for s in ("paper", "tuned")
    ]
    assert sorted(r["sample"] for r in comparison if r["law"] == "simplified" and r["gain_set"] == "tuned") == [
        0,
        1,
        2,
        3,
    ]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["held_out"]["samples"] == 4 and "winner" in summary["held_out"]
    # the summary's best is the history's least-fitness feasible row
    for law in spec.laws:
        best = min((r for r in rows if r["law"] == law and r["feasible"]), key=lambda r: r["fitness"])
        assert summary["best"][law]["gains"] == {g.name: best[g.name] for g in spec.gains[law]}
    report = (out / "report.md").read_text()
    assert "Winner on the held-out samples" in report and "rled verify" in report and "(13)" in report
    manifest = json.loads((out / "rled-manifest.json").read_text())
    assert "history.parquet" in manifest["files"] and not any(f.startswith("state/") for f in manifest["files"])
    assert "evaluated 3 of 3 generations" in proc.stdout


@pytest.mark.slow
def test_two_workers_and_an_interrupted_resume_give_the_identical_history(serial_tune, tmp_path, monkeypatch):
    spec_path, serial, _ = serial_tune
    expected = _rows(serial / "history.parquet")
    code, stdout, stderr = _tune_here(
        str(spec_path), "--out", str(tmp_path / "cluster"), "--workers", "2", "--no-verify"
    )
    assert code == 0, stderr
    assert _rows(tmp_path / "cluster" / "history.parquet") == expected
    assert _rows(tmp_path / "cluster" / "comparison.parquet") == _rows(serial / "comparison.parquet")
    # Ctrl-C in the second generation: the first is kept, nothing else is written
    import rled.studies.tune.tuning as runner

    real, calls = runner.score, {"n": 0}

    def interrupting(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 8 + 3:  # generation 0 is 2 laws x 4 candidates
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, "score", interrupting)
    out = tmp_path / "resumed"
    code, _, stderr = _tune_here(str(spec_path), "--out", str(out), "--workers", "0", "--no-verify")
    assert code == 130 and "--resume" in stderr
    assert sorted(p.name for p in (out / "state" / "batches").iterdir()) == ["batch_00000.parquet"]
    assert not (out / "history.parquet").exists() and not (out / "report.md").exists()
    monkeypatch.setattr(runner, "score", real)
    code, stdout, stderr = _tune_here(str(spec_path), "--out", str(out), "--workers", "0", "--no-verify", "--resume")
    assert code == 0, stderr
    assert "evaluated 2 of 3 generations" in stdout
    assert _rows(out / "history.parquet") == expected
    assert _rows(out / "comparison.parquet") == _rows(serial / "comparison.parquet")
    # a resumed, complete tuning replays everything and simulates nothing
    shutil.rmtree(out / "figures")
    code, stdout, stderr = _tune_here(str(spec_path), "--out", str(out), "--workers", "0", "--no-verify", "--resume")
    assert code == 0 and "evaluated 0 of 3 generations" in stdout and (out / "figures" / "convergence.png").is_file()


@pytest.mark.slow
def test_existing_output_and_mismatched_resume_are_refused(serial_tune, tmp_path):
    spec_path, serial, _ = serial_tune
    before = {p: p.stat().st_mtime_ns for p in serial.rglob("*")}
    code, _, stderr = _tune_here(str(spec_path), "--out", str(serial), "--workers", "0")
    assert code == 2 and "already exists" in stderr and "--resume" in stderr
    code, _, stderr = _tune_here(str(spec_path), "--out", str(serial), "--workers", "0", "--resume", "--budget", "16")
    assert code == 2 and "another spec" in stderr
    assert {p: p.stat().st_mtime_ns for p in serial.rglob("*")} == before
    code, _, stderr = _tune_here(str(spec_path), "--out", str(tmp_path / "none"), "--workers", "0", "--resume")
    assert code == 2 and "not a directory of rled tune" in stderr


@pytest.mark.slow
def test_every_tuned_gains_file_loads_in_simulate_as_the_same_gains_set_one_by_one(serial_tune, tmp_path):
    from rled.studies.jobs.verify import load_gains

    _, out, _ = serial_tune
    files = sorted((out / "tuned-gains").glob("*.toml"))
    assert [f.stem for f in files] == ["simplified", "torque_level"]
    for f in files:
        gains = load_gains(f)  # complete on its own: no base needed
        data = tomllib.loads(f.read_text())
        assert gains.kappa == data["kappa"] and list(gains.Gamma) == data["Gamma"]
        law = f.stem
        by_file = run_rled(
            "simulate", "--robot", "two_link_benchmark", "--laws", law, "--horizon", "0.02",
            "--gains", str(f), "--out", str(tmp_path / f"{law}-file"), "--no-progress",
        )  # fmt: skip
        assert by_file.returncode == 0, by_file.stderr
        # the oracle: the same numbers given one by one with --set
        sets = [
            f"--set=kappa={gains.kappa!r}",
            f"--set=sigma={gains.sigma!r}",
            "--set=Gamma=" + ",".join(repr(float(v)) for v in gains.Gamma),
        ]
        by_set = run_rled(
            "simulate", "--robot", "two_link_benchmark", "--laws", law, "--horizon", "0.02", *sets,
            "--out", str(tmp_path / f"{law}-set"), "--no-progress",
        )  # fmt: skip
        assert by_set.returncode == 0, by_set.stderr
        a = json.loads((tmp_path / f"{law}-file" / "metrics.json").read_text())["laws"][law]
        b = json.loads((tmp_path / f"{law}-set" / "metrics.json").read_text())["laws"][law]
        assert a["rms_error_deg"] == b["rms_error_deg"] and a["max_abs_voltage"] == b["max_abs_voltage"]
    bad = tmp_path / "bad.toml"
    bad.write_text("kapa = 3.0\n")
    proc = run_rled("simulate", "--robot", "two_link_benchmark", "--gains", str(bad), "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "unknown gain key 'kapa'" in proc.stderr and not (tmp_path / "x").exists()


@pytest.mark.slow
def test_no_compilation_after_the_first_candidate(tmp_path, monkeypatch):
    """A cold cache: one library per law, compiled before the first candidate, none after."""
    import rled.codegen.compiler
    import rled.studies.sweep.evaluate as evaluate
    import rled.studies.sweep.runner as sweep_runner

    monkeypatch.setenv("RLED_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("RLED_BUILD_JOBS", "1")  # one compiler call per library
    monkeypatch.setattr(evaluate, "_SIMULATORS", {})
    monkeypatch.setattr(evaluate, "_INSTALLED", set())
    calls: list[str] = []
    real_compile = rled.codegen.compiler._run_compiler
    monkeypatch.setattr(
        rled.codegen.compiler, "_run_compiler", lambda cmd, what: (calls.append(what), real_compile(cmd, what))[1]
    )
    at_task: list[int] = []
    real_batch = sweep_runner.evaluate_batch

    def recording(task, libraries=None):
        at_task.append(len(calls))
        return real_batch(task, libraries)

    monkeypatch.setattr(sweep_runner, "evaluate_batch", recording)
    spec = parse_tune_toml(TINY.replace("horizon = 0.05", "horizon = 0.01"), name="compile-once")
    outcome = run_tune(spec, tmp_path / "out", workers=0, progress=False)
    assert outcome.libraries == 2 and outcome.libraries_compiled == 2
    assert len(calls) == 2, calls
    assert len(at_task) == 2 * 12 + 2 * 2 * 4 and set(at_task) == {2}, (
        "a library was compiled after the first candidate"
    )


@pytest.mark.slow
def test_reproduce_takes_a_tuned_gains_file(serial_tune, tmp_path):
    _, out, _ = serial_tune
    f = out / "tuned-gains" / "torque_level.toml"
    data = tomllib.loads(f.read_text())
    proc = run_rled(
        "reproduce", "--laws", "torque_level", "--horizon", "0.02", "--no-halving", "--gains", str(f),
        "--set", "sigma=0.5", "--out", str(tmp_path / "r"), "--no-progress",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    scenario = json.loads((tmp_path / "r" / "metrics.json").read_text())["scenario"]
    # the file's gains run at run time, --set on top of them
    assert scenario["parameters"]["kappa"] == data["kappa"] and scenario["parameters"]["Gamma"] == data["Gamma"]
    assert scenario["parameters"]["sigma"] == 0.5


@pytest.mark.slow
def test_the_reports_certified_findings_are_what_the_certified_api_returns(serial_tune):
    """Each tuned gains file, certified again by the function `rled verify --certify` uses: the report says
    certified exactly where the certificate proves it, and an exhausted budget is never called certified."""
    from rled import robot_models
    from rled.studies.jobs.verify import load_gains, verify
    from rled.studies.scenario.model import default_scenario

    _, out, _ = serial_tune
    summary = json.loads((out / "summary.json").read_text())
    report_md = (out / "report.md").read_text()
    robot = robot_models.load_robot("two_link_benchmark")
    dyn = robot_models.derive(robot)
    scenario = default_scenario(robot, horizon=0.05)
    exhausted = 0
    for f in sorted((out / "tuned-gains").glob("*.toml")):
        facts = summary["checks"][f.stem]
        cert = verify(dyn, gains=load_gains(f), scenario=scenario, certify=True, budget=CERTIFY_BUDGET).certificate
        assert cert is not None and cert.budget == CERTIFY_BUDGET
        decisions = {
            "P > 0 over the joint box": cert.positivity.P_definite,
            "Q > 0 over the joint box": cert.positivity.Q_definite,
        }
        for key, d in decisions.items():
            text = facts[key]
            expected = {
                True: "certified positive definite",
                False: "certified NOT positive definite",
                None: "budget ran out",
            }
            assert text.startswith(expected[d.holds]), (key, text, d.status)
            exhausted += d.holds is None
        for lv in cert.levels:
            text = facts[f"({lv.equation})"]
            if not lv.certified:
                exhausted += 1
                assert text.startswith("budget ran out") and "not certified" in text, text
                assert "holds" not in text and "fails" not in text
            else:
                assert text.startswith("holds with certified bounds" if lv.inside else "fails with certified bounds")
            assert f"level {lv.level:.4g}" in text and f"margin {lv.margin:.4g}" in text
        assert f"{cert.boxes} boxes" in facts["certificate"]
        assert ("every enclosure reached the gap" in facts["certificate"]) == cert.certified
        for key, text in facts.items():
            assert f"  - {key}: " in report_md and (str(text) in report_md or isinstance(text, bool))
    assert exhausted > 0, "the tiny budget should leave findings undecided (the test would be vacuous)"


@pytest.mark.parametrize(
    "option, value, names",
    [("--certify-budget", "0", "--certify-budget must be a positive number of boxes"),
     ("--certify-gap", "-1", "--certify-gap must be a positive relative gap")],
)  # fmt: skip
def test_a_bad_certify_option_is_refused_with_one_line(tmp_path, option, value, names):
    code, _, stderr = _tune_here("fair-comparison-48V", "--out", str(tmp_path / "x"), option, value)
    assert code == 2 and names in stderr and len(stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def _held_out_rows(law: str, gain_set: str, errors, currents, saturated) -> list[dict]:
    """Comparison rows of one law and gain set: the tiny spec's error columns, both joints alike."""
    from rled.studies.tune.objective import error_columns

    spec = parse_tune_toml(TINY, name="rows")
    columns = error_columns(spec.objective, spec.sweep.horizon, 2)
    return [
        {"law": law, "gain_set": gain_set, "sample": i, "status": "ok", "diverged_at_s": math.nan,
         **dict.fromkeys(columns, e), "max_abs_current": a, "saturated_fraction": f, "max_abs_voltage": 50.0}
        for i, (e, a, f) in enumerate(zip(errors, currents, saturated, strict=True))
    ]  # fmt: skip


@pytest.mark.parametrize("torque_current", [250.0, 150.0])
def test_the_held_out_winner_is_judged_as_tuned_hard_limits_and_penalties_included(torque_current):
    """By hand: simplified errs 1 deg (CVaR 0.5 of four equal values) and saturates 60 % on one sample
    (limit 50 %, weight 1: penalty 0.6/0.5 - 1 = 0.2), so scores 1.2; torque_level errs 0.5 deg but
    draws 250 A on one sample (hard limit 200 A): infeasible, never the winner; at 150 A it wins."""
    import pyarrow as pa

    from rled.studies.tune.outputs import held_out_summary

    spec = parse_tune_toml(TINY, name="held-out")
    four = [150.0] * 4
    rows = (
        _held_out_rows("simplified", "tuned", [1.0] * 4, four, [0.1, 0.6, 0.2, 0.0])
        + _held_out_rows("simplified", "paper", [3.0] * 4, four, [0.0] * 4)
        + _held_out_rows("torque_level", "tuned", [0.5] * 4, [150.0, 150.0, torque_current, 150.0], [0.0] * 4)
        + _held_out_rows("torque_level", "paper", [2.0] * 4, four, [0.0] * 4)
    )
    held = held_out_summary(spec, 2, pa.Table.from_pylist(rows))
    simplified, torque = held["rows"]["simplified"]["tuned"], held["rows"]["torque_level"]["tuned"]
    assert simplified["feasible"] and simplified["objective"] == 1.0
    assert simplified["score"] == pytest.approx(1.2, rel=1e-12)
    if torque_current > 200.0:
        assert not torque["feasible"] and torque["score"] is None and torque["objective"] == 0.5
        assert held["winner"] == {"law": "simplified", "score": simplified["score"], "objective": 1.0}
        (bad,) = held["infeasible"]
        assert bad["law"] == "torque_level" and list(bad["broken"]) == ["max_abs_current"]
        assert bad["broken"]["max_abs_current"]["worst"] == 250.0
        assert bad["broken"]["max_abs_current"]["fraction_over"] == 0.25
    else:
        assert torque["feasible"] and torque["score"] == 0.5 and held["infeasible"] == []
        assert held["winner"]["law"] == "torque_level" and held["winner"]["runner_up"] == "simplified"
        assert held["winner"]["ratio_runner_up_over_winner"] == pytest.approx(1.2 / 0.5, rel=1e-12)


def test_a_sweep_base_on_another_robot_takes_that_robots_study():
    """The ur5 preset's samples start from the ur5 study's q(0) and reference, not the two-link arm's."""
    from rled import robot_models
    from rled.studies.scenario.model import default_scenario
    from rled.studies.sweep.evaluate import _scenario_fields

    study = default_scenario(robot_models.load_robot("ur5"))
    fields = _scenario_fields(load_tune_spec("ur5-boundary-layer").sweep.base)
    assert fields["q0"] == study.q0 and len(fields["q0"]) == 6 and fields["reference"] == study.reference
    assert "q0" not in _scenario_fields({"horizon": 1.0})  # the paper's arm: the Scenario's own default
