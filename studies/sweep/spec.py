"""The sweep specification: a base scenario, dimensions, a sampling mode, laws and metrics.

A spec is a TOML file (read with :mod:`tomllib`) or a preset name (:mod:`.presets`)::

    [base]                       # any of BASE_FIELDS; defaults are the paper's Section IV
    horizon = 10.0

    [sweep]
    mode = "monte_carlo"         # or "grid" (the Cartesian product of every dimension)
    samples = 200                # Monte Carlo only; --samples overrides
    seed = 1
    laws = ["full", "simplified", "torque_level"]
    metrics = ["rms_error", "max_abs_error", "max_abs_voltage"]

    [dimensions]                 # each a list, a range or a distribution
    load_mass = { distribution = "uniform", low = 0.0, high = 60.0 }
    rel_R_joint1 = { distribution = "normal", mean = 0.0, std = 0.1 }
    kappa = [4.0, 8.0, 16.0]
    frequency_scale = { start = 1.0, stop = 8.0, num = 8 }

Every malformed entry raises :class:`SpecError` naming the key (TOML syntax errors name the line).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...controllers import law_names
from ...controllers.parameter_schema import Group, names
from ...controllers.reference import DEFAULT_HORIZON
from ...robot_models import ACTUATOR_FIELDS
from ...robot_models.numbers import real_scalar, whole_number

BASE_FIELDS = {
    "robot": str,
    "reference": str,
    "q0_deg": list,
    "horizon": float,
    "dt": float,
    "log_dt": float,
    "mode": str,
    "sample_dt": float,
    "switching": str,
    "bound": float,
    "epsilon": float,
    "scheme": str,
    "voltage_limit": float,
    "current_limit": float,
    "encoder_counts": int,
    "current_noise_std": float,
    "noise_seed": int,
    "noise_dt": float,
    "delay": bool,
}
"""Keys of ``[base]`` and their types (``epsilon``: boundary-layer width of every law's gains; the
imperfections of ``controllers.imperfections``, the same for every joint)."""

GAIN_DIMENSIONS = names(Group.GAIN, swept=True)
"""Gains a sweep may vary: the scalars of ``controllers.Gains``, ``Gamma`` (every joint alike)."""

REFERENCE_DIMENSIONS = ("amplitude_scale", "frequency_scale")
"""Factors on the reference's amplitude and frequency (1 = the base reference)."""

IMPERFECTION_DIMENSIONS = ("voltage_limit", "current_limit", "encoder_counts", "current_noise_std", "delay")
"""Drive and sensor imperfections (``controllers.imperfections``), every joint alike; 0 is "off"
(``delay`` 0 or 1). They are run-time values: a sweep over them compiles each law once."""

IMPERFECTION_BASE = (
    "voltage_limit",
    "current_limit",
    "encoder_counts",
    "current_noise_std",
    "noise_seed",
    "noise_dt",
    "delay",
)
"""``[base]`` keys that set imperfections (``noise_seed`` + the sample index seeds each sample)."""

METRIC_FAMILIES = (
    "rms_error",
    "max_abs_error",
    "max_abs_voltage",
    "max_abs_current_error",
    "max_abs_applied_voltage",
    "saturated_fraction",
    "max_abs_current",
)
"""What ``[sweep] metrics`` may keep; the error families give one column per window and joint
(``max_abs_current``: the peak motor current of any joint [A])."""

DISTRIBUTIONS = ("uniform", "normal", "log-uniform")
SAMPLING_MODES = ("grid", "monte_carlo")
DEFAULT_SAMPLING_MODE = "monte_carlo"
DEFAULT_LAWS = law_names(paper=True, main_reading=True)
"""The laws a spec compares unless ``[sweep] laws`` names others: the main reading of each of the paper's."""
_REL = re.compile(r"^rel_(" + "|".join(ACTUATOR_FIELDS) + r")(?:_joint([1-9][0-9]*))?$")


MAX_RANGE_POINTS = 1_000_000
"""Points one range dimension may have (built when the spec is read; the plan is bounded apart)."""


class SpecError(ValueError):
    """A malformed sweep specification; the message names the key and the fix."""


def check_joints(spec: SweepSpec, n: int, robot: str) -> None:
    """SpecError for a ``rel_<field>_joint<k>`` dimension beyond the robot's ``n`` joints (it would
    be swept, reported and change nothing) or a ``base.q0_deg`` of another length."""
    for d in spec.dimensions:
        m = _REL.match(d.name)
        if m and m.group(2) and int(m.group(2)) > n:
            raise SpecError(
                f"dimensions.{d.name}: {robot} has {n} joints (joint1..joint{n}), so joint {m.group(2)} "
                f"does not exist; use rel_{m.group(1)}_joint1..{n}, or rel_{m.group(1)} for every joint"
            )
    q0 = spec.base.get("q0_deg")
    if q0 is not None and len(q0) != n:  # type: ignore[arg-type]
        raise SpecError(f"base.q0_deg has {len(q0)} entries but {robot} has {n} joints; give one angle per joint")  # type: ignore[arg-type]


