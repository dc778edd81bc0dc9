"""One rule for the numbers a user gives: real, finite, of the right size and sign, not absurdly large.

Every validator of numbers in the toolkit (gains, motors, parameter sets, imperfections, the sweep
spec, input files, scenarios) calls these functions, so one rule holds everywhere: a boolean, a
string, None or a complex number is refused even where ``float()`` would take it (``float(True)``
is 1.0, ``float("8")`` is 8.0), NaN and infinities are refused unless allowed, and so is a
magnitude beyond :data:`MAX_MAGNITUDE`. Every message names the value and the fix.

This module is in the lowest layer (``robot_models``) so that every package may import it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, TypeGuard, TypeVar

import numpy as np

_D = TypeVar("_D")

MAX_MAGNITUDE = 1e150
"""Largest magnitude a number may have unless its owner says otherwise: the square or the product
of two such numbers still fits a double (about 1.8e308)."""

_WHY_HUGE = "squares and products of it overflow a double; use a realistic value"


def _is_real(x: object) -> TypeGuard[numbers.Real]:
    """A real number that is not a boolean (``bool`` is an ``int`` in Python, ``np.bool_`` is not Real)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def _describe(x: object) -> str:
    return f"{x!r} ({type(x).__name__})"


def _shown(array: np.ndarray, value: object) -> object:
    """A plain Python number or list for a message (``nan``, not ``np.float64(nan)``)."""
    if type(value) in (int, float):
        return value
    return float(array) if array.ndim == 0 else array.tolist()


def _suffix(fix: str) -> str:
    return f"; {fix}" if fix else ""


