"""Drive and sensor imperfections of the plant: what the motors get and what the controller sees.

Written once, symbolically, for the parametric closed loops (``controllers.parametric``), where
every level is a run-time parameter and 0 means "off" (so one compiled library serves a sweep
over the levels, and with every level 0 the loop computes exactly what it computes without them):

* **Current limit** ``I_max`` (per joint, A): the drive clamps the applied voltage to the band
  ``K_e q' - R I_max <= u <= K_e q' + R I_max`` of voltages whose steady-state current lies within
  ``+-I_max`` (true R and K_e: the drive measures its own current and back-EMF). At the clamp,
  ``L I' = R (+-I_max - I)``: the current relaxes towards the limit with the electrical time
  constant L/R and, from inside, never crosses it (the exponential scheme integrates that
  relaxation exactly); inside the band the command passes unchanged.
* **Voltage saturation** ``V_max`` (per joint, V): then ``u`` is clipped to ``[-V_max, V_max]``
  (the bus voltage); it is applied last, so the applied voltage never exceeds ``V_max``.
* **Encoder quantisation**: the controller sees ``q_m = Delta * round(q / Delta)`` with
  ``Delta = 2 pi / counts`` (counts per revolution of the joint angle). The velocity the full
  law's exact I_d' reads is not quantised (a velocity sensor or an observer is assumed;
  differentiating quantised angles would be a different model).
* **Current-sensor noise**: the controller sees ``I_m = I + std * n`` with ``n`` standard normal
  numbers the compiled driver writes into the state (``codegen.sim_problem.DriverRows``): one
  draw per controller sample in the sampled mode, one draw every ``noise_dt`` seconds, held in
  between, in the continuous mode (a sensor sampled at 1/noise_dt; independent of the
  integration step, so halving dt keeps the realisation). Draws are SplitMix64 numbers of
  (seed, draw index, joint) through Box-Muller: reproducible by seed, on any chunking of a run.
* **Computation delay** (sampled mode): the command computed at sample k is applied at sample
  k + 1 (0 V before the first), the controller's own state advances as without delay.

The step-ahead sign of the sgn laws (``codegen.sliding``) is chosen from the unsaturated
structure (the plant without the drive's clamps): it is the sign that would put the measured
I~ on zero at the end of the step if the drive passed the command; the drive then clamps the
resulting command. Where the drive clamps, s has no effect on the applied voltage.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np

from ..robot_models.numbers import real_scalar, real_vector, whole_number
from .modes import Mode
from .parameter_schema import Group, names, parameter

DEFAULT_NOISE_DT = 1e-4
"""Continuous mode: the current sensor's period [s] (a new noise draw every 1e-4 s)."""

ENTRIES = names(Group.IMPERFECTION)
"""The run-time parameters of the imperfections, in layout order (``layout_entries``)."""


def layout_entries(n: int) -> list[tuple[str, int]]:
    """(name, size) of the imperfection parameters for n joints; ``noise`` holds the current draws."""
    return [(name, parameter(name).count(n)) for name in ENTRIES]


def _per_joint(label: str, value: float | Sequence[float] | None, n: int | None = None) -> tuple[float, ...] | None:
    """A level given once or per joint: positive, finite numbers (``robot_models.numbers``), or None (off)."""
    if value is None:
        return None
    v = real_vector(f"{label}={value!r}", value, positive=True, fix="leave it unset to switch it off")
    if n is not None and v.size not in (1, n):
        raise ValueError(f"{label}={value!r} must be one value or one per joint ({n})")
    return tuple(float(x) for x in v)


def _normalised(value: float | tuple[float, ...] | None) -> tuple[float, ...] | None:
    """A per-joint field as ``Imperfections.__post_init__`` leaves it: a tuple (``_per_joint``) or None."""
    return cast("tuple[float, ...] | None", value)


