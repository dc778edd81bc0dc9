"""A law's gains: its defaults (the paper's) as tunable scalars, a tuned set as ``Gains``, a gains file."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ... import robot_models
from ...controllers.gains import Gains
from ..scenario.model import default_gains
from .tuning_spec import TuneSpec


def start_gains(spec: TuneSpec) -> dict[str, float]:
    """The default gains of the spec's robot as tunable scalars (``Gamma``: its first joint's entry,
    the paper's being the same for every joint); epsilon that of ``[base]`` (else 0.1 A)."""
    robot = robot_models.load_robot(str(spec.sweep.base.get("robot", "two_link_benchmark")))
    g = default_gains(robot)
    epsilon = spec.sweep.base.get("epsilon", g.epsilon if g.epsilon is not None else 0.1)
    return {
        "kappa": g.kappa,
        "gamma": g.gamma,
        "Gamma": float(g.Gamma[0]),
        "sigma": g.sigma,
        "epsilon": float(epsilon),  # type: ignore[arg-type]
    }


def reference_gains(spec: TuneSpec, law: str) -> dict[str, float]:
    """The law's default (paper) values of the gains it tunes: the comparison's reference row."""
    start = start_gains(spec)
    return {g.name: start[g.name] for g in spec.gains[law]}


def tuned_gains(spec: TuneSpec, law: str, values: Mapping[str, float]) -> Gains:
    """The robot's default gains with a law's tuned ``values`` (``Gamma``: every joint alike)."""
    robot = robot_models.load_robot(str(spec.sweep.base.get("robot", "two_link_benchmark")))
    gains = default_gains(robot)
    changes: dict[str, object] = {k: v for k, v in values.items() if k != "Gamma"}
    if "Gamma" in values:
        changes["Gamma"] = np.full(robot.n, float(values["Gamma"]))
    if "epsilon" in spec.sweep.base and "epsilon" not in changes:
        changes["epsilon"] = float(spec.sweep.base["epsilon"])  # type: ignore[arg-type]
    return gains.replace(**changes)


def _toml_value(value: object) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    number = float(value)  # type: ignore[arg-type]
    if not math.isfinite(number):
        raise ValueError(f"a gain of {number!r} cannot be written to a gains file")
    return repr(number)


def gains_toml(gains: Gains, header: Sequence[str]) -> str:
    """A gains file that ``rled verify --gains`` and ``rled simulate --gains`` read (every field)."""
    lines = [f"# {line}" for line in header]
    for key, value in gains.as_dict().items():
        if value is not None:
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
