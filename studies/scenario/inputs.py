"""User input files of the CLI: JSON/TOML tables (gains, motor data), read with the file named."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from ...robot_models import ACTUATOR_FIELDS, Actuators
from ...robot_models.numbers import real_vector

NOMINAL_KEY = "nominal"
"""Optional sub-table of an actuators file with the controller designer's (nominal) motor data."""


def read_table(path: str | Path, what: str) -> dict:
    """The top-level object of the JSON or TOML file ``path`` (``what`` names it in errors).

    Every failure (absent, a directory, unreadable, not UTF-8, malformed, not an object) raises
    ValueError or FileNotFoundError naming the file and the fix.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise ValueError(f"{path}: {what} files must end in .json or .toml, got {suffix or 'no suffix'!r}")
    if not path.exists():
        raise FileNotFoundError(f"{what} file {path} does not exist")
    if not path.is_file():
        raise ValueError(f"{what} file {path} is not a regular file; give the path to a .json or .toml file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: {what} file is not UTF-8 text (byte {exc.start}); give a JSON or TOML file") from exc
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the {what} file: {exc.strerror}") from exc
    if suffix == ".json":
        try:
            data = json.loads(text, parse_constant=_reject_constant)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from exc
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: malformed TOML: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object of {what} keys at the top level, got {type(data).__name__}")
    return data


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed in an input file; give finite numbers")


def load_actuators(path: str | Path) -> tuple[Actuators, Actuators | None]:
    """True and nominal motor data from a JSON/TOML file.

    Keys ``L``, ``R``, ``Ke``, ``KN``, ``J`` (one value per joint, at the joint) and optionally a
    ``nominal`` table with the same keys (missing ones equal the true values); no ``nominal``
    table means the controller knows the true motors.
    """
    data = read_table(path, "actuators")
    unknown = [k for k in data if k not in (*ACTUATOR_FIELDS, NOMINAL_KEY)]
    if unknown:
        raise ValueError(
            f"{path}: unknown actuator key {unknown[0]!r}; valid keys are {', '.join(ACTUATOR_FIELDS)}, {NOMINAL_KEY}"
        )
    missing = [k for k in ACTUATOR_FIELDS if k not in data]
    if missing:
        raise ValueError(
            f"{path}: missing actuator key(s) {missing}; give one value per joint for each of {ACTUATOR_FIELDS}"
        )
    true = _actuators(path, {k: data[k] for k in ACTUATOR_FIELDS})
    nominal_data = data.get(NOMINAL_KEY)
    if nominal_data is None:
        return true, None
    if not isinstance(nominal_data, dict):
        raise ValueError(f"{path}: {NOMINAL_KEY!r} must be a table of actuator keys, got {type(nominal_data).__name__}")
    unknown = [k for k in nominal_data if k not in ACTUATOR_FIELDS]
    if unknown:
        raise ValueError(
            f"{path}: unknown nominal actuator key {unknown[0]!r}; valid keys are {', '.join(ACTUATOR_FIELDS)}"
        )
    return true, _actuators(path, {**true.as_dict(), **nominal_data})


def _actuators(path: str | Path, fields: dict) -> Actuators:
    for key, value in fields.items():  # the rule of robot_models.numbers, naming the file and the key
        real_vector(f"{path}: actuator key {key!r}", value, flat=True, fix="give a number or a list of numbers")
    try:
        return Actuators(**fields)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