def describe_dimension(name: str) -> str:
    """What a dimension name means, or SpecError listing the valid names."""
    if name == "load_mass":
        return "true load mass on the last link [kg] (two-link benchmark)"
    m = _REL.match(name)
    if m:
        where = f"joint {m.group(2)}" if m.group(2) else "every joint alike"
        return f"relative perturbation of the true motor {m.group(1)}, {where} (0.1 = +10 %)"
    if name in GAIN_DIMENSIONS:
        return f"controller gain {name}"
    if name in REFERENCE_DIMENSIONS:
        return f"factor on the reference's {name.split('_')[0]}"
    if name in IMPERFECTION_DIMENSIONS:
        return {
            "voltage_limit": "the drive's voltage limit [V] (0: none)",
            "current_limit": "the drive's current limit [A] (0: none)",
            "encoder_counts": "encoder counts per revolution (0: exact angles)",
            "current_noise_std": "current-sensor noise standard deviation [A]",
            "delay": "one sample of computation delay (1) or none (0), sampled mode",
        }[name]
    valid = [
        "load_mass",
        *(f"rel_{f}[_joint<i>]" for f in ACTUATOR_FIELDS),
        *GAIN_DIMENSIONS,
        *REFERENCE_DIMENSIONS,
        *IMPERFECTION_DIMENSIONS,
    ]
    raise SpecError(f"dimensions.{name} is not a known dimension; valid names are {', '.join(valid)}")


@dataclass(frozen=True)
class Dimension:
    """One swept parameter: ``kind`` "list" (``values``), "range" (expanded to ``values``) or a distribution."""

    name: str
    kind: str  # "list", "range", "uniform", "normal", "log-uniform"
    values: tuple[float, ...] = ()
    a: float = math.nan  # low / mean
    b: float = math.nan  # high / std

    @property
    def is_distribution(self) -> bool:
        """Whether the dimension is drawn from a distribution (else it lists its values)."""
        return self.kind in DISTRIBUTIONS

    def draw(self, rng: np.random.Generator) -> float:
        """One Monte Carlo value: a distribution's draw, or a uniform choice among the values."""
        if self.kind == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.kind == "normal":
            return float(rng.normal(self.a, self.b))
        if self.kind == "log-uniform":
            return float(math.exp(rng.uniform(math.log(self.a), math.log(self.b))))
        return float(self.values[int(rng.integers(len(self.values)))])

    def as_dict(self) -> dict[str, object]:
        """The dimension as the spec file writes it (a distribution with its two numbers, or its values)."""
        if self.is_distribution:
            keys = ("mean", "std") if self.kind == "normal" else ("low", "high")
            return {"distribution": self.kind, keys[0]: self.a, keys[1]: self.b}
        return {"values": list(self.values)}


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep: the base scenario's fields, the dimensions, mode, seed, laws, metrics."""

    name: str
    base: Mapping[str, object]
    dimensions: tuple[Dimension, ...]
    mode: str = DEFAULT_SAMPLING_MODE
    samples: int | None = None
    seed: int = 0
    laws: tuple[str, ...] = DEFAULT_LAWS
    metrics: tuple[str, ...] = METRIC_FAMILIES
    batch_size: int | None = None
    source: str = field(default="", compare=False)

    @property
    def horizon(self) -> float:
        """The simulated horizon of every sample [s] (the base's, or the default)."""
        return float(self.base.get("horizon", DEFAULT_HORIZON))  # type: ignore[arg-type]  # a number: BASE_FIELDS

    def replace(self, **changes: Any) -> SweepSpec:
        """A copy with fields replaced; ``horizon`` goes into the base scenario."""
        import dataclasses

        if "horizon" in changes:
            horizon = changes.pop("horizon")
            if horizon is not None:
                changes["base"] = {**self.base, "horizon": spec_number("--horizon", horizon, positive=True)}
        if changes.get("samples") is not None:
            changes["samples"] = spec_count("--samples", changes["samples"])
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def as_dict(self) -> dict[str, object]:
        """Plain values (the manifest and summary.json)."""
        return {
            "name": self.name,
            "base": dict(self.base),
            "mode": self.mode,
            "samples": self.samples,
            "seed": self.seed,
            "laws": list(self.laws),
            "metrics": list(self.metrics),
            "batch_size": self.batch_size,
            "dimensions": {d.name: d.as_dict() for d in self.dimensions},
        }

    def digest(self) -> str:
        """Hash of everything that decides the results (not the name or batch size)."""
        content = {k: v for k, v in self.as_dict().items() if k not in ("name", "batch_size")}
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def spec_number(key: str, value: object, positive: bool = False) -> float:
    """A finite number (``robot_models.numbers``: booleans and strings refused), SpecError naming ``key``."""
    return real_scalar(key, value, positive=positive, error=SpecError)


