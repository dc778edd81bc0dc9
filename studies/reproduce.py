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
from .report import step_halving, write_report
from .run import ScenarioRun, run_scenario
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
) -> Reproduction:
    """Run ``scenario`` (Section IV by default) and write figures, metrics.json, report.md and .npz files.

    ``dynamics``: the scenario's robot, already derived (derived here when omitted).
    """
    start = time.perf_counter()
    scenario = scenario or paper_scenario()
    make_figures = figure_set(scenario.figures)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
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
    log.info("reproduction written to %s in %.2f s", out, wall)
    return Reproduction(out_dir=out, metrics=metrics, files=tuple([*figures, *series, metrics_path, report]), wall_s=wall)
