"""Bounds checked before any work: a command estimates what it will do and refuses beyond a
stated limit, naming the option that raises it (issue 23, defect 8). Light on imports: the CLI
reads the defaults when it builds its parser."""

from __future__ import annotations

import math

DEFAULT_MAX_STEPS = 200_000
"""Controller periods a PIL run may emulate unless ``--max-steps`` says otherwise (each is a few
thousand emulated instructions: 1e4 take tens of seconds)."""


def _seconds(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    return float(value)


def check_pil_size(horizon: float, sample_dt: float | None, max_steps: int = DEFAULT_MAX_STEPS) -> int:
    """The number of emulated controller steps of ``horizon`` at ``sample_dt``; ValueError naming
    the value and the fix for a period or horizon that is not a positive number, or for more
    steps than ``max_steps`` (checked before anything is built or emulated)."""
    sample_dt, horizon = _seconds("--sampled", sample_dt), _seconds("--horizon", horizon)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"--max-steps must be a positive integer, got {max_steps!r}")
    if sample_dt > horizon:
        raise ValueError(f"--sampled {sample_dt:g} s exceeds --horizon {horizon:g} s; the run would have no step")
    steps = horizon / sample_dt
    if steps > max_steps:
        raise ValueError(f"--horizon {horizon:g} s at --sampled {sample_dt:g} s is {steps:.3g} emulated controller steps, "
                         f"beyond --max-steps {max_steps}; shorten --horizon, lengthen --sampled, or raise --max-steps")  # fmt: skip
    return int(round(steps))


DEFAULT_MAX_VERIFY_SAMPLES = 100_000
"""Workspace samples ``rled verify`` evaluates unless ``--max-samples`` says otherwise (each is a
numeric evaluation of the matrices; 1e5 take about a minute)."""


def check_count(option: str, value: int, limit: int, limit_option: str) -> int:
    """``value`` of ``option`` when it is a positive integer within ``limit``; else ValueError
    naming the value and the option that raises the limit."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{option} must be a positive integer, got {value!r}")
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"{limit_option} must be a positive integer, got {limit!r}")
    if value > limit:
        raise ValueError(f"{option} {value:,} exceeds {limit_option} {limit:,}; lower {option}, or raise "
                         f"{limit_option} if you mean it")  # fmt: skip
    return value