def spec_count(key: str, value: object) -> int:
    """A positive integer (TOML integers only), SpecError naming ``key``."""
    return whole_number(key, value, minimum=1, integral_floats=False, error=SpecError)


def spec_table(key: str, value: object) -> dict:
    """``value`` if it is a TOML table, SpecError naming ``[key]`` otherwise."""
    if not isinstance(value, dict):
        raise SpecError(f"[{key}] must be a table, got {value!r}")
    return value


def refuse_unknown_keys(key: str, table: Mapping[str, object], allowed: tuple[str, ...] | Mapping[str, object]) -> None:
    """SpecError naming the first key of ``table`` that ``allowed`` does not list."""
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise SpecError(f"{key}.{extra[0]} is not a known key; valid keys are {', '.join(sorted(allowed))}")


def parse_dimension(name: str, value: object) -> Dimension:
    """One ``[dimensions]`` entry: a list, ``{start, stop, num|step}`` or ``{distribution, ...}``."""
    describe_dimension(name)
    key = f"dimensions.{name}"
    if isinstance(value, list):
        if not value:
            raise SpecError(f"{key} is an empty list; give at least one value")
        return Dimension(name, "list", tuple(spec_number(f"{key}[{i}]", v) for i, v in enumerate(value)))
    if not isinstance(value, dict):
        raise SpecError(f"{key} must be a list, a range {{start, stop, num}} or a distribution, got {value!r}")
    if "distribution" in value:
        kind = str(value["distribution"]).replace("_", "-").lower()
        kind = "log-uniform" if kind == "loguniform" else kind
        if kind not in DISTRIBUTIONS:
            raise SpecError(
                f"{key}.distribution={value['distribution']!r} is unknown; use one of {', '.join(DISTRIBUTIONS)}"
            )
        names = ("mean", "std") if kind == "normal" else ("low", "high")
        refuse_unknown_keys(key, value, ("distribution", *names))
        missing = [n for n in names if n not in value]
        if missing:
            raise SpecError(f"{key} ({kind}) needs {missing[0]}")
        a, b = (spec_number(f"{key}.{n}", value[n]) for n in names)
        if kind == "normal" and b <= 0:
            raise SpecError(f"{key}.std must be positive, got {b!r}")
        if kind != "normal" and not a < b:
            raise SpecError(f"{key}: low={a!r} must be below high={b!r}")
        if kind == "log-uniform" and a <= 0:
            raise SpecError(f"{key}.low must be positive for a log-uniform distribution, got {a!r}")
        return Dimension(name, kind, a=a, b=b)
    refuse_unknown_keys(key, value, ("start", "stop", "num", "step"))
    for n in ("start", "stop"):
        if n not in value:
            raise SpecError(f"{key} needs {n} (a range is {{start, stop, num}} or {{start, stop, step}})")
    start, stop = spec_number(f"{key}.start", value["start"]), spec_number(f"{key}.stop", value["stop"])
    if ("num" in value) == ("step" in value):
        raise SpecError(f"{key} needs exactly one of num or step")
    if "num" in value:
        num = spec_count(f"{key}.num", value["num"])
        if num > MAX_RANGE_POINTS:
            raise SpecError(f"{key}.num = {num} exceeds the {MAX_RANGE_POINTS} points a range may have (a sweep has "
                            "at most --max-samples samples): use a smaller num")  # fmt: skip
        values = np.linspace(start, stop, num)
    else:
        step = spec_number(f"{key}.step", value["step"], positive=True)
        if stop < start:
            raise SpecError(f"{key}: stop={stop!r} is below start={start!r}")
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > MAX_RANGE_POINTS:
            raise SpecError(f"{key}: {{start = {start!r}, stop = {stop!r}, step = {step!r}}} gives {count:.3g} points; a "
                            f"range may have at most {MAX_RANGE_POINTS} (a sweep has at most --max-samples samples): "
                            "use a larger step or num")  # fmt: skip
        values = start + step * np.arange(count)
    return Dimension(name, "range", tuple(float(v) for v in values))


