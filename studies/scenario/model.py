"""A simulation scenario: robot, reference, initial state, horizon, step, laws, nominal knowledge."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, TypeVar, cast

import numpy as np

from ...codegen.schemes import SCHEMES, Scheme
from ...codegen.simulator import DEFAULT_BOUND
from ...codegen.sliding import Switching
from ...controllers import Gains, Reference, law_names, law_spec, paper_reference, sinusoid_reference
from ...controllers.imperfections import Imperfections
from ...controllers.modes import Mode
from ...controllers.reference import DEFAULT_HORIZON, ReferenceKind
from ...robot_models.numbers import real_scalar

NameT = TypeVar("NameT", bound=StrEnum)

DEFAULT_DT = 1e-4
"""Default step [s] of the default (exponential) scheme for the sgn and torque-level laws in the
continuous mode: on the two-link benchmark, every law of ``rled reproduce`` over the whole 10 s
within 0.0039 deg of its exact reference (the three-mode Filippov solution for the sgn laws,
Radau at 1e-11 for the torque-level ones), for the paper's plant and for R x 1.15, L x 0.85
(benchmarks/README.md, "The sgn laws against an exact reference")."""

SAMPLED_DT = 5e-5
"""Default plant step [s] of the exponential scheme in the sampled mode (the controller's value
held between samples; the step of before issue 21, not re-checked at DEFAULT_DT)."""


ROBOT_DT: dict[str, float] = {"panda": 2e-4, "ur5": 2e-4}
"""Default steps of the exponential scheme for the sgn and torque-level laws on other robots,
each checked for the full law against RK4 at 5e-6 s (benchmarks/README.md, case 8): panda at
2e-4 s within 1.4e-4 deg and 6.4 mA over 0.2 s and over 2 s, ur5 within 3.3e-4 deg and 16 mA
over 0.2 s. The other laws on these robots were not checked at this step."""


DEFAULT_RTOL = 1e-4
"""Default tolerance (rtol = atol) of the adaptive scheme: the boundary-layer law (epsilon = 50 A)
within 7.8e-4 deg of RK4 at 5e-6 s over 10 s and 7.2e-4 deg over 0.5 s, its window metrics within
3e-5 deg (benchmarks/README.md, case 7)."""


MIN_RTOL = 1e-12
"""Smallest tolerance a scenario takes: the error estimate of a step is itself rounded at ~1e-16 of
the state, so tighter tolerances only shrink the substep towards the driver's floor."""


def _member(kind: type[NameT], field_name: str, value: object) -> NameT:
    """``value`` as a member of the enum ``kind``, or a ValueError naming the field and the choices."""
    try:
        return kind(value)  # type: ignore[arg-type]  # any value: a non-member (a non-str too) raises ValueError
    except ValueError:
        choices = [repr(m.value) for m in kind]
        listed = choices[0] if len(choices) == 1 else ", ".join(choices[:-1]) + " or " + choices[-1]
        raise ValueError(f"Scenario.{field_name} must be {listed}, got {value!r}") from None


def default_scheme(laws: tuple[str, ...], epsilon: float | None, mode: str) -> Scheme:
    """The scheme a scenario takes when none is named: the adaptive one where every law is smooth
    (a boundary layer, or no switching term) in the continuous mode, the exponential one otherwise."""
    smooth = not any(law_spec(name).discontinuous_with(epsilon) for name in laws)
    return Scheme.ADAPTIVE if mode == Mode.CONTINUOUS and smooth and laws else Scheme.EXPONENTIAL


def adaptive_grid(step: float, imperfections: Imperfections, mode: str) -> float:
    """The adaptive scheme's grid for a grid of ``step``: the current sensor's period instead when
    it draws (continuous mode) more often and divides ``step``, so every draw lands on the grid."""
    period = imperfections.noise_dt
    if mode == Mode.CONTINUOUS and imperfections.current_noise_std > 0 and period < step:
        ratio = step / period
        if abs(ratio - round(ratio)) <= 1e-9 * ratio:
            return period
    return step


