"""The one adapter between a sweep and the simulator: a parameter set in, table rows out.

Today's public simulation API (``studies.run.run_scenario`` over ``codegen.simulator``) folds the
plant, the gains and the reference into the compiled closed loop, so every distinct parameter
set is generated and compiled anew (about 1-3 s per law on the benchmark, cached on disk by
content hash, so a repeated set or a resumed sweep reuses its library). That is correct but
slow. When the simulator takes its numbers at run time (issue 14), this module is the single
place that changes: build each law's library once per worker and pass every sample's numbers in.
Until then, what a worker process can keep is kept: the derived dynamics per robot variant.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

import robot_models
from codegen.simulator import SimulationDiverged, SimulationError
from controllers import Reference
from robot_models import ACTUATOR_FIELDS

from ..metrics import law_metrics, window_label, windows
from ..run import run_scenario
from ..scenario import Scenario, default_gains
from .spec import GAIN_DIMENSIONS, SweepSpec

log = logging.getLogger(__name__)

STATUS = ("ok", "diverged", "failed", "invalid")
"""A row's status: simulated, state diverged (time and reason kept), a function failed in C,
or parameters the model rejects (e.g. a negative resistance drawn from a normal)."""


@dataclass(frozen=True)
class SweepScenario(Scenario):
    """A scenario whose reference is stretched: q_d(t) = q_d(0) + a (q_d_base(f t) - q_d(0))."""

    amplitude_scale: float = 1.0
    frequency_scale: float = 1.0

    def build_reference(self, n: int) -> Reference:
        base = super().build_reference(n)
        a, f = self.amplitude_scale, self.frequency_scale
        if a == 1.0 and f == 1.0:
            return base
        if not (math.isfinite(a) and math.isfinite(f) and f > 0):
            raise ValueError(f"reference scales must be finite with frequency_scale > 0, got {a!r}, {f!r}")
        start = base.function(0.0)[0]
        return Reference.from_expression(f"{base.name}_a{a:g}_f{f:g}".replace(".", "p").replace("-", "m"),
                                         lambda t: start + a * (base.function(f * t)[0] - start))


def metric_columns(metrics: Sequence[str], horizon: float, n: int) -> list[str]:
    """The metric columns a sweep keeps, in table order."""
    labels = [window_label(w) for w in windows(horizon)]
    columns: list[str] = []
    for family in metrics:
        if family in ("rms_error", "max_abs_error"):
            columns += [f"{family}_deg_{label}_joint{j + 1}" for label in labels for j in range(n)]
        elif family == "max_abs_current_error":
            columns.append("max_abs_current_error_after_0.05s")
        else:
            columns.append(family)
    return columns


def _flatten(m: Mapping[str, object], metrics: Sequence[str]) -> dict[str, float]:
    row: dict[str, float] = {}
    for family in metrics:
        if family in ("rms_error", "max_abs_error"):
            for label, values in m[f"{family}_deg"].items():  # type: ignore[union-attr]
                row.update({f"{family}_deg_{label}_joint{j + 1}": float(v) for j, v in enumerate(values)})
        elif family == "max_abs_current_error":
            value = m["max_abs_current_error_after_0.05s"]
            row["max_abs_current_error_after_0.05s"] = math.nan if value is None else float(value)
        else:
            row[family] = float(m[family])  # type: ignore[arg-type]
    return row


def _rel(params: Mapping[str, float], field: str, joint: int) -> float:
    return params.get(f"rel_{field}_joint{joint + 1}", 0.0) + params.get(f"rel_{field}", 0.0)


@functools.lru_cache(maxsize=16)
def _dynamics(robot: str, load_mass: float | None, factors: tuple[tuple[float, ...], ...]) -> robot_models.Dynamics:
    """Derived dynamics of one robot variant, kept per worker process (grids repeat variants)."""
    return robot_models.derive(robot_models.load_robot(robot, **_overrides(robot, load_mass, factors)))


def _overrides(robot: str, load_mass: float | None, factors: tuple[tuple[float, ...], ...]) -> dict[str, object]:
    overrides: dict[str, object] = {} if load_mass is None else {"load_mass": load_mass}
    if any(f != 1.0 for per_field in factors for f in per_field):
        true = robot_models.load_robot(robot, **overrides).actuators
        overrides["actuators"] = robot_models.Actuators(
            **{name: getattr(true, name) * np.array(per_field) for name, per_field in zip(ACTUATOR_FIELDS, factors)})
    return overrides


def scenario_of(base: Mapping[str, object], laws: Sequence[str], params: Mapping[str, float]) -> tuple[SweepScenario, robot_models.Dynamics]:
    """The scenario and the true plant's dynamics of one sample (ValueError on rejected values)."""
    robot = str(base.get("robot", "two_link_benchmark"))
    nominal_robot = robot_models.load_robot(robot)
    n = nominal_robot.n
    load_mass = params.get("load_mass")
    # A robot without a load_mass override is refused by load_robot, naming its valid overrides.
    factors = tuple(tuple(1.0 + _rel(params, f, j) for j in range(n)) for f in ACTUATOR_FIELDS)
    dynamics = _dynamics(robot, load_mass, factors)
    gains = default_gains(nominal_robot)
    changes: dict[str, object] = {k: v for k, v in params.items() if k in GAIN_DIMENSIONS}
    if "epsilon" in base and "epsilon" not in changes:
        changes["epsilon"] = base["epsilon"]
    if "Gamma" in changes:
        changes["Gamma"] = np.full(n, changes["Gamma"])
    gains = gains.replace(**changes) if changes else gains
    fields = {k: v for k, v in base.items() if k not in ("q0_deg", "epsilon")}
    if "q0_deg" in base:
        fields["q0"] = tuple(float(np.deg2rad(v)) for v in base["q0_deg"])  # type: ignore[union-attr]
    scenario = SweepScenario(**fields, laws=tuple(laws), gains=gains,  # type: ignore[arg-type]
                             robot_overrides=_overrides(robot, load_mass, factors),
                             amplitude_scale=params.get("amplitude_scale", 1.0),
                             frequency_scale=params.get("frequency_scale", 1.0))
    return scenario, dynamics