def parse_spec(data: Mapping[str, object], name: str = "spec", source: str = "") -> SweepSpec:
    """Validate a spec given as nested dicts (what ``tomllib`` returns)."""
    refuse_unknown_keys("spec", data, ("base", "sweep", "dimensions"))
    base = dict(spec_table("base", data.get("base", {})))
    refuse_unknown_keys("base", base, BASE_FIELDS)
    for key, kind in BASE_FIELDS.items():
        if key not in base:
            continue
        if kind is bool:
            if not isinstance(base[key], bool):
                raise SpecError(f"base.{key} must be true or false, got {base[key]!r}")
        elif kind is int:
            whole_number(f"base.{key}", base[key], integral_floats=False, error=SpecError)
        elif kind is float:
            base[key] = spec_number(f"base.{key}", base[key], positive=True)
        elif kind is list:
            if not isinstance(base[key], list) or not base[key]:
                raise SpecError(f"base.{key} must be a non-empty list of numbers, got {base[key]!r}")
            base[key] = [spec_number(f"base.{key}[{i}]", v) for i, v in enumerate(base[key])]
        elif not isinstance(base[key], str):
            raise SpecError(f"base.{key} must be a string, got {base[key]!r}")
    sweep = spec_table("sweep", data.get("sweep", {}))
    refuse_unknown_keys("sweep", sweep, ("mode", "samples", "seed", "laws", "metrics", "batch_size"))
    mode = str(sweep.get("mode", DEFAULT_SAMPLING_MODE)).replace("-", "_")
    if mode not in SAMPLING_MODES:
        raise SpecError(f"sweep.mode={sweep.get('mode')!r} is unknown; use one of {', '.join(SAMPLING_MODES)}")
    samples = spec_count("sweep.samples", sweep["samples"]) if "samples" in sweep else None
    seed = whole_number("sweep.seed", sweep.get("seed", 0), integral_floats=False, error=SpecError)
    laws = sweep.get("laws", list(DEFAULT_LAWS))
    if not isinstance(laws, list) or not laws:
        raise SpecError(f"sweep.laws must be a non-empty list of law names, got {laws!r}")
    for i, law in enumerate(laws):
        if law not in law_names():  # read now: a law registered after import is valid too
            raise SpecError(f"sweep.laws[{i}]={law!r} is unknown; valid laws are {', '.join(law_names())}")
    if len(set(laws)) != len(laws):
        raise SpecError(f"sweep.laws names a law twice: {laws}")
    metrics = sweep.get("metrics", list(METRIC_FAMILIES))
    if not isinstance(metrics, list) or not metrics:
        raise SpecError(f"sweep.metrics must be a non-empty list, got {metrics!r}")
    for i, metric in enumerate(metrics):
        if metric not in METRIC_FAMILIES:
            raise SpecError(f"sweep.metrics[{i}]={metric!r} is unknown; valid metrics are {', '.join(METRIC_FAMILIES)}")
    batch_size = spec_count("sweep.batch_size", sweep["batch_size"]) if "batch_size" in sweep else None
    dims = tuple(parse_dimension(k, v) for k, v in spec_table("dimensions", data.get("dimensions", {})).items())
    if mode == "grid":
        for d in dims:
            if d.is_distribution:
                raise SpecError(
                    f"dimensions.{d.name} is a {d.kind} distribution; a grid needs lists or ranges "
                    '(or set sweep.mode = "monte_carlo")'
                )
        if samples is not None:
            raise SpecError("sweep.samples applies to monte_carlo sweeps; a grid has one sample per point")
    return SweepSpec(
        name=name,
        base=base,
        dimensions=dims,
        mode=mode,
        samples=samples,
        seed=int(seed),
        laws=tuple(laws),
        metrics=tuple(metrics),
        batch_size=batch_size,
        source=source,
    )


def parse_toml(text: str, name: str = "spec") -> SweepSpec:
    """Parse TOML text; syntax errors name the line and column."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{name}: invalid TOML: {exc}") from exc
    try:
        return parse_spec(data, name=name, source=text)
    except SpecError as exc:
        raise SpecError(f"{name}: {exc}") from exc


def load_spec(spec: str | Path) -> SweepSpec:
    """A preset by name (see ``presets.PRESETS``) or a TOML file by path."""
    from .presets import PRESETS, preset_text

    key = str(spec)
    if key in PRESETS:
        return parse_toml(preset_text(key), name=key)
    path = Path(key)
    if not path.is_file():
        raise FileNotFoundError(f"sweep spec {key!r} is neither a preset ({', '.join(PRESETS)}) nor a file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"sweep spec {path} is not UTF-8 text (byte {exc.start} is {exc.object[exc.start]:#04x}); "
                        "give a TOML file") from exc  # fmt: skip
    return parse_toml(text, name=str(path))
