"""A candidate's score: the sample rows of the sweep's evaluation in, objective, constraints and fitness out.

The objective is a statistic over the uncertainty samples of the worst joint's tracking error
(RMS or peak, over the last half or the whole run). Each constraint bounds the worst value over
the samples of one sample metric (peak voltage, peak current, ...). The *fitness* CMA-ES ranks
is ordered in three tiers, so that no infeasible candidate ever looks better than a feasible one:

* every sample finished and every hard constraint holds: the objective plus, per penalty
  constraint, ``weight`` x its relative excess over the limit (in the objective's unit, deg);
* every sample finished but a hard constraint fails: :data:`CONSTRAINT_TIER` x (1 + the summed
  relative excess);
* a sample diverged, failed or was rejected: :data:`DIVERGED_TIER` x (1 + the mean over the
  samples of the fraction of the horizon each failed sample did not survive); fewer and later
  failures rank better, but never above a candidate whose samples all finished.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..results.metrics import window_label, windows
from .tuning_spec import Constraint, Objective, TuneSpec

CONSTRAINT_TIER = 1e8
"""Fitness scale of a candidate that breaks a hard constraint (errors in degrees stay far below)."""

DIVERGED_TIER = 1e10
"""Fitness scale of a candidate with a failed sample: above every finished one."""

_COLUMN = {
    "max_abs_current_error": "max_abs_current_error_after_0.05s",
}


@dataclass(frozen=True)
class Outcome:
    """One candidate over the samples: the objective (NaN when a sample failed), every
    constraint's worst value, feasibility, the failed samples and the fitness CMA-ES ranks."""

    objective: float
    constraints: Mapping[str, float]
    feasible: bool
    failed_samples: int
    fitness: float


def error_columns(objective: Objective, horizon: float, n: int) -> list[str]:
    """The per-joint columns of the objective's metric and window (their maximum is the worst joint's)."""
    window = windows(horizon)[-1 if objective.window == "last" else 0]
    return [f"{objective.metric}_deg_{window_label(window)}_joint{j + 1}" for j in range(n)]


def statistic(values: np.ndarray, objective: Objective) -> float:
    """The mean, the worst case, or the CVaR at ``alpha`` (the mean of the worst ceil(alpha S) of S
    values) of finite ``values``."""
    values = np.sort(np.asarray(values, dtype=float))[::-1]
    if values.size == 0 or not np.all(np.isfinite(values)):
        return math.nan
    if objective.statistic == "mean":
        return float(values.mean())
    if objective.statistic == "worst":
        return float(values[0])
    k = max(1, math.ceil(objective.alpha * values.size - 1e-9))
    return float(values[:k].mean())


def sample_errors(rows: Sequence[Mapping[str, Any]], objective: Objective, horizon: float, n: int) -> np.ndarray:
    """The worst joint's error of each sample row (NaN where the sample did not finish)."""
    columns = error_columns(objective, horizon, n)
    out = np.full(len(rows), math.nan)
    for i, row in enumerate(rows):
        if row["status"] == "ok":
            out[i] = max(float(row[c]) for c in columns)
    return out


def constraint_value(rows: Sequence[Mapping[str, Any]], constraint: Constraint) -> float:
    """The constraint metric's worst (largest) value over the finished samples (NaN if none or any NaN)."""
    column = _COLUMN.get(constraint.metric, constraint.metric)
    values = [float(r[column]) for r in rows if r["status"] == "ok"]
    if not values or not all(math.isfinite(v) for v in values):
        return math.nan
    return max(values)


def score(rows: Sequence[Mapping[str, Any]], spec: TuneSpec, n: int) -> Outcome:
    """The outcome of one candidate from its sample rows (``evaluate.evaluate_batch``'s)."""
    horizon = spec.sweep.horizon
    constraints = {c.metric: constraint_value(rows, c) for c in spec.constraints}
    failed = [r for r in rows if r["status"] != "ok"]
    if failed or not rows:
        lost = 0.0  # the fraction of the horizon each failed sample did not survive
        for r in failed:
            at = float(r["diverged_at_s"])
            lost += 1.0 - min(max(at, 0.0), horizon) / horizon if math.isfinite(at) else 1.0
        fitness = DIVERGED_TIER * (1.0 + lost / max(len(rows), 1))
        return Outcome(math.nan, constraints, False, len(failed), fitness)
    objective = statistic(sample_errors(rows, spec.objective, horizon, n), spec.objective)
    excess = {
        c.metric: (math.inf if math.isnan(constraints[c.metric]) else max(0.0, constraints[c.metric] / c.limit - 1.0))
        for c in spec.constraints
    }
    hard = sum(excess[c.metric] for c in spec.constraints if c.mode == "constraint")
    if hard > 0:
        fitness = CONSTRAINT_TIER * (1.0 + min(hard, 1e6))
        return Outcome(objective, constraints, False, 0, fitness)
    penalty = sum(c.weight * excess[c.metric] for c in spec.constraints if c.mode == "penalty")
    return Outcome(objective, constraints, True, 0, objective + min(penalty, CONSTRAINT_TIER / 10))
