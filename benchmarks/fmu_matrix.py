"""Every FMI unit of every catalogue robot and law through ``rled fmu`` and FMPy (not part of the suite).

``python -m benchmarks.fmu_matrix [--robots ...] [--laws ...] [--fmi 3 2] [--units ...] [--work DIR] [--results FILE] [--readme]``

For each robot (two_link_benchmark, ur5, panda), law, FMI version (3, 2) and unit (controller,
closed-loop) the unit is written by the real ``rled`` entry point (``rled.studies.cli.main``), then

* validated by FMPy (``fmpy.validation.validate_fmu``: no problem may be reported, and
  ``fmpy.dump`` must read it);
* the **closed-loop unit** is simulated by ``fmpy.simulate_fmu`` over ``--horizon`` (1 s) and
  compared with ``rled simulate --sampled TS`` of the same robot and law (the library with run-time
  parameters every host run takes, also with ``--set R=<its own R>``) and with the constant-folded
  loop of the same scenario through the API (every number in the C: the independent oracle): the
  largest deviation of q, dq, I, u and e = q - qd, each column relative to its largest
  magnitude; at FMI 3 also with a parameter set through FMPy against the same number given to
  ``rled simulate``: ``plant.R`` (``--set R=...``, 1.2 x the true resistances) and, on the two-link
  arm, ``plant.load_mass`` (``--load-mass 30``);
* the **controller unit** is stepped through FMPy's low-level API for ``--steps`` samples of a
  varied input sequence against the law's CasADi function evaluated in Python (explicit Euler on
  its controller state, as the unit steps it): the largest relative deviation of u.

The oracles are the toolkit's other paths (the CLI, the folded simulator, the symbolic law), never the
unit's own earlier output. Rows are appended to ``--results`` (JSON lines) as they finish, so an
interrupted run keeps what it measured; ``--readme`` writes the table of the results file into
benchmarks/README.md between its ``fmu-matrix`` markers. Compiled libraries go to RLED_CACHE_DIR
(warm or cold: this script measures correctness, not speed; build times are recorded for context).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import shutil
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from support import closed_loop_deviations, fmu_unit  # noqa: E402  # the suite's comparison of a closed-loop unit

ROBOTS = ("two_link_benchmark", "ur5", "panda")
TS = 1e-3
START, END = "<!-- fmu-matrix:start -->", "<!-- fmu-matrix:end -->"


def _rled(*argv: str) -> None:
    """``rled ARGV`` through the real entry point; RuntimeError with its stderr unless it exits 0."""
    from rled.studies.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(list(argv))
    if code != 0:
        raise RuntimeError(f"rled {' '.join(argv)} exited {code}: {err.getvalue().strip()[-500:]}")


def _simulate(robot: str, law: str, out: Path, horizon: float, *extra: str) -> dict[str, np.ndarray]:
    _rled(
        "simulate",
        "--robot",
        robot,
        "--laws",
        law,
        "--sampled",
        repr(TS),
        "--horizon",
        repr(horizon),
        "--no-progress",
        "--out",
        str(out),
        *extra,
    )
    data = np.load(out / f"timeseries_{law}.npz")
    return {k: data[k] for k in ("t", "x", "y")}


def _folded(robot: str, law: str, horizon: float, cli_out: Path) -> dict[str, np.ndarray]:
    """The same run on the constant-folded loop (every number in the C), through the API: the
    independent oracle, now that plain ``rled simulate`` runs the unit's own library. The scenario
    is rebuilt from the API's defaults and checked against the one the CLI ran (metrics.json)."""
    from rled import robot_models
    from rled.studies.scenario.model import default_scenario
    from rled.studies.simulate.run import folded_simulators, run_scenario

    model = robot_models.load_robot(robot)
    scenario = default_scenario(model, horizon=horizon, laws=(law,), mode="sampled", sample_dt=TS)
    ran = json.loads((cli_out / "metrics.json").read_text())["scenario"]
    mine = json.loads(json.dumps(scenario.as_dict(), default=repr))
    if {k: ran.get(k) for k in mine} != mine:
        raise RuntimeError(f"the API's scenario differs from the CLI's: {mine} != {ran}")
    dynamics = robot_models.derive(model)
    result = run_scenario(scenario, dynamics, simulators=folded_simulators(scenario, dynamics)).runs[law].result
    return {"t": result.t, "x": result.x, "y": result.y}