def default_dt(scheme: str, epsilon: float | None, robot: str | None = None, mode: str = Mode.CONTINUOUS) -> float:
    """The default step of a scheme for a law with (epsilon given) or without a boundary layer.

    Chosen by accuracy on the two-link benchmark (benchmarks/README.md): exponential, sgn and
    torque-level laws at 1e-4 s in the continuous mode (:data:`DEFAULT_DT`; 5e-5 s in the sampled
    mode, :data:`SAMPLED_DT`); boundary layer (epsilon = 50 A) at 2e-5 s: within 0.001 deg of Radau
    (rtol 1e-10) over 0.5 s. RK4 keeps its 1e-5 s, which does not resolve the boundary layer
    (0.16 deg off Radau); rled reproduce --check-step states the check per law.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    if scheme == Scheme.RK4:
        return 1e-5
    if scheme == Scheme.ADAPTIVE:  # the grid of logs and checks; the substeps follow the tolerance
        return DEFAULT_LOG_DT
    if epsilon is not None:
        return 2e-5
    return ROBOT_DT.get(robot or "", DEFAULT_DT if mode == Mode.CONTINUOUS else SAMPLED_DT)


DEFAULT_LOG_DT = 1e-3
PAPER_LAWS = law_names(paper=True)
"""The paper's three laws, and the two other readings of the torque-level law (PAPER_NOTES)."""

if TYPE_CHECKING:
    from ...robot_models import RLEDRobot


MAX_STEPS = 1e11
"""Integration steps one run may take (about a day of compiled simulation at 1 µs a step)."""


