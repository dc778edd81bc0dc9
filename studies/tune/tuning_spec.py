"""The tuning specification: a sweep's base and uncertainty, the gains to search, the objective.

A spec is a TOML file (read with :mod:`tomllib`) or a preset name (:mod:`.tuning_presets`)::

    [base]                       # any of the sweep's BASE_FIELDS (drive limits, sensors, robot, ...)
    horizon = 10.0
    voltage_limit = 100.0

    [dimensions]                 # the uncertainty, drawn like a Monte Carlo sweep's
    load_mass = { distribution = "uniform", low = 0.0, high = 60.0 }
    rel_R = { distribution = "uniform", low = -0.2, high = 0.2 }

    [tune]
    laws = ["full", "simplified", "torque_level"]
    budget = 200                 # candidates per law (--budget)
    samples = 20                 # uncertainty samples every candidate is run on (--samples)
    seed = 2026                  # the samples' plan and CMA-ES (one random stream, shared by every law)
    holdout_samples = 100        # fresh samples of the comparison (default: 2 x samples)
    holdout_seed = 2027          # default: seed + 1
    popsize = 8                  # candidates per CMA-ES generation (default: 4 + 3 ln(d))
    sigma0 = 0.25                # initial step in the normalised [0, 1] coordinates of every gain

    [objective]
    metric = "rms_error"         # or "max_abs_error": the worst joint's tracking error [deg]
    window = "last"              # "last" (the second half of the run) or "whole"
    statistic = "cvar"           # "mean", "worst" or "cvar" over the samples
    alpha = 0.2                  # CVaR: the mean of the worst 20 % of the samples

    [constraints]                # a sample metric's worst value over the samples, at most `max`
    max_abs_voltage = { max = 400.0, mode = "penalty", weight = 1.0 }
    saturated_fraction = { max = 0.05 }          # mode "constraint" (the default): infeasible above

    [gains]                      # every law's search space: low, high, scale ("log" or "linear")
    kappa = { low = 1.0, high = 100.0, scale = "log" }
    Gamma = { low = 1.0, high = 300.0, scale = "log" }
    [gains.torque_level]         # optional per-law entries (added to, or replacing, the common ones)
    sigma = { low = 0.01, high = 2.0, scale = "log" }

Every malformed entry raises :class:`~rled.studies.sweep.SpecError` naming the key and the fix.
A diverged (or rejected) sample makes its candidate infeasible, never a small error.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...controllers import law_names
from ...robot_models.numbers import whole_number
from ..sweep.spec import (
    GAIN_DIMENSIONS,
    SpecError,
    SweepSpec,
    parse_spec,
    refuse_unknown_keys,
    spec_count,
    spec_number,
    spec_table,
)

ERROR_METRICS = ("rms_error", "max_abs_error")
"""Objective metrics: the worst joint's RMS or peak tracking error over the window [deg]."""

CONSTRAINT_METRICS = (
    "max_abs_voltage",
    "max_abs_applied_voltage",
    "max_abs_current",
    "max_abs_current_error",
    "saturated_fraction",
)
"""Sample metrics a constraint may bound: the commanded and the applied peak voltage [V], the
peak motor current [A], the peak current error after 0.05 s [A], the time fraction the drive clamps."""

STATISTICS = ("mean", "worst", "cvar")
WINDOWS = ("last", "whole")
SCALES = ("log", "linear")
CONSTRAINT_MODES = ("constraint", "penalty")
TUNABLE_GAINS = GAIN_DIMENSIONS
"""The gains a tuning may search (``Gamma``: every joint alike), from the parameter schema."""


@dataclass(frozen=True)
class GainRange:
    """One searched gain: its range and scale; ``start`` (None: the law's default gain, clipped)."""

    name: str
    low: float
    high: float
    scale: str = "log"
    start: float | None = None

    def to_unit(self, value: float) -> float:
        """The normalised coordinate in [0, 1] of ``value`` (clipped to the range)."""
        value = min(max(value, self.low), self.high)
        if self.scale == "log":
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)

    def from_unit(self, u: float) -> float:
        """The gain at normalised coordinate ``u`` (clipped to [0, 1])."""
        u = min(max(float(u), 0.0), 1.0)
        if self.scale == "log":
            return float(self.low * (self.high / self.low) ** u)
        return float(self.low + u * (self.high - self.low))

    def as_dict(self) -> dict[str, object]:
        """The range as the spec file writes it."""
        out: dict[str, object] = {"low": self.low, "high": self.high, "scale": self.scale}
        if self.start is not None:
            out["start"] = self.start
        return out