def _closed_loop_error(result, run: dict[str, np.ndarray], n: int) -> float:
    """The unit's q, dq, I, u, e against ``rled simulate``'s (the suite's comparison, tests/support.py);
    inf when the time grids differ."""
    deviations = closed_loop_deviations(result, run, n)
    return float("inf") if deviations.pop("time") > 1e-12 else max(deviations.values())


def _inputs(k: int, n: int) -> dict[str, np.ndarray]:
    """A deterministic, varied measurement and reference sequence at sample k (n joints)."""
    t, j = k * TS, np.arange(n)
    return {
        "q": -0.5 + 0.1 * j + 0.3 * np.sin(3 * t + j),
        "dq": 0.9 * np.cos(3 * t + j),
        "I": 2.0 * np.sin(40 * t + j) - 0.2 * j,
        "qd": -0.4 + 0.1 * j + 0.1 * t,
        "dqd": 0.1 + 0.0 * j,
        "ddqd": 0.05 * t * np.cos(j),
        "dddqd": 0.05 * np.cos(j),
    }


def _controller_error(path: Path, robot: str, law: str, steps: int) -> float:
    """The unit stepped from FMPy's low-level API against the runtime-gains law in Python."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    from rled import robot_models
    from rled.studies.jobs.fmu import fmu_scenario
    from rled.studies.jobs.generate import runtime_gains_law

    r = robot_models.load_robot(robot)
    dyn = robot_models.derive(r)
    n = dyn.n
    scenario = fmu_scenario(r, law, TS, None)
    fn, parameters = runtime_gains_law(dyn, law, scenario.gains)
    values = dict(parameters.defaults)
    p = np.concatenate([np.asarray(values[name], dtype=float).ravel() for name, _ in parameters.step])
    p0 = np.concatenate([np.asarray(values[name], dtype=float).ravel() for name, _ in parameters.initial])

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    v3 = md.fmiVersion.startswith("3")
    cls = FMU3Slave if v3 else FMU2Slave
    fmu = cls(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="matrix",
    )
    setter = fmu.setFloat64 if v3 else fmu.setReal
    getter = fmu.getFloat64 if v3 else fmu.getReal

    def put(values: dict[str, np.ndarray]) -> None:
        names = [f"{k}[{i + 1}]" for k, v in values.items() for i in range(v.size)]
        setter([vr[name] for name in names], [float(x) for v in values.values() for x in v])

    fmu.instantiate()
    if not v3:
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    put(_inputs(0, n))
    fmu.exitInitializationMode()
    first = _inputs(0, n)
    xc = np.array(fn.initial_state_fn(first["q"], first["qd"], p, p0)).ravel()
    u_names = [vr[f"u[{i + 1}]"] for i in range(n)]
    worst = 0.0
    try:
        for k in range(steps):
            inputs = _inputs(k, n)
            put(inputs)
            out = fn.step(**inputs, xc=xc, p=p)
            expected = np.array(out["u"]).ravel()
            got = np.array(getter(u_names))
            scale = max(float(np.max(np.abs(expected))), 1e-300)
            worst = max(worst, float(np.max(np.abs(got - expected))) / scale)
            fmu.doStep(k * TS, TS)
            xc = xc + TS * np.array(out["dxc"]).ravel()
    finally:
        fmu.terminate()
        fmu.freeInstance()
    return worst


def run(
    robots, laws, versions, work: Path, results: Path, horizon: float, steps: int, units=("controller", "closed-loop")
) -> None:
    """Measure every (robot, law, FMI version, unit); append each row to ``results``."""
    import fmpy
    from fmpy.validation import validate_fmu

    from rled import robot_models

    for robot in robots:
        n = robot_models.load_robot(robot).n
        for law in laws:
            base = work / robot / law
            shutil.rmtree(base, ignore_errors=True)
            base.mkdir(parents=True)
            start = time.perf_counter()
            simulated = _simulate(robot, law, base / "sim", horizon)
            simulate_s = time.perf_counter() - start
            parametric = _simulate(robot, law, base / "sim-parametric", horizon, *_same_numbers(robot))
            try:
                folded: dict[str, np.ndarray] | str = _folded(robot, law, horizon, base / "sim")
            except Exception as exc:  # recorded in the rows, the matrix goes on
                folded = f"{type(exc).__name__}: {exc}"[:300]
            for fmi in versions:
                for unit in units:
                    row: dict[str, object] = {"robot": robot, "law": law, "fmi": fmi, "unit": unit, "n": n}
                    target = base / f"{unit}-{fmi}"
                    try:
                        start = time.perf_counter()
                        path = fmu_unit(robot, law, unit, fmi, target, "--sampled", repr(TS))
                        row["build_s"] = time.perf_counter() - start
                        problems = validate_fmu(str(path))
                        row["validation"] = problems
                        with contextlib.redirect_stdout(io.StringIO()):
                            fmpy.dump(str(path))
                        row["variables"] = len(fmpy.read_model_description(str(path)).modelVariables)
                        start = time.perf_counter()
                        if unit == "closed-loop":
                            result = fmpy.simulate_fmu(str(path), stop_time=horizon, output_interval=TS)
                            row["max_rel"] = _closed_loop_error(result, simulated, n)
                            row["max_rel_parametric"] = _closed_loop_error(result, parametric, n)
                            if isinstance(folded, str):
                                row["folded_error"] = folded
                            else:
                                row["max_rel_folded"] = _closed_loop_error(result, folded, n)
                            row["simulate_s"] = simulate_s
                            if fmi == versions[0]:
                                row["parameters"] = _parameter_checks(path, robot, law, n, base, horizon)
                        else:
                            row["max_rel"] = _controller_error(path, robot, law, steps)
                            row["steps"] = steps
                        row["check_s"] = time.perf_counter() - start
                    except Exception as exc:  # recorded, the matrix goes on
                        row["error"] = f"{type(exc).__name__}: {exc}"[:800]
                    with results.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                    print(json.dumps(row), flush=True)


def _same_numbers(robot: str) -> tuple[str, str]:
    """``--set R=<the robot's own R>``: the default numbers, which send ``rled simulate`` to the
    parametric loop (the unit's C) instead of the constant-folded one."""
    from rled import robot_models

    resistance = np.asarray(robot_models.load_robot(robot).actuators.R, dtype=float)
    return ("--set", "R=" + ",".join(repr(float(v)) for v in resistance))


def _parameter_checks(path: Path, robot: str, law: str, n: int, base: Path, horizon: float) -> dict[str, float]:
    """Parameters set through FMPy against the same numbers given to ``rled simulate``."""
    import fmpy

    from rled import robot_models

    r = robot_models.load_robot(robot)
    resistance = 1.2 * np.asarray(r.actuators.R, dtype=float)
    cases = {
        "R": (
            {f"plant.R[{i + 1}]": float(v) for i, v in enumerate(resistance)},
            ("--set", "R=" + ",".join(repr(float(v)) for v in resistance)),
        )
    }
    if robot_models.robot_load(robot) is not None:
        cases["load_mass"] = ({"plant.load_mass": 30.0}, ("--load-mass", "30"))
    out = {}
    for key, (values, extra) in cases.items():
        expected = _simulate(robot, law, base / f"sim-{key}", horizon, *extra)
        result = fmpy.simulate_fmu(str(path), stop_time=horizon, output_interval=TS, start_values=values)
        out[key] = _closed_loop_error(result, expected, n)
    return out


def _read(results: Path) -> list[dict]:
    rows = [json.loads(line) for line in results.read_text().splitlines() if line.strip()]
    return [r for r in rows if "robot" in r]  # not the run headers


def _fmt(x: object) -> str:
    return "—" if x is None else f"{float(x):.1e}" if float(x) else "0"  # type: ignore[arg-type]


def markdown(rows: list[dict]) -> str:
    """The results as a markdown table, one row per unit, and a one-line summary."""
    lines = [
        "| robot | law | FMI | unit | variables | FMPy validation | vs `rled simulate --sampled` | same, `--set` | "
        "vs constant-folded (API) | parameters via FMPy | build [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    passed = folded_ok = closed = 0
    for r in rows:
        if "error" in r:
            lines.append(
                f"| {r['robot']} | {r['law']} | {r['fmi']} | {r['unit']} | — | — | — | — | — | error: {r['error'][:120]} | |"
            )
            continue
        valid = "no problem" if not r["validation"] else "; ".join(map(str, r["validation"]))[:120]
        params = ", ".join(f"{k}: {_fmt(v)}" for k, v in (r.get("parameters") or {}).items()) or "—"
        checks = [r["max_rel"], *([r["max_rel_parametric"]] if "max_rel_parametric" in r else [])]
        checks += list((r.get("parameters") or {}).values())
        ok = not r["validation"] and all(v <= 1e-12 for v in checks)
        passed += ok
        if "max_rel_folded" in r:
            closed += 1
            folded_ok += r["max_rel_folded"] <= 1e-12
        folded = _fmt(r.get("max_rel_folded")) if "folded_error" not in r else f"error: {r['folded_error'][:60]}"
        lines.append(
            f"| {r['robot']} | {r['law']} | {r['fmi']} | {r['unit']} | {r['variables']} | {valid} | "
            f"{_fmt(r['max_rel'])} | {_fmt(r.get('max_rel_parametric'))} | {folded} | {params} | {r['build_s']:.1f} |"
        )
    lines.append("")
    lines.append(
        f"{passed} of {len(rows)} units pass FMPy's validation with no problem and equal their oracle to 1e-12 "
        "(the controller units: the law in Python; the closed-loop units: `rled simulate --sampled`, with the "
        "default numbers, with `--set R=<its own R>`, and with R and the load set through FMPy); "
        f"{folded_ok} of the {closed} closed-loop units also equal the constant-folded loop to 1e-12."
    )
    return "\n".join(lines)


def write_readme(rows: list[dict], readme: Path) -> None:
    """Replace the text between the README's fmu-matrix markers by the table of ``rows``."""
    text = readme.read_text()
    if START not in text or END not in text:
        raise ValueError(f"{readme} has no {START} ... {END} markers; add them where the table belongs")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{START}\n{markdown(rows)}\n{END}{tail}")


def main() -> None:
    from rled.controllers import law_names

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS))
    parser.add_argument("--laws", nargs="+", default=list(law_names()))
    parser.add_argument("--fmi", nargs="+", default=["3", "2"])
    parser.add_argument(
        "--units", nargs="+", default=["controller", "closed-loop"], choices=["controller", "closed-loop"]
    )
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--steps", type=int, default=200, help="controller samples stepped through FMPy")
    parser.add_argument("--work", type=Path, default=Path("/tmp/rled-fmu-matrix"))
    parser.add_argument("--results", type=Path, default=HERE / "results-fmu_matrix.jsonl")
    parser.add_argument("--readme", action="store_true", help="only write the results file's table into README.md")
    args = parser.parse_args()
    if args.readme:
        write_readme(_read(args.results), HERE / "README.md")
        return
    with args.results.open("a") as f:
        f.write(
            json.dumps({"machine": platform.platform(), "python": platform.python_version(), "started": time.time()})
            + "\n"
        )
    run(args.robots, args.laws, args.fmi, args.work, args.results, args.horizon, args.steps, tuple(args.units))


if __name__ == "__main__":
    main()