@dataclass(frozen=True)
class Scenario:
    """Everything a closed-loop comparison needs; ``paper_scenario()`` is Section IV.

    ``q0``, ``dq0``, ``I0`` are the plant's initial state (radians, rad/s, A); the controller
    starts with w(0) = 0. ``reference`` is "paper" or "sinusoid" (around ``q0`` by default);
    ``mode`` "continuous" (controller evaluated with the plant) or "sampled" (``sample_dt``,
    zero-order hold). ``switching`` is how the continuous mode integrates sgn(I~): "implicit"
    (step-ahead sign, Filippov's solution) or "held" (sgn at the step start, chattering).
    ``robot_overrides`` go to ``robot_models.load_robot``. ``gains`` are the controller's (the
    paper's by default); ``figures`` names the figure set of ``studies.results.figures.FIGURE_SETS``.
    ``scheme`` is "exponential" (the currents' R/L integrated exactly), "rk4" or "adaptive"
    (Rodas5P, or ROS34PW2 on large arms, with error control at tolerance ``rtol``, smooth laws in
    the continuous mode; ``dt`` is then the output grid, default ``log_dt``); None takes
    :func:`default_scheme`. ``dt`` None takes :func:`default_dt`. ``parameters``: run-time overrides of the numbers
    (:func:`studies.simulate.parametric_simulator.parameter_set`: ``load_mass``, a gain field, ``L``/``R``/``Ke``/
    ``KN``/``J``, ``L0``/``R0``/``Ke0``); every law runs on its library with run-time parameters,
    compiled once per structure whatever the numbers. ``imperfections``
    (``controllers.imperfections``): drive limits and sensor effects, none by default (a
    library of its own, their levels run-time values too).
    """

    robot: str = "two_link_benchmark"
    robot_overrides: Mapping[str, object] = field(default_factory=dict)
    reference: str = ReferenceKind.PAPER
    q0: tuple[float, ...] = (float(np.deg2rad(-30.0)), float(np.deg2rad(-70.0)))
    dq0: tuple[float, ...] | None = None
    I0: tuple[float, ...] | None = None
    horizon: float = DEFAULT_HORIZON
    dt: float | None = None
    log_dt: float = DEFAULT_LOG_DT
    laws: tuple[str, ...] = PAPER_LAWS
    gains: Gains = field(default_factory=Gains.paper)
    figures: str = "paper"
    mode: str = Mode.CONTINUOUS
    sample_dt: float | None = None
    bound: float = DEFAULT_BOUND
    switching: str = Switching.IMPLICIT
    scheme: str | None = None
    rtol: float = DEFAULT_RTOL
    parameters: Mapping[str, object] = field(default_factory=dict)
    imperfections: Imperfections = field(default_factory=Imperfections)

    def __post_init__(self) -> None:
        # the names given as strings become their enum members (which compare equal to the strings)
        object.__setattr__(self, "mode", _member(Mode, "mode", self.mode))
        object.__setattr__(self, "switching", _member(Switching, "switching", self.switching))
        object.__setattr__(self, "reference", _member(ReferenceKind, "reference", self.reference))
        if self.scheme is None:
            object.__setattr__(self, "scheme", self._default_scheme())
        object.__setattr__(self, "scheme", _member(Scheme, "scheme", self.scheme))
        if self.scheme == Scheme.ADAPTIVE:
            self._check_adaptive()
        if self.dt is None:  # the scheme's default step for these gains (and controller period)
            object.__setattr__(self, "dt", self._default_step())
        for name in ("horizon", "dt", "log_dt"):  # no magnitude limit: a long horizon is refused by its log size
            real_scalar(f"Scenario.{name}", getattr(self, name), positive=True, limit=None)
        dt = cast(float, self.dt)  # set above when None
        if dt > self.horizon:
            raise ValueError(
                f"Scenario.dt={self.dt} s exceeds the horizon {self.horizon} s; use a step below the horizon"
            )
        if dt > self.log_dt:
            raise ValueError(f"Scenario.dt={self.dt} exceeds log_dt={self.log_dt}; use a smaller step")
        if self.log_dt > self.horizon:
            raise ValueError(
                f"Scenario.log_dt={self.log_dt:g} s exceeds the horizon {self.horizon:g} s, so nothing "
                "after the start would be logged; give a log step below the horizon (rled: --log-dt)"
            )
        steps = self.horizon / cast(float, self.dt)  # set above
        if steps > MAX_STEPS:
            raise ValueError(
                f"Scenario.dt={self.dt:g} s over the horizon {self.horizon:g} s is {steps:.3g} steps, beyond "
                f"the {MAX_STEPS:.0e} one run may take; use a larger dt (rled: --dt) or a shorter horizon"
            )
        if self.mode == Mode.SAMPLED and self.sample_dt is None:
            raise ValueError("Scenario.mode='sampled' needs sample_dt (the controller period in s)")
        if not self.laws:
            raise ValueError("Scenario.laws is empty; name at least one of " + ", ".join(law_names()))
        if not isinstance(self.imperfections, Imperfections):
            raise TypeError(f"Scenario.imperfections must be an Imperfections, got {type(self.imperfections).__name__}")
        if self.imperfections.delay and self.mode != Mode.SAMPLED:
            raise ValueError("Scenario.imperfections.delay (one sample of computation delay) needs mode='sampled'")

    def _default_scheme(self) -> str:
        return default_scheme(tuple(self.laws), None if self.gains is None else self.gains.epsilon, self.mode)

    def _check_adaptive(self) -> None:
        if self.mode != Mode.CONTINUOUS:
            raise ValueError(
                f"Scenario.scheme='adaptive' integrates the continuous mode; mode={self.mode!r} "
                "integrates the plant with a fixed step: use scheme 'exponential' (rled: --scheme exponential)"
            )
        switching = [name for name in self.laws if law_spec(name).discontinuous_with(self.gains.epsilon)]
        if switching:
            raise ValueError(
                f"Scenario.scheme='adaptive' needs smooth laws, and {switching} switch with sgn(I~): "
                "give them a boundary layer (gains epsilon, rled: --epsilon) or use scheme 'exponential'"
            )
        if not (isinstance(self.rtol, (int, float)) and not isinstance(self.rtol, bool) and MIN_RTOL <= self.rtol < 1):
            raise ValueError(
                f"Scenario.rtol={self.rtol!r} must be a number in [{MIN_RTOL:g}, 1), e.g. {DEFAULT_RTOL:g} "
                "(below it the error test asks for more than double precision resolves)"
            )

    def replace(self, **changes: Any) -> Scenario:
        """A copy with fields replaced (validated again); a default scheme follows new laws, gains or
        mode, and a default step a new scheme, gains, mode or log step (:meth:`only` keeps both)."""
        if "scheme" not in changes and any(k in changes for k in ("laws", "gains", "mode")):
            if self.scheme == self._default_scheme():
                changes = {**changes, "scheme": None}
        if "dt" not in changes and any(
            k in changes for k in ("scheme", "gains", "mode", "sample_dt", "laws", "log_dt")
        ):
            if self.dt == self._default_step():
                changes = {**changes, "dt": None}
        return dataclasses.replace(self, **changes)

    def only(self, law: str) -> Scenario:
        """This scenario for one of its laws alone, with the scheme and step the laws share."""
        return self.replace(laws=(law,), scheme=self.scheme, dt=self.dt)

    def refined(self) -> Scenario:
        """The scenario of the step check: dt/2 with a fixed step, rtol/10 with the adaptive scheme."""
        if self.scheme == Scheme.ADAPTIVE:
            return self.replace(rtol=self.rtol / 10)
        return self.replace(dt=cast(float, self.dt) / 2)  # dt is set by __post_init__

    @property
    def run_rtol(self) -> float | None:
        """The tolerance a run passes to the compiled loop (None: the fixed step)."""
        return self.rtol if self.scheme == Scheme.ADAPTIVE else None

    def _default_step(self) -> float:
        """:func:`default_dt` for this scheme, boundary layer and robot; in sampled mode the
        largest step not above it that divides the controller period (so a 1e-4 s controller on
        a robot whose default step is 2e-4 s integrates at 1e-4 s instead of being refused)."""
        epsilon = None if self.gains is None else self.gains.epsilon
        if self.scheme == Scheme.ADAPTIVE:  # the grid the substeps land on: logs, checks, the noise's draws
            return adaptive_grid(self.log_dt, self.imperfections, self.mode)
        step = default_dt(cast(str, self.scheme), epsilon, self.robot, self.mode)  # scheme is set by __post_init__
        period = self.sample_dt
        if self.mode == Mode.SAMPLED and isinstance(period, (int, float)) and np.isfinite(period) and period > 0:
            step = period / max(1, int(np.ceil(period / step * (1 - 1e-12))))
        return step

    def build_reference(self, n: int) -> Reference:
        """The reference trajectory for an n-joint robot."""
        if self.reference == ReferenceKind.PAPER:
            return paper_reference(n)
        return sinusoid_reference(np.asarray(self.q0, dtype=float), amplitude=0.3, frequency_hz=0.25)

    def as_dict(self) -> dict[str, object]:
        """Plain values for metrics.json and the report."""
        return {
            "robot": self.robot,
            "robot_overrides": {
                k: (v if isinstance(v, (int, float, str)) else repr(v)) for k, v in self.robot_overrides.items()
            },
            "reference": self.reference,
            "q0_deg": np.rad2deg(self.q0).tolist(),
            "dq0": None if self.dq0 is None else list(self.dq0),
            "I0": None if self.I0 is None else list(self.I0),
            "horizon": self.horizon,
            "dt": self.dt,
            "log_dt": self.log_dt,
            "laws": list(self.laws),
            "gains": self.gains.as_dict(),
            "figures": self.figures,
            "mode": self.mode,
            "sample_dt": self.sample_dt,
            "bound": self.bound,
            "switching": self.switching,
            "scheme": self.scheme,
            **({"rtol": self.rtol} if self.scheme == Scheme.ADAPTIVE else {}),
            **(
                {"parameters": {k: np.asarray(v, dtype=float).tolist() for k, v in self.parameters.items()}}
                if self.parameters
                else {}
            ),
            **({"imperfections": self.imperfections.as_dict()} if self.imperfections.active else {}),
        }


