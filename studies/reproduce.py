"""The main job: reproduce Section IV — run, step-halving check, metrics, figures, report."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import robot_models
from controllers import law_spec

from .convergence import convergence_order
from .figures import diagnostic_figures, figure_set, save_timeseries
from .metrics import scenario_metrics
from .outputs import check_target, owned_output
from .report import step_halving, write_report
from .run import ScenarioDiverged, ScenarioRun, run_scenario
from .scenario import Scenario, paper_scenario

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Reproduction:
    """What a reproduction wrote, and its metrics."""

    out_dir: Path
    metrics: dict
    files: tuple[Path, ...]
    wall_s: float


def reproduce(
    out_dir: str | Path = "rled-reproduce",
    scenario: Scenario | None = None,
    halving: bool = True,
    progress: bool | None = None,
    dynamics: robot_models.Dynamics | None = None,
    force: bool = False,
    command: str = "rled reproduce",
) -> Reproduction:
    """Run ``scenario`` (Section IV by default) and write figures, metrics.json, report.md and .npz files.

    ``dynamics``: the scenario's robot, already derived (derived here when omitted).

    ``out_dir`` is written as an owned output directory (:mod:`studies.outputs`): checked before
    the run, assembled aside and moved into place complete, with ``rled-manifest.json``.
    """
    start = time.perf_counter()
    scenario = scenario or paper_scenario()
    target = check_target(out_dir, force)
    diverged: ScenarioDiverged | None = None
    with owned_output(target, command, force=force) as staging:
        try:
            metrics, files, wall = _run_and_write(scenario, dynamics, staging, halving, progress, start)
        except ScenarioDiverged as exc:
            diverged = exc
            files = _write_diverged(exc, staging)
    if diverged is not None:
        completed = list(diverged.completed.runs)
        diverged.args = (
            f"{diverged.args[0]}; wrote {'the completed law(s) ' + ', '.join(completed) + ' and ' if completed else ''}"
            f"the partial log of {diverged.law!r} (timeseries_{diverged.law}_partial.npz, divergence.json) to {target}",
        )
        raise diverged
    files = tuple(target / p.relative_to(staging) for p in files)
    log.info("reproduction written to %s in %.2f s", target, wall)
    return Reproduction(out_dir=target, metrics=metrics, files=files, wall_s=wall)


def _write_diverged(exc: ScenarioDiverged, out: Path) -> list[Path]:
    """What a diverged scenario still tells: the completed laws' metrics and logs, the partial log."""
    files = save_timeseries(exc.completed, out)
    partial = save_timeseries(ScenarioRun(exc.completed.scenario, exc.completed.dynamics, {exc.law: exc.partial}, 0.0), out)
    for path in partial:
        files.append(path.rename(path.with_name(f"{path.stem}_partial{path.suffix}")))
    metrics = scenario_metrics(exc.completed)
    metrics["diverged"] = {"law": exc.law, "t": float(exc.t), "step": int(exc.step), "message": str(exc),
                           "completed_laws": list(exc.completed.runs), "logged_rows": int(exc.result.t.size)}  # fmt: skip
    path = out / "divergence.json"
    path.write_text(json.dumps(metrics, indent=2))
    return [*files, path]


def _run_and_write(
    scenario: Scenario,
    dynamics: robot_models.Dynamics | None,
    out: Path,
    halving: bool,
    progress: bool | None,
    start: float,
) -> tuple[dict, list[Path], float]:
    make_figures = figure_set(scenario.figures)
    run: ScenarioRun = run_scenario(scenario, dynamics=dynamics, progress=progress)
    metrics = scenario_metrics(run)
    halving_result = None
    if halving:
        half = run_scenario(scenario.replace(dt=scenario.dt / 2), dynamics=run.dynamics, progress=progress)
        halving_result = step_halving(metrics, scenario_metrics(half), scenario.horizon)
        metrics["step_halving"] = halving_result
        law = next((name for name in scenario.laws if law_spec(name).exact_dId), scenario.laws[0])
        convergence = convergence_order(scenario, run.dynamics, law=law)
        metrics["convergence"] = convergence.as_dict()
    figures = make_figures(run, out)
    figures += diagnostic_figures(run, out)
    series = save_timeseries(run, out)
    wall = time.perf_counter() - start
    metrics["wall_s"] = wall
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2))
    report = write_report(out / "report.md", run, metrics, halving_result, figures, wall)
    return metrics, [*figures, *series, metrics_path, report], wall