@dataclass(frozen=True)
class Objective:
    """What a candidate is scored by: ``statistic`` over the samples of the worst joint's ``metric`` in ``window``."""

    metric: str = "rms_error"
    window: str = "last"
    statistic: str = "mean"
    alpha: float = 0.2

    def describe(self) -> str:
        """The objective in words (statistic, metric and window), for reports."""
        what = {"rms_error": "RMS", "max_abs_error": "max |error|"}[self.metric]
        where = "the second half of the run" if self.window == "last" else "the whole run"
        stat = {"mean": "mean", "worst": "worst case", "cvar": f"CVaR({self.alpha:g}, the mean of the worst)"}[
            self.statistic
        ]
        return f"{stat} over the samples of the worst joint's {what} tracking error over {where} [deg]"


@dataclass(frozen=True)
class Constraint:
    """``metric``'s worst value over the samples at most ``limit``: infeasible above (``constraint``)
    or added to the objective as ``weight`` x the relative excess (``penalty``)."""

    metric: str
    limit: float
    mode: str = "constraint"
    weight: float = 1.0

    def as_dict(self) -> dict[str, object]:
        """The constraint as the spec file writes it."""
        return {"max": self.limit, "mode": self.mode, "weight": self.weight}


@dataclass(frozen=True)
class TuneSpec:
    """A parsed, validated tuning: the sweep (base, uncertainty, seed, samples, laws), the search."""

    name: str
    sweep: SweepSpec
    gains: Mapping[str, tuple[GainRange, ...]]
    objective: Objective
    constraints: tuple[Constraint, ...] = ()
    budget: int = 100
    popsize: int | None = None
    sigma0: float = 0.25
    holdout_samples: int | None = None
    holdout_seed: int | None = None
    source: str = field(default="", compare=False)

    @property
    def laws(self) -> tuple[str, ...]:
        """The laws tuned: the sweep's."""
        return self.sweep.laws

    @property
    def samples(self) -> int:
        """The number of samples each candidate is scored on (the sweep's)."""
        return int(self.sweep.samples or 0)

    @property
    def seed(self) -> int:
        """The seed of the scored samples (the sweep's)."""
        return self.sweep.seed

    @property
    def held_out_samples(self) -> int:
        """The number of held-out samples of the comparison (default twice the scored ones)."""
        return self.holdout_samples if self.holdout_samples is not None else 2 * self.samples

    @property
    def held_out_seed(self) -> int:
        """The seed of the held-out samples (default the sweep's seed + 1)."""
        return self.holdout_seed if self.holdout_seed is not None else self.seed + 1

    def tuned_gains(self) -> list[str]:
        """Every gain some law searches, in the schema's order (the history's gain columns)."""
        names = {g.name for ranges in self.gains.values() for g in ranges}
        return [g for g in TUNABLE_GAINS if g in names]

    def held_out(self) -> SweepSpec:
        """The sweep of the comparison: the same base and uncertainty, fresh samples."""
        return self.sweep.replace(samples=self.held_out_samples, seed=self.held_out_seed)

    def replace(self, **changes: Any) -> TuneSpec:
        """A copy with ``budget``, ``samples`` or ``horizon`` replaced (None keeps the spec's)."""
        sweep_changes = {k: changes.pop(k) for k in ("samples", "horizon") if k in changes}
        spec = self
        if any(v is not None for v in sweep_changes.values()):
            spec = dataclasses.replace(spec, sweep=spec.sweep.replace(**sweep_changes))
        if changes.get("budget") is not None:
            changes["budget"] = spec_count("--budget", changes["budget"])
        return dataclasses.replace(spec, **{k: v for k, v in changes.items() if v is not None})

    def as_dict(self) -> dict[str, object]:
        """Plain values (the state's manifest and summary.json)."""
        sweep = self.sweep.as_dict()
        return {
            "name": self.name,
            "base": sweep["base"],
            "dimensions": sweep["dimensions"],
            "laws": list(self.laws),
            "samples": self.samples,
            "seed": self.seed,
            "budget": self.budget,
            "popsize": self.popsize,
            "sigma0": self.sigma0,
            "holdout_samples": self.held_out_samples,
            "holdout_seed": self.held_out_seed,
            "objective": dataclasses.asdict(self.objective),
            "constraints": {c.metric: c.as_dict() for c in self.constraints},
            "gains": {law: {g.name: g.as_dict() for g in ranges} for law, ranges in self.gains.items()},
        }

    def digest(self) -> str:
        """Hash of everything that decides the results (not the name)."""
        content = {k: v for k, v in self.as_dict().items() if k != "name"}
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def _choice(key: str, value: object, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise SpecError(f"{key}={value!r} is not known; use one of {', '.join(choices)}")
    return str(value)


def parse_gain(key: str, name: str, value: object) -> GainRange:
    """One ``[gains]`` entry ``{low, high, scale, start}``; an unknown gain or an empty range refused."""
    if name not in TUNABLE_GAINS:
        raise SpecError(f"{key} is not a tunable gain; the tunable gains are {', '.join(TUNABLE_GAINS)}")
    if not isinstance(value, dict):
        raise SpecError(f"{key} must be a table {{low, high, scale}}, got {value!r}")
    refuse_unknown_keys(key, value, ("low", "high", "scale", "start"))
    for bound in ("low", "high"):
        if bound not in value:
            raise SpecError(f"{key} needs {bound} (a gain's range is {{low, high, scale}})")
    low, high = (
        spec_number(f"{key}.low", value["low"], positive=True),
        spec_number(f"{key}.high", value["high"], positive=True),
    )
    if not low < high:
        raise SpecError(f"{key}: low={low!r} is not below high={high!r}, an empty range; give low < high")
    scale = _choice(f"{key}.scale", value.get("scale", "log"), SCALES)
    start = None
    if "start" in value:
        start = spec_number(f"{key}.start", value["start"], positive=True)
        if not low <= start <= high:
            raise SpecError(f"{key}.start={start!r} is outside [{low!r}, {high!r}]; give a start inside the range")
    return GainRange(name, low, high, scale, start)


def _gain_spaces(table: Mapping[str, object], laws: tuple[str, ...]) -> dict[str, tuple[GainRange, ...]]:
    """Per law: the common ``[gains]`` entries, then the law's own ``[gains.<law>]`` ones."""
    common = {k: parse_gain(f"gains.{k}", k, v) for k, v in table.items() if k not in law_names()}
    own: dict[str, dict[str, GainRange]] = {}
    for law in (k for k in table if k in law_names()):
        if law not in laws:
            raise SpecError(f"[gains.{law}] names a law the spec does not tune; tune.laws is {list(laws)}")
        entries = spec_table(f"gains.{law}", table[law])
        own[law] = {k: parse_gain(f"gains.{law}.{k}", k, v) for k, v in entries.items()}
    spaces = {}
    for law in laws:
        ranges = {**common, **own.get(law, {})}
        if not ranges:
            raise SpecError(
                f"no gain to tune for law {law!r}; add [gains] entries, e.g. kappa = {{ low = 1, high = 100 }}"
            )
        spaces[law] = tuple(ranges[g] for g in TUNABLE_GAINS if g in ranges)
    return spaces


def parse_tune(data: Mapping[str, object], name: str = "spec", source: str = "") -> TuneSpec:
    """Validate a spec given as nested dicts (what ``tomllib`` returns)."""
    refuse_unknown_keys("spec", data, ("base", "dimensions", "tune", "objective", "constraints", "gains"))
    tune = spec_table("tune", data.get("tune", {}))
    refuse_unknown_keys(
        "tune", tune, ("laws", "budget", "samples", "seed", "holdout_samples", "holdout_seed", "popsize", "sigma0")
    )
    objective_table = spec_table("objective", data.get("objective", {}))
    refuse_unknown_keys("objective", objective_table, ("metric", "window", "statistic", "alpha"))
    metric = objective_table.get("metric", "rms_error")
    if metric not in ERROR_METRICS:
        raise SpecError(
            f"objective.metric={metric!r} is not a tracking-error metric of the samples; use one of "
            f"{', '.join(ERROR_METRICS)} (bound {', '.join(CONSTRAINT_METRICS)} under [constraints])"
        )
    alpha = spec_number("objective.alpha", objective_table.get("alpha", 0.2), positive=True)
    if alpha > 1:
        raise SpecError(f"objective.alpha={alpha!r} must be in (0, 1]: the fraction of the worst samples CVaR averages")
    objective = Objective(
        metric=str(metric),
        window=_choice("objective.window", objective_table.get("window", "last"), WINDOWS),
        statistic=_choice("objective.statistic", objective_table.get("statistic", "mean"), STATISTICS),
        alpha=alpha,
    )
    constraints = []
    for key, value in spec_table("constraints", data.get("constraints", {})).items():
        ckey = f"constraints.{key}"
        if key not in CONSTRAINT_METRICS:
            raise SpecError(
                f"{ckey} is not a metric a constraint may bound; use one of {', '.join(CONSTRAINT_METRICS)}"
            )
        if not isinstance(value, dict):
            raise SpecError(f"{ckey} must be a table {{max, mode, weight}}, got {value!r}")
        refuse_unknown_keys(ckey, value, ("max", "mode", "weight"))
        if "max" not in value:
            raise SpecError(f"{ckey} needs max (the largest value allowed)")
        mode = _choice(f"{ckey}.mode", value.get("mode", "constraint"), CONSTRAINT_MODES)
        constraints.append(
            Constraint(
                key,
                spec_number(f"{ckey}.max", value["max"], positive=True),
                mode,
                spec_number(f"{ckey}.weight", value.get("weight", 1.0), positive=True),
            )
        )
    laws = tune.get("laws", ["full", "simplified", "torque_level"])
    # the peak command too: the report plots every held-out error against it
    families = sorted({*ERROR_METRICS, "max_abs_voltage", *(c.metric for c in constraints)})
    sweep_data = {
        "base": data.get("base", {}),
        "dimensions": data.get("dimensions", {}),
        "sweep": {
            "mode": "monte_carlo",
            "samples": tune.get("samples", 10),
            "seed": tune.get("seed", 0),
            "laws": laws,
            "metrics": families,
        },
    }
    try:
        sweep = parse_spec(sweep_data, name=name, source=source)
    except SpecError as exc:
        raise SpecError(str(exc).replace("sweep.", "tune.")) from exc
    for d in sweep.dimensions:
        if d.name in TUNABLE_GAINS:
            raise SpecError(
                f"dimensions.{d.name} is a gain: the tuning searches gains under [gains]; the dimensions are the "
                "uncertainty (load, motors, drive, sensors)"
            )
    spaces = _gain_spaces(spec_table("gains", data.get("gains", {})), sweep.laws)
    popsize = spec_count("tune.popsize", tune["popsize"]) if "popsize" in tune else None
    if popsize is not None and popsize < 2:
        raise SpecError(f"tune.popsize={popsize} is too small; CMA-ES needs at least 2 candidates per generation")
    holdout_seed = (
        whole_number("tune.holdout_seed", tune["holdout_seed"], integral_floats=False, error=SpecError)
        if "holdout_seed" in tune
        else None
    )
    if holdout_seed is not None and holdout_seed == sweep.seed:
        raise SpecError(
            f"tune.holdout_seed={holdout_seed} equals tune.seed: the comparison would rerun the tuning samples; "
            "give another seed"
        )
    sigma0 = spec_number("tune.sigma0", tune.get("sigma0", 0.25), positive=True)
    if sigma0 > 1:
        raise SpecError(
            f"tune.sigma0={sigma0!r} exceeds 1, the width of the normalised gain range; give 0 < sigma0 <= 1"
        )
    return TuneSpec(
        name=name,
        sweep=sweep,
        gains=spaces,
        objective=objective,
        constraints=tuple(constraints),
        budget=spec_count("tune.budget", tune.get("budget", 100)),
        popsize=popsize,
        sigma0=sigma0,
        holdout_samples=spec_count("tune.holdout_samples", tune["holdout_samples"])
        if "holdout_samples" in tune
        else None,
        holdout_seed=None if holdout_seed is None else int(holdout_seed),
        source=source,
    )


def parse_tune_toml(text: str, name: str = "spec") -> TuneSpec:
    """Parse TOML text; syntax errors name the line and column, other errors the key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{name}: invalid TOML: {exc}") from exc
    try:
        return parse_tune(data, name=name, source=text)
    except SpecError as exc:
        message = str(exc)
        raise SpecError(message if message.startswith(f"{name}:") else f"{name}: {message}") from exc


def load_tune_spec(spec: str | Path) -> TuneSpec:
    """A preset by name (``tuning_presets.PRESETS``) or a TOML file by path."""
    from .tuning_presets import PRESETS

    key = str(spec)
    if key in PRESETS:
        return parse_tune_toml(PRESETS[key], name=key)
    path = Path(key)
    if not path.is_file():
        raise FileNotFoundError(f"tuning spec {key!r} is neither a preset ({', '.join(PRESETS)}) nor a file")
    return parse_tune_toml(path.read_text(), name=str(path))