def paper_scenario(**changes: object) -> Scenario:
    """Section IV: the two-link benchmark, q(0) = (-30, -70) deg, the paper's reference and gains, 10 s."""
    return Scenario().replace(**changes) if changes else Scenario()


def arm_scenario(robot: RLEDRobot, **changes: object) -> Scenario:
    """A default study for another robot: q0 at the middle of its limits, a sinusoid reference,
    ``Gains.default(n)``, the main reading of each of the paper's laws, a tracking figure."""
    lower, upper = robot.position_limits()
    q0 = tuple(float(x) for x in np.clip(0.5 * (lower + upper), -1.0, 1.0))
    base = Scenario(
        robot=robot.name,
        reference=ReferenceKind.SINUSOID,
        q0=q0,
        laws=law_names(paper=True, main_reading=True),
        gains=Gains.default(robot.n),
        figures="tracking",
    )
    return base.replace(**changes) if changes else base


SCENARIOS: dict[str, Callable[[RLEDRobot], Scenario]] = {
    "two_link_benchmark": lambda robot: paper_scenario(),
}
"""The registry of studies written for one catalogue robot: robot name -> its scenario."""


def default_scenario(robot: RLEDRobot, **changes: object) -> Scenario:
    """The study written for ``robot`` (``SCENARIOS``), else ``arm_scenario(robot)``; ``changes`` applied."""
    base = SCENARIOS.get(robot.name, arm_scenario)(robot)
    return base.replace(**changes) if changes else base


def default_gains(robot: RLEDRobot) -> Gains:
    """The gains of ``default_scenario(robot)``: the paper's for the benchmark, ``Gains.default(n)`` otherwise."""
    return default_scenario(robot).gains