def _real_array(name: str, value: object, error: type[ValueError], fix: str) -> np.ndarray:
    """``value`` as a float array, or ``error`` naming the first entry that is not a real number."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        return np.array(value, dtype=float)
    if value is None or isinstance(value, (str, bytes)):
        raise error(f"{name} must be a number, got {_describe(value)}{_suffix(fix)}")
    try:
        entries = np.asarray(value, dtype=object)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a number or a list of numbers, got {value!r}{_suffix(fix)}") from exc
    for x in entries.reshape(-1):
        if not _is_real(x):
            where = "" if entries.ndim == 0 else f" in {value!r}"
            raise error(f"{name} must be a number, got {_describe(x)}{where}{_suffix(fix)}")
    try:
        return np.array(entries, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:  # e.g. an int beyond the double range
        raise error(f"{name} must be a number that fits a double, got {value!r}{_suffix(fix)}") from exc


def _check_entries(
    name: str,
    array: np.ndarray,
    value: object,
    *,
    positive: bool,
    nonnegative: bool,
    finite: bool,
    limit: float | None,
    why: str,
    error: type[ValueError],
    fix: str,
) -> None:
    """Sign, finiteness and magnitude of every entry of ``array`` (``value`` is shown in messages)."""
    sign = "positive" if positive else "non-negative" if nonnegative else ""
    rule = " and ".join(word for word in (sign, "finite" if finite else "") if word)
    bad = np.isnan(array)
    if finite:
        bad |= ~np.isfinite(array)
    if positive:
        bad |= array <= 0
    elif nonnegative:
        bad |= array < 0
    if np.any(bad):
        where = "" if array.ndim == 0 else f" (index {np.flatnonzero(bad.reshape(-1)).tolist()})"
        raise error(f"{name} must be {rule or 'a number'}, got {_shown(array, value)!r}{where}{_suffix(fix)}")
    if limit is not None and array.size:
        finite_entries = array[np.isfinite(array)]
        largest = float(np.max(np.abs(finite_entries))) if finite_entries.size else 0.0
        if largest > limit:
            raise error(f"{name}={largest:.6g} is beyond {limit:g}: {why}{_suffix(fix)}")


def real_scalar(
    name: str,
    value: object,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    finite: bool = True,
    limit: float | None = MAX_MAGNITUDE,
    why: str = _WHY_HUGE,
    error: type[ValueError] = ValueError,
    fix: str = "",
) -> float:
    """``value`` as a float, or ``error`` (a ValueError) whose message starts with ``name``.

    Refused: booleans, strings, None, sequences, non-real numbers; NaN always and infinities
    unless ``finite`` is False; entries <= 0 with ``positive``, < 0 with ``nonnegative``; a
    magnitude beyond ``limit`` (None: no limit), explained by ``why``. ``fix`` is appended.
    """
    array = _real_array(name, value, error, fix)
    if array.ndim != 0:
        raise error(f"{name} must be a single number, got {value!r}{_suffix(fix)}")
    _check_entries(
        name,
        array,
        value,
        positive=positive,
        nonnegative=nonnegative,
        finite=finite,
        limit=limit,
        why=why,
        error=error,
        fix=fix,
    )
    return float(array)


def real_vector(
    name: str,
    value: object,
    size: int | None = None,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    finite: bool = True,
    limit: float | None = MAX_MAGNITUDE,
    why: str = _WHY_HUGE,
    flat: bool = False,
    error: type[ValueError] = ValueError,
    fix: str = "",
) -> np.ndarray:
    """``value`` (a number or an array of any shape, flattened) as a read-only 1-D float array.

    The rule of :func:`real_scalar` for every entry; besides, an empty value and (``size`` given)
    a wrong number of entries are refused, and with ``flat`` a nested list.
    """
    array = _real_array(name, value, error, fix)
    if flat and array.ndim > 1:
        raise error(f"{name} must be a number or a flat list of numbers, got {value!r}{_suffix(fix)}")
    array = array.reshape(-1)
    if array.size == 0:
        raise error(f"{name} is empty{_suffix(fix or 'give at least one value')}")
    if size is not None and array.size != size:
        raise error(f"{name} must have {size} entries, got {array.size}: {array.tolist()}{_suffix(fix)}")
    _check_entries(
        name,
        array,
        value,
        positive=positive,
        nonnegative=nonnegative,
        finite=finite,
        limit=limit,
        why=why,
        error=error,
        fix=fix,
    )
    array.setflags(write=False)
    return array


def whole_number(
    name: str,
    value: object,
    *,
    minimum: int = 0,
    maximum: int | None = None,
    integral_floats: bool = True,
    error: type[ValueError] = ValueError,
    fix: str = "",
) -> int:
    """``value`` as an int in [``minimum``, ``maximum``], or ``error`` naming it.

    Booleans, strings and fractional numbers are refused; a float with no fractional part (e.g.
    a sweep's 4096.0) is taken unless ``integral_floats`` is False.
    """
    span = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
    message = f"{name} must be a whole number {span}, got {_describe(value)}{_suffix(fix)}"
    if isinstance(value, (numbers.Integral, np.integer)) and not isinstance(value, (bool, np.bool_)):
        number = int(value)
    elif integral_floats and _is_real(value) and math.isfinite(float(value)) and float(value).is_integer():
        number = int(float(value))
    else:
        raise error(message)
    if number < minimum or (maximum is not None and number > maximum):
        raise error(message)
    return number


__all__ = ["MAX_MAGNITUDE", "real_scalar", "real_vector", "whole_number"]


def symbolic_instance(cls: type[_D], values: Mapping[str, Any], required: tuple[str, ...]) -> _D:
    """An instance of the frozen dataclass ``cls`` whose fields hold CasADi symbols (``values``;
    fields not given are None), bypassing its validation of numbers, which symbols have none of:
    the numbers a run puts in their place are validated where they are packed. ValueError naming
    a missing ``required`` or an unknown field."""
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]  # cls is a dataclass
    missing = [k for k in required if values.get(k) is None]
    unknown = sorted(set(values) - set(names))
    if missing or unknown:
        raise ValueError(
            f"{cls.__name__}.symbolic takes the fields {names} with {list(required)} among them; "
            f"missing {missing}, unknown {unknown}"
        )
    instance = object.__new__(cls)
    for name in names:
        object.__setattr__(instance, name, values.get(name))
    return instance