def _failed(status: str, reason: str, columns: Sequence[str], at: float = math.nan) -> dict[str, object]:
    return {**{c: math.nan for c in columns}, "diverged": status == "diverged", "status": status,
            "diverged_at_s": at, "reason": reason}


def evaluate_sample(base: Mapping[str, object], laws: Sequence[str], metrics: Sequence[str], columns: Sequence[str],
                    params: Mapping[str, float]) -> list[dict[str, object]]:
    """One table row per law for one parameter set; a diverged or rejected sample is a row, not an error."""
    try:
        scenario, dynamics = scenario_of(base, laws, params)
    except ValueError as exc:
        return [_failed("invalid", str(exc), columns) for _ in laws]
    rows = []
    for law in laws:
        try:
            run = run_scenario(scenario.replace(laws=(law,)), dynamics=dynamics, progress=False)
        except SimulationDiverged as exc:
            rows.append(_failed("diverged", str(exc).split(";")[0], columns, at=float(exc.t)))
            continue
        except SimulationError as exc:
            rows.append(_failed("failed", str(exc), columns))
            continue
        except ValueError as exc:
            rows.append(_failed("invalid", str(exc), columns))
            continue
        values = _flatten(law_metrics(run.runs[law], scenario.horizon), metrics)
        rows.append({**values, "diverged": False, "status": "ok", "diverged_at_s": math.nan, "reason": ""})
    return rows


@dataclass(frozen=True)
class BatchTask:
    """A batch of samples for one worker: plain data, cheap to pickle."""

    base: Mapping[str, object]
    laws: tuple[str, ...]
    metrics: tuple[str, ...]
    columns: tuple[str, ...]
    samples: tuple[tuple[int, Mapping[str, float]], ...]
    batch: int


@dataclass(frozen=True)
class BatchResult:
    batch: int
    rows: list[dict[str, object]]
    wall_s: float


def evaluate_batch(task: BatchTask) -> BatchResult:
    """Evaluate every sample of a batch (runs on a Dask worker, or in-process for --workers 0)."""
    start = time.perf_counter()
    rows = []
    for index, params in task.samples:
        for law, row in zip(task.laws, evaluate_sample(task.base, task.laws, task.metrics, task.columns, params)):
            rows.append({"sample": index, "law": law, **params, **row})
    return BatchResult(batch=task.batch, rows=rows, wall_s=time.perf_counter() - start)


def spec_columns(spec: SweepSpec) -> tuple[int, list[str]]:
    """The robot's joint count and the metric columns of ``spec``."""
    n = robot_models.load_robot(str(spec.base.get("robot", "two_link_benchmark"))).n
    return n, metric_columns(spec.metrics, spec.horizon, n)