@dataclass(frozen=True)
class Imperfections:
    """Drive and sensor imperfections of a run; every field unset (the default) is the ideal plant.

    ``voltage_limit`` [V] and ``current_limit`` [A] one value or one per joint; ``encoder_counts``
    counts per revolution of each joint angle; ``current_noise_std`` [A] the current sensor's
    standard deviation with ``noise_seed``; ``noise_dt`` [s] the sensor's period in the
    continuous mode; ``delay`` one sample of computation delay (sampled mode only).
    """

    voltage_limit: float | tuple[float, ...] | None = None
    current_limit: float | tuple[float, ...] | None = None
    encoder_counts: int | None = None
    current_noise_std: float = 0.0
    noise_seed: int = 0
    noise_dt: float = DEFAULT_NOISE_DT
    delay: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "voltage_limit", _per_joint("voltage_limit", self.voltage_limit))
        object.__setattr__(self, "current_limit", _per_joint("current_limit", self.current_limit))
        if self.encoder_counts is not None:
            counts = whole_number(
                f"encoder_counts={self.encoder_counts!r}", self.encoder_counts, minimum=1, fix="counts per revolution"
            )
            object.__setattr__(self, "encoder_counts", counts)
        real_scalar("current_noise_std", self.current_noise_std, nonnegative=True, fix="a standard deviation [A]")
        seed = whole_number("noise_seed", self.noise_seed, maximum=2**53 - 1)
        object.__setattr__(self, "noise_seed", seed)
        real_scalar("noise_dt", self.noise_dt, positive=True, fix="a period [s]")
        if not isinstance(self.delay, (bool, np.bool_)):
            raise ValueError(f"delay={self.delay!r} must be True or False")

    @property
    def active(self) -> bool:
        """Whether anything differs from the ideal plant."""
        return (
            self.voltage_limit is not None
            or self.current_limit is not None
            or self.encoder_counts is not None
            or self.current_noise_std > 0
            or bool(self.delay)
        )

    def replace(self, **changes: Any) -> Imperfections:
        """A copy with ``changes`` (field name -> value), validated like a new one."""
        import dataclasses

        return dataclasses.replace(self, **changes)

    def values(self, n: int, dt: float | None = None, mode: str = Mode.CONTINUOUS) -> dict[str, np.ndarray]:
        """The run-time parameters (``layout_entries``) for n joints; 0 switches a level off.
        ``dt`` (the integration step) is needed for the continuous mode's noise period."""

        def joints(label: str, v: tuple[float, ...] | None) -> np.ndarray:
            if v is None:
                return np.zeros(n)
            if len(v) not in (1, n):
                raise ValueError(f"{label}={list(v)} has {len(v)} values; the robot has {n} joints")
            return np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()

        every = 0.0
        if self.current_noise_std > 0 and mode == Mode.CONTINUOUS:
            if dt is None:
                raise ValueError("the continuous mode's noise period needs the step dt")
            ratio = self.noise_dt / dt
            every = float(round(ratio))
            if every < 1 or abs(ratio - every) > 1e-9 * ratio:
                raise ValueError(f"noise_dt={self.noise_dt!r} must be a whole multiple of the step dt={dt!r}")
        elif self.current_noise_std > 0:
            every = 1.0  # the sampled mode draws at every controller sample
        step = np.zeros(n) if self.encoder_counts is None else np.full(n, 2.0 * math.pi / self.encoder_counts)
        return {
            "voltage_limit": joints("voltage_limit", _normalised(self.voltage_limit)),
            "current_limit": joints("current_limit", _normalised(self.current_limit)),
            "encoder_step": step,
            "noise_std": np.full(n, float(self.current_noise_std)),
            "noise_seed": np.array([float(self.noise_seed)]),
            "noise_every": np.array([every]),
            "delay": np.array([1.0 if self.delay else 0.0]),
            "noise": np.zeros(n),
        }

    def as_dict(self) -> dict[str, object]:
        """Plain values for metrics.json and the report."""
        return {
            "voltage_limit": None
            if self.voltage_limit is None
            else list(cast("tuple[float, ...]", self.voltage_limit)),
            "current_limit": None
            if self.current_limit is None
            else list(cast("tuple[float, ...]", self.current_limit)),
            "encoder_counts": self.encoder_counts,
            "current_noise_std": self.current_noise_std,
            "noise_seed": self.noise_seed,
            "noise_dt": self.noise_dt,
            "delay": bool(self.delay),
        }


def _on(level: ca.SX) -> ca.SX:
    return level > 0


def drive_voltage(
    u: ca.SX, current: ca.SX, dq: ca.SX, R: ca.SX, Ke: ca.SX, voltage_limit: ca.SX, current_limit: ca.SX
) -> ca.SX:
    """The voltage the drive applies for the command ``u`` (module docstring): the current
    limit's band, then the voltage saturation; a level of 0 passes ``u`` unchanged."""
    back_emf, band = Ke * dq, R * current_limit
    limited = ca.if_else(_on(current_limit), ca.fmin(ca.fmax(u, back_emf - band), back_emf + band), u)
    return ca.if_else(_on(voltage_limit), ca.fmin(ca.fmax(limited, -voltage_limit), voltage_limit), limited)


def measured(q: ca.SX, current: ca.SX, encoder_step: ca.SX, noise_std: ca.SX, noise: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(q_m, I_m): the quantised angles and the noisy currents the controller sees."""
    safe = ca.if_else(_on(encoder_step), encoder_step, 1.0)
    q_m = ca.if_else(_on(encoder_step), safe * ca.floor(q / safe + 0.5), q)
    return q_m, current + noise_std * noise


__all__ = ["DEFAULT_NOISE_DT", "ENTRIES", "Imperfections", "drive_voltage", "layout_entries", "measured"]
