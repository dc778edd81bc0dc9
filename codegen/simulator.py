"""Compiled closed-loop simulator: the whole fixed-step time loop runs in C.

A :class:`~codegen.sim_problem.ClosedLoopProblem` (CasADi functions) is turned into C -- the
CasADi-generated code for its functions plus the hand-written driver
``templates/sim_driver.c`` -- compiled with strict warnings into a shared library (cached by
content hash, see :mod:`codegen.compiler`) and driven through ctypes with NumPy buffers.
Python only validates, allocates, and calls the C loop in chunks (a hundredth of the run first,
then growing to about ``CALL_SECONDS`` each) so that it can show a progress bar and let
Ctrl-C through between chunks; a run's ``wall_s`` is the time inside those calls. All state is explicit and
passed back in, so a run split into chunks is bit-identical to a run in one call.

Schemes
-------
Time is ``t_k = t0 + k*dt`` with an integer step counter (no accumulated round-off).

**Continuous mode** integrates ``dx = rhs(t, x, s)`` with one four-stage scheme,
:mod:`codegen.schemes`: exponential RK4 (ETDRK4) with the diagonal linear part ``decay`` of the
problem integrated exactly, which is classical RK4 when the problem has no decay. The
toolkit's closed loops give ``decay = R/L`` on the motors' currents (``studies.simulate.law_simulator.problem_of``,
scheme "exponential", the default), so the electrical time constant L/R ~ 5e-5 s no longer
bounds the step; a problem may also give ``linear(t, x, dt)``, rates taken at each step's
start (a boundary layer's slope, :func:`codegen.sliding.switching_rates`). The quantities
``s = hold(t_k, x_k)`` are evaluated once at the
start of each step and held over its four stages. This is meant for the sign vector of a
switching robust term such as ``-rho*sgn(e)``: evaluated at the stage points, ``sgn`` would be
sampled on both sides of the switching surface inside one step and RK4's error expansion,
which assumes a smooth right-hand side, would no longer hold (the stage combination can even
produce a switching pattern no physical solution has). With ``s`` held, every step integrates
a smooth vector field, so the method is of order 4 on smooth pieces (ns = 0, or when the
switching function keeps its sign), and on a sliding surface it behaves
like a sampled sliding-mode controller, with chattering of amplitude O(dt) around the
surface and hence a first-order-like error there. A hold may also take the step,
``hold(t_k, x_k, dt)``: :func:`codegen.sliding.implicit_switching_hold` (through the RK4
step) and :func:`codegen.sliding.exponential_switching_hold` (through the exponential step,
its sensitivity from the structure) use that to choose the
sign that lands on the surface at the end of the step (the implicit discretisation of sgn,
Filippov's sliding solution without chattering); :func:`codegen.sliding.filippov_hold` with
:func:`codegen.sliding.equivalent_switched` goes further for the exponential scheme (the
equivalent control at every stage of a step on the surface, a step in which a component reaches
it split into substeps: ``ClosedLoopProblem.split``), which is how the toolkit integrates the
paper's discontinuous robust term by default; a boundary layer (``sgn`` replaced by a
saturation, inside ``rhs`` with ns = 0) restores the smooth case. With classical RK4 the
stiff electrical loop must be resolved by dt: RK4 is explicit and is stable for
``|lambda| dt`` below about 2.78 on a real eigenvalue, so dt <= ~1e-4 for L/R = 5e-5 s, in
practice 1e-5 s.

**Adaptive scheme** (continuous mode, ``run(rtol=...)``, a problem without hold): every step
``dt`` is covered by substeps of the problem's ``method``. ``"ros34pw2"``: the Rosenbrock-W method
ROS34PW2 (:data:`codegen.schemes.ROS34PW2`, order 3, an embedded order-2 error estimate, L-stable),
each substep accepted when the estimate is within ``atol + rtol*|x_i|`` in every component and the
next substep chosen from it (carried across steps and calls, as is the W matrix, which is
evaluated every few substeps: a W-method keeps its order with any matrix). Its W is
``1 - h*gamma*T`` with ``T`` the problem's ``stiff`` Jacobian rows (the motors' currents, which a
boundary layer couples to every state) and ``-diag(lambda)`` elsewhere, so the stiff electrical
loop costs no stability. ``dt`` then only sets the grid the substeps land on (logging, divergence
checks, a sensor's draws). ``"rodas5p"``: the classical Rosenbrock method Rodas5P
(:data:`codegen.schemes.RODAS5P`, order 5, embedded order 4, L-stable, stiffly accurate) with the
whole Jacobian and df/dt taken afresh at every substep (its order needs them exact), Gustafsson's
PI step control and substeps across the grid, whose points are the method's dense output of order
4 (:data:`RODAS_OPTIONS`).

**Sampled mode** models a digital controller. The state is ``x = [xp, xc]``. At every sample
instant ``t_k`` with ``k % sample_every == 0`` (so ``Ts = sample_every*dt``, counted from t0)
the controller is evaluated once, ``(u, dxc) = controller(t_k, xp, xc)``, ``u`` is held until
the next sample (zero-order hold) and the controller state is advanced by explicit Euler over
the sample period, ``xc <- xc + Ts*dxc``, as firmware does. Between samples the plant
``dxp = plant(t, xp, u)`` is integrated by the same step (``decay[:nxp]``) with step ``dt``. The logged ``xc`` therefore
jumps at sample instants. With ``sample_every = 1`` and ``nxc = 0`` this is exactly the
continuous mode with ``hold = controller``.

Logging and divergence
----------------------
Rows ``(t, x, y = outputs(t, x))`` are logged at ``k = 0, log_every, 2*log_every, ...``,
``log_every = log_dt/dt``, into arrays preallocated once for the whole run, so memory is set
by the number of rows, not of steps. The final state is always returned as ``x_final`` (also
when the horizon is not a multiple of ``log_dt``, in which case it is not a log row).

After every step the new state is checked: if any component is NaN or infinite, or
``|x_i| > bound_i`` (``bound`` scalar or per component; ``inf`` disables a component), the
run stops and :class:`SimulationDiverged` is raised; its message names the time, the step and
the offending components with their values, and it carries the partial result logged until
then (``x_final`` = last good state).

Rounding
--------
``log_dt`` and ``sample_dt`` must be integer multiples of ``dt`` (ratio within 1e-9 relative
of an integer). The horizon is rounded *up* to whole steps, a ratio within 1e-9 of an integer
counting as that integer: ``horizon=1.0, dt=1e-5`` gives exactly 100000 steps, and the run
ends at ``t_final = t0 + steps*dt >= t0 + horizon``.

C notes
-------
The generated functions are renamed ``rled_sim_f_<role>`` and generated each into its own
translation unit beside the driver's (a compiler's time grows faster than linearly with the
size of a unit, and the units compile in parallel; the calls are few and large, so nothing is
lost by not inlining them). The units go through the same
emission and build path as the law units: :func:`codegen.emitter.postprocess` (unused work-array
parameters cast to ``void``) and :func:`codegen.host_build.build` (the full strict flags, a content
hash cache); no warning is silenced. The loop allocates nothing; work arrays are
allocated once per run by Python, and the library holds no mutable static data, so runs on
separate threads are safe (ctypes releases the GIL during a call).
"""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import math
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from tqdm import tqdm

from .compiler import build_jobs, load_verified
from .emitter import postprocess
from .host_build import BuildOptions, build
from .schemes import ADAPTIVE_METHODS, Rosenbrock, check_decay, coefficients, rosenbrock_c_table
from .sim_problem import MODES, ClosedLoopProblem, Mode, reference_step

__all__ = [
    "ADAPT_LEN",
    "ADAPT_START",
    "TOL_LEN",
    "ClosedLoopProblem",
    "CompiledSimulator",
    "SimulationCancelled",
    "SimulationDiverged",
    "SimulationError",
    "SimulationResult",
    "compile_simulator",
    "driver_define",
    "reference_step",
    "run_options",
    "simulator_sources",
]

log = logging.getLogger(__name__)

TEMPLATE = Path(__file__).with_name("templates") / "sim_driver.c"
"""The hand-written C driver."""


def driver_define(name: str) -> int:
    """The integer ``#define RLED_SIM_<name>`` of the driver (``templates/sim_driver.c``)."""
    found = re.search(rf"^#define RLED_SIM_{name} (\d+)$", TEMPLATE.read_text(), re.MULTILINE)
    if found is None:
        raise LookupError(f"the driver {TEMPLATE} defines no integer RLED_SIM_{name}")
    return int(found.group(1))


ABI_VERSION = driver_define("ABI_VERSION")
"""The driver's RLED_SIM_ABI_VERSION, which a loaded library must report."""


TOL_LEN = driver_define("TOL_LEN")
"""Length of the driver's run options ``tol`` (RLED_SIM_TOL_LEN): [rtol, atol, largest substep,
first substep, norm, controller, dense output, 0]."""

ADAPT_LEN = driver_define("ADAPT_LEN")
"""Length of the adaptive scheme's state ``adapt`` carried across calls (RLED_SIM_ADAPT_LEN)."""

ADAPT_START: tuple[float, ...] = (0.0, 0.0, 0.0, -1.0) + (0.0,) * (ADAPT_LEN - 4)
"""``adapt`` at a run's start: all zero but its slot 3 (substeps since W was evaluated: -1, never)."""

MAX_LOG_BYTES = 2 * 1024**3
"""Largest log a run may preallocate; beyond it, a larger log_dt is requested."""

RATIO_TOL = 1e-9
"""Relative tolerance for 'integer multiple of dt'."""

ADAPTIVE_OPTIONS: dict[str, object] = {"norm": "max", "controller": "elementary", "dense": False}
"""How the adaptive scheme controls its substeps (the driver's ``tol[4:7]``, see
``templates/sim_driver.c``): the error estimate's max norm or the weighted RMS norm of cvodes
("rms"), the elementary step controller or Gustafsson's PI controller ("pi"), and substeps that
land on every grid point (False) or that run across it, the grid points by cubic Hermite dense
output (True). Measured side by side by the work-precision benchmark
(``benchmarks/case_work_precision.py``, benchmarks/README.md case 11) on the boundary-layer law:
at equal accuracy none of the three is cheaper than the default by more than the run-to-run
spread (PI cuts the rejected substeps from ~6 % to ~2 % but takes more accepted ones; the RMS
norm and the dense output save substeps at a given tolerance, not at a given accuracy), and the
Hermite interpolant of the currents is off by up to ~2e-3 relative where the boundary layer's
saturation has its kink, so the default stays the scheme the accuracy tests were set on."""

RODAS_OPTIONS: dict[str, object] = {"norm": "max", "controller": "pi", "dense": True}
"""The same options for the adaptive scheme's method Rodas5P (``ClosedLoopProblem.method``
"rodas5p"): the max norm, Gustafsson's PI controller and substeps across the grid, the grid points
by the method's own dense output of order 4 (benchmarks/README.md case 11). With cvodes' RMS norm
the boundary-layer loop's currents are 0.10 A off Radau at rtol 1e-4 over its first 50 ms (0.015 A
with the max norm), where the tests hold the adaptive default to 0.1 A."""

CALL_SECONDS = 0.05
"""Without ``chunks``, a run's C calls grow until each takes about this long: between two calls
the running thread needs the GIL, which figures or checks drawn on other threads may hold for
milliseconds at a time (``studies.jobs.reproduce`` runs them side by side). A progress bar does
not need finer calls: tqdm redraws at most every 0.1 s."""

DEFAULT_BOUND = 1e6
"""Default divergence bound: a run stops when a state component leaves ``|x_i| <= bound``."""

_STATUS_OK, _STATUS_DIVERGED, _STATUS_EVAL_FAILED, _STATUS_BAD_CALL, _STATUS_STEP_FAILED = 0, 1, 2, 3, 4
_MODE_IDS: dict[str, int] = {Mode.CONTINUOUS: 0, Mode.SAMPLED: 1}  # a Mode is a str, so is a plan's mode
_FUNCTION_NAMES = {1: "rhs", 2: "hold", 3: "plant", 4: "controller", 5: "outputs", 6: "linear", 7: "stiff"}
_INFO_FIELDS = (  # layout of rled_sim_info's output, see RLED_SIM_INFO_* in the driver
    "abi",
    "nx",
    "ns",
    "nxp",
    "nxc",
    "nu",
    "ny",
    "sz_w",
    "sz_iw",
    "int_size",
    "real_size",
    "modes",
    "np",
)
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class SimulationError(RuntimeError):
    """A CasADi function failed inside the compiled loop."""


class SimulationCancelled(RuntimeError):
    """A run stopped between two chunks because its ``cancel`` event was set (e.g. Ctrl-C in the
    thread that started runs on other threads)."""


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Logged trajectory of one run (arrays are read-only).

    ``t[K]``, ``x[K, nx]`` and ``y[K, ny]`` are the log rows; ``x_final`` is the state at
    ``t_final`` after ``steps`` steps (the last good state if the run diverged). With the
    adaptive scheme (``rtol`` not None) ``substeps`` and ``rejected`` count its accepted and
    rejected substeps; the fixed step leaves them 0. ``parameters``: the run-time parameters p the
    run took (empty without them), e.g. to evaluate the loop's functions along ``x``.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    x_final: np.ndarray
    t_final: float
    steps: int
    dt: float
    log_dt: float
    sample_dt: float | None
    mode: str
    wall_s: float
    rtol: float | None = None
    substeps: int = 0
    rejected: int = 0
    parameters: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def ns_per_step(self) -> float:
        """Wall time per step in nanoseconds (NaN if no step was taken)."""
        return self.wall_s / self.steps * 1e9 if self.steps else math.nan


class SimulationDiverged(RuntimeError):
    """The state became non-finite or left its bound; carries the partial result.

    Attributes: ``t`` and ``step`` of the offending state, ``state`` (that state),
    ``components`` (indices that violated the rule), ``bound`` (per component) and
    ``result`` (a :class:`SimulationResult` with the rows logged before it).
    """

    def __init__(
        self,
        message: str,
        *,
        t: float,
        step: int,
        state: np.ndarray,
        components: tuple[int, ...],
        bound: np.ndarray,
        result: SimulationResult,
    ) -> None:
        super().__init__(message)
        self.t = t
        self.step = step
        self.state = state
        self.components = components
        self.bound = bound
        self.result = result

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        """Picklable (e.g. raised in a worker process of a parameter sweep)."""
        fields = {
            "t": self.t,
            "step": self.step,
            "state": self.state,
            "components": self.components,
            "bound": self.bound,
            "result": self.result,
        }
        return _restore_diverged, (str(self), fields)


def _restore_diverged(message: str, fields: dict[str, object]) -> SimulationDiverged:
    return SimulationDiverged(message, **fields)  # type: ignore[arg-type]  # the fields __reduce__ took from one


def _offending(state: np.ndarray, bound: np.ndarray) -> tuple[int, ...]:
    bad = ~np.isfinite(state) | (np.abs(state) > bound)
    return tuple(int(i) for i in np.flatnonzero(bad))


def _divergence_message(
    t: float, step: int, state: np.ndarray, bound: np.ndarray, components: tuple[int, ...], rows: int, t_last: float
) -> str:
    shown = components[:8]
    parts = []
    for i in shown:
        v = state[i]
        why = f" (|x[{i}]| > bound {bound[i]:.6g})" if np.isfinite(v) else ""
        parts.append(f"x[{i}]={v:.6g}{why}")
    more = f" and {len(components) - len(shown)} more" if len(components) > len(shown) else ""
    return (
        f"simulation diverged at t={t:.9g} s (step {step}): {', '.join(parts)}{more}; "
        f"the partial result holds {rows} logged rows up to t={t_last:.9g} s. "
        "Reduce dt (the explicit part of the step must resolve the fastest loop it holds), check the gains and "
        "the initial state, or raise bound if these values are legitimate"
    )


def _is_real(value: object) -> bool:
    """True for a finite real number (bool excluded)."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
    )


def _ratio(name: str, value: float, dt: float) -> int:
    """``value/dt`` as a positive integer, or ValueError naming the value and a fix."""
    if not (_is_real(value) and value > 0):
        raise ValueError(f"{name}={value!r} must be a positive finite number of seconds")
    r = float(value) / dt
    n = round(r)
    if n < 1 or abs(r - n) > RATIO_TOL * max(1.0, r):
        lo, hi = max(1, math.floor(r)), max(1, math.ceil(r))
        raise ValueError(
            f"{name}={value!r} is not an integer multiple of dt={dt!r} (ratio {r:.12g}); "
            f"use {name}={lo * dt:.12g} or {name}={hi * dt:.12g}, or change dt"
        )
    return int(n)


def _whole_steps(horizon: float, dt: float) -> int:
    """Steps covering ``horizon``, rounded up; a ratio within RATIO_TOL of an integer snaps."""
    if not (_is_real(horizon) and horizon > 0):
        raise ValueError(f"horizon={horizon!r} must be a positive finite number of seconds")
    r = float(horizon) / dt
    n = round(r)
    if abs(r - n) <= RATIO_TOL * max(1.0, r):
        return max(1, int(n))
    return int(math.ceil(r))


@dataclass(frozen=True, eq=False)
class CompiledSimulator:
    """A closed loop compiled into a shared library; call :meth:`run` to simulate.

    Build it with :func:`compile_simulator`. Holds no run state: every run allocates its own
    buffers, so one simulator may serve several runs, also concurrently from threads.
    """

    problem: ClosedLoopProblem
    name: str
    library: Path
    key: str
    cached: bool
    _lib: ctypes.CDLL = field(repr=False)
    _info: dict[str, int] = field(repr=False)
    _hoisted: ca.Function | None = field(default=None, repr=False)  # p -> w, appended to p per run

    @property
    def modes(self) -> tuple[str, ...]:
        """The modes compiled into this library."""
        return self.problem.modes

    @property
    def work_sizes(self) -> tuple[int, int]:
        """(reals, integers) of the work arrays one run of the library needs (``rled_sim_info``)."""
        return self._info["sz_w"], self._info["sz_iw"]

    def run(
        self,
        x0: Sequence[float] | np.ndarray,
        *,
        horizon: float,
        dt: float,
        t0: float = 0.0,
        log_dt: float | None = None,
        mode: str | None = None,
        sample_dt: float | None = None,
        bound: float | Sequence[float] | np.ndarray = DEFAULT_BOUND,
        progress: bool | None = None,
        chunks: int | None = None,
        decay: Sequence[float] | np.ndarray | None = None,
        cancel: threading.Event | None = None,
        rtol: float | None = None,
        atol: float | None = None,
        max_substep: float | None = None,
        first_substep: float | None = None,
        parameters: Sequence[float] | np.ndarray | None = None,
    ) -> SimulationResult:
        """Simulate from ``x0`` at ``t0`` over ``horizon`` seconds with fixed step ``dt``.

        ``log_dt`` (default ``dt``) sets the log spacing, ``mode`` defaults to continuous when the
        problem has rhs (else sampled), ``sample_dt`` is the controller period of the sampled mode, ``bound`` the
        divergence bound (scalar or per component), ``progress`` shows a tqdm bar (None: only
        on a terminal), ``chunks`` is the number of C calls the horizon is split into (None: a hundredth of
        the run first, then calls that grow to about :data:`CALL_SECONDS` each, with or without a
        progress bar, so that a thread running the loop takes the GIL back a few times per run
        instead of 100).
        ``decay`` replaces the problem's rates of the exactly integrated linear part for this run
        (e.g. R/L of the run's true motors, ``studies.simulate.parametric_simulator``); the scheme's coefficients are
        computed from it per run, nothing is compiled. ``cancel``: an event checked between chunks;
        once set, the run stops with :class:`SimulationCancelled`. ``rtol`` (continuous mode, no
        hold) selects the adaptive scheme: each step ``dt`` is covered by substeps (ROS34PW2 or Rodas5P, the problem's ``method``) chosen
        so that the embedded error estimate stays below ``atol + rtol*|x|`` in every component
        (``atol`` defaults to ``rtol``); ``dt`` is then the grid of logging and divergence checks,
        ``max_substep`` caps the substep and ``first_substep`` replaces the estimated first one.
        ``parameters``: the run's values of the problem's run-time parameters p (required when
        the problem has them, ``ClosedLoopProblem.parameters``), passed to every function call.
        Raises ValueError on bad arguments, :class:`SimulationDiverged` on divergence and
        :class:`SimulationError` when a function fails or the adaptive substep collapses.
        """
        plan = _plan(
            self.problem,
            x0,
            horizon=horizon,
            dt=dt,
            t0=t0,
            log_dt=log_dt,
            mode=mode,
            sample_dt=sample_dt,
            bound=bound,
            chunks=chunks,
            decay=decay,
            rtol=rtol,
            atol=atol,
            substeps=(max_substep, first_substep),
            parameters=parameters,
        )
        if self._hoisted is not None:  # the parts of the functions that depend on p alone, once per run
            w = np.asarray(self._hoisted(ca.DM(plan.parameters)).full(), dtype=float).ravel()
            plan = dataclasses.replace(plan, parameters=np.concatenate([plan.parameters, w]))
        buffers = _Buffers.allocate(self.problem, plan, self._info)
        log.debug(
            "%s: %d steps of %g s in %s mode, %d log rows, chunks of %d",
            self.name,
            plan.steps,
            plan.dt,
            plan.mode,
            plan.rows,
            plan.chunk,
        )
        status, done, wall = self._loop(plan, buffers, progress, cancel)
        res = _outcome(plan, buffers, status, done, wall, self.library)
        log.info(
            "%s: %d steps in %.3f s (%.0f ns/step), %d rows", self.name, plan.steps, wall, res.ns_per_step, plan.rows
        )
        return res

    def _loop(
        self, plan: _RunPlan, b: _Buffers, progress: bool | None, cancel: threading.Event | None = None
    ) -> tuple[int, int, float]:
        """Call the C loop in chunks; (status, steps done, wall seconds inside the C calls)."""
        run = self._lib.rled_sim_run
        mode_id = _MODE_IDS[plan.mode]
        status, done = _STATUS_OK, 0
        with tqdm(
            total=plan.steps,
            desc=self.name,
            unit="step",
            unit_scale=True,
            leave=False,
            disable=None if progress is None else not progress,
        ) as bar:
            chunk, grow = plan.chunk, plan.grow_chunks
            inside = 0.0  # the time in the C calls: the run's own, not its waits for the GIL between them
            while done < plan.steps:
                if cancel is not None and cancel.is_set():
                    raise SimulationCancelled(f"{self.name}: run cancelled after {done} of {plan.steps} steps")
                n = min(chunk, plan.steps - done)
                called = time.perf_counter()
                try:
                    status = run(
                        mode_id,
                        done,
                        n,
                        plan.log_every,
                        plan.sample_every,
                        plan.t0,
                        plan.dt,
                        int(done == 0),
                        b.x,
                        b.u,
                        b.par,
                        plan.bound,
                        plan.coef,
                        plan.decay,
                        plan.tol,
                        b.adapt,
                        b.log_t,
                        b.log_x,
                        b.log_y,
                        plan.rows,
                        b.n_logged,
                        b.x_fail,
                        b.info,
                        b.w,
                        b.iw,
                    )
                except ctypes.ArgumentError as exc:
                    # Ctrl-C while ctypes converts the arguments arrives wrapped; it is still Ctrl-C.
                    if isinstance(exc.__context__, KeyboardInterrupt) or "KeyboardInterrupt" in str(exc):
                        raise KeyboardInterrupt from exc
                    raise
                seconds = time.perf_counter() - called
                inside += seconds
                if status != _STATUS_OK:
                    break
                done = int(b.info[0])
                bar.update(n)
                if grow and seconds < CALL_SECONDS:
                    chunk = int(min(chunk * 8, max(chunk + 1, chunk * CALL_SECONDS / max(seconds, 1e-6))))
        return status, done, inside


@dataclass(frozen=True, eq=False)
class _RunPlan:
    """A validated run: the step grid, the scheme's coefficients and the log size."""

    mode: str
    dt: float
    t0: float
    steps: int
    log_every: int
    sample_every: int
    chunk: int
    rows: int
    x0: np.ndarray
    bound: np.ndarray
    coef: np.ndarray
    decay: np.ndarray
    tol: np.ndarray  # [rtol, atol, max, first substep, norm, controller, dense, 0]; zeros: the fixed step
    parameters: np.ndarray  # p of the run, then w (the driver writes the sensor noise's entries)
    n_parameters: int  # the entries of p (0 without run-time parameters)
    grow_chunks: bool = False  # chunks not given: calls grow to about CALL_SECONDS


def _plan(
    p: ClosedLoopProblem,
    x0: Sequence[float] | np.ndarray,
    *,
    horizon: float,
    dt: float,
    t0: float,
    log_dt: float | None,
    mode: str | None,
    sample_dt: float | None,
    bound: float | Sequence[float] | np.ndarray,
    chunks: int | None,
    decay: Sequence[float] | np.ndarray | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    substeps: tuple[float | None, float | None] = (None, None),
    parameters: Sequence[float] | np.ndarray | None = None,
) -> _RunPlan:
    """Validate the arguments of :meth:`CompiledSimulator.run`; every error names a fix."""
    nx, ny = p.nx, p.ny
    if mode is None:
        mode = p.modes[0]  # "continuous" whenever the problem has it
    if mode not in MODES:
        raise ValueError(f"mode={mode!r} is unknown; use one of {MODES}")
    if mode not in p.modes:
        missing = "rhs" if mode == Mode.CONTINUOUS else "plant and controller"
        raise ValueError(f"mode={mode!r} is not available: the problem has no {missing} (it supports {p.modes})")
    if not (_is_real(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} must be a positive finite step in seconds")
    dt = float(dt)
    if not _is_real(t0):
        raise ValueError(f"t0={t0!r} must be a finite time in seconds")
    steps = _whole_steps(horizon, dt)
    log_every = 1 if log_dt is None else _ratio("log_dt", log_dt, dt)
    if mode == Mode.SAMPLED:
        if sample_dt is None:
            raise ValueError("mode='sampled' needs sample_dt, the controller period (a multiple of dt)")
        sample_every = _ratio("sample_dt", sample_dt, dt)
    else:
        if sample_dt is not None:
            raise ValueError(f"sample_dt={sample_dt!r} is only meaningful with mode='sampled'; drop it or switch mode")
        sample_every = 1
    grow_chunks = chunks is None
    chunks = 100 if chunks is None else chunks
    if isinstance(chunks, bool) or not isinstance(chunks, (int, np.integer)) or chunks < 1:
        raise ValueError(f"chunks={chunks!r} must be a positive integer (or None)")

    x = np.array(x0, dtype=float)  # a copy: the C loop writes the state in place
    if x.ndim != 1 or x.shape[0] != nx:
        raise ValueError(f"x0 has shape {np.shape(x0)}, expected ({nx},) (nx of the problem)")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.isfinite(x)).tolist()
        raise ValueError(f"x0 has non-finite entries at indices {bad}: {x}")
    b = np.asarray(bound, dtype=float)
    if b.ndim == 0:
        b = np.full(nx, float(b))
    if b.shape != (nx,):
        raise ValueError(f"bound has shape {b.shape}; give a scalar or one bound per state, shape ({nx},)")
    if np.any(np.isnan(b)) or np.any(b <= 0):
        raise ValueError(f"bound={b} must be positive (inf disables a component)")
    b = np.ascontiguousarray(b)
    outside = list(_offending(x, b))
    if outside:
        raise ValueError(
            f"x0 violates the divergence bound at indices {outside}: values "
            f"{x[outside].tolist()}, bounds {b[outside].tolist()}; raise bound"
        )
    rows = steps // log_every + 1
    log_bytes = rows * (1 + nx + ny) * 8
    if log_bytes > MAX_LOG_BYTES:
        suggestion = math.ceil(log_bytes / MAX_LOG_BYTES) * log_every * dt
        raise ValueError(
            f"logging every {log_every * dt:.6g} s over {float(steps):.6g} steps needs {float(rows):.6g} rows "
            f"({log_bytes / 1024**3:.3g} GiB); use log_dt >= {suggestion:.6g} (rled: --log-dt) or a shorter horizon"
        )
    decay = np.ascontiguousarray(p.decay if decay is None else check_decay(decay, nx), dtype=float)
    tol = run_options(p, mode, rtol, atol, substeps)
    values = _parameter_values(p, parameters)
    return _RunPlan(
        mode=mode,
        dt=dt,
        t0=float(t0),
        steps=steps,
        log_every=log_every,
        sample_every=sample_every,
        chunk=max(1, math.ceil(steps / chunks)),
        grow_chunks=grow_chunks,
        rows=rows,
        x0=x,
        bound=b,
        coef=np.ascontiguousarray(coefficients(decay, dt)).ravel(),
        decay=decay,
        tol=tol,
        parameters=values,
        n_parameters=p.parameters,
    )


def _parameter_values(p: ClosedLoopProblem, parameters: Sequence[float] | np.ndarray | None) -> np.ndarray:
    """The run's p, checked against the problem's run-time parameters (a fresh array: the driver
    writes the sensor noise into it)."""
    if parameters is None:
        if p.parameters:
            raise ValueError(
                f"this simulator takes {p.parameters} run-time parameters p; give parameters= "
                "(studies.simulate.parametric_simulator packs them from a ParameterSet)"
            )
        return np.zeros(1)
    values = np.array(parameters, dtype=float).reshape(-1)
    if values.size != p.parameters:
        raise ValueError(f"parameters has {values.size} values; this simulator takes {p.parameters}")
    if not np.all(np.isfinite(values)):
        bad = np.flatnonzero(~np.isfinite(values)).tolist()
        raise ValueError(f"parameters has non-finite entries at indices {bad}: {values[bad].tolist()}")
    return values if values.size else np.zeros(1)


def run_options(
    p: ClosedLoopProblem, mode: str, rtol: float | None, atol: float | None, substeps: tuple[float | None, float | None]
) -> np.ndarray:
    """The driver's run options ``tol`` (:data:`TOL_LEN` values) of a run of ``p`` in ``mode``:
    [rtol, atol, max substep, first substep] of the adaptive scheme (0 for a substep: none, chosen
    by the driver) and the options of its method (:data:`ADAPTIVE_OPTIONS`, :data:`RODAS_OPTIONS`); zeros for the fixed step (``rtol`` None).
    ValueError with the fix when the options do not fit the problem."""
    if rtol is None:
        given = {
            k: v
            for k, v in zip(("atol", "max_substep", "first_substep"), (atol, *substeps), strict=False)
            if v is not None
        }
        if given:
            raise ValueError(
                f"{given} given without rtol; the fixed-step scheme has no tolerance or substep: "
                "give rtol as well (the adaptive scheme) or drop them"
            )
        return np.zeros(TOL_LEN)
    atol = rtol if atol is None else atol
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (_is_real(value) and 0 < value < 1):
            raise ValueError(f"{name}={value!r} must be a number in (0, 1), e.g. 1e-6")
    if mode != Mode.CONTINUOUS:
        raise ValueError(
            f"rtol={rtol!r}: the adaptive scheme integrates the continuous mode; the {mode} "
            "mode's plant is integrated with the fixed step (drop rtol)"
        )
    if p.hold is not None:
        raise ValueError(
            f"rtol={rtol!r}: the adaptive scheme needs a smooth right-hand side, and this "
            "problem holds a switching vector over each fixed step (a sgn law); drop rtol "
            "(the fixed-step scheme) or give the law a boundary layer (epsilon)"
        )
    for name, substep in zip(("max_substep", "first_substep"), substeps, strict=False):
        if substep is not None and not (_is_real(substep) and substep > 0):
            raise ValueError(f"{name}={substep!r} must be a positive finite number of seconds (or None)")
    options = RODAS_OPTIONS if p.method == "rodas5p" else ADAPTIVE_OPTIONS
    tol = np.zeros(TOL_LEN)
    tol[:7] = [
        float(rtol),
        float(atol),
        *(0.0 if v is None else float(v) for v in substeps),
        float(options["norm"] == "rms"),
        float(options["controller"] == "pi"),
        float(bool(options["dense"])),
    ]
    return tol


@dataclass(frozen=True, eq=False)
class _Buffers:
    """The arrays one run hands to C: state, held control, log, work and status."""

    x: np.ndarray
    u: np.ndarray
    log_t: np.ndarray
    log_x: np.ndarray
    log_y: np.ndarray
    x_fail: np.ndarray
    info: np.ndarray
    n_logged: np.ndarray
    w: np.ndarray
    iw: np.ndarray
    adapt: np.ndarray  # the adaptive scheme: next substep, accepted and rejected counts, substeps since W
    par: np.ndarray  # the run-time parameters p, carried across calls (the noise entries change)

    @classmethod
    def allocate(cls, p: ClosedLoopProblem, plan: _RunPlan, info: dict[str, int]) -> _Buffers:
        return cls(
            x=plan.x0.copy(),
            u=np.zeros(max(2 * p.nu, 1)),
            log_t=np.zeros(plan.rows),  # [applied, pending]
            log_x=np.zeros((plan.rows, p.nx)),
            log_y=np.zeros((plan.rows, max(p.ny, 0))),
            x_fail=np.zeros(p.nx),
            info=np.zeros(2, dtype=np.int64),
            n_logged=np.zeros(1, dtype=np.int64),
            w=np.zeros(max(info["sz_w"], 1)),
            iw=np.zeros(max(info["sz_iw"], 1), dtype=np.int64),
            adapt=np.array(ADAPT_START),
            par=plan.parameters.copy(),
        )


def _outcome(plan: _RunPlan, b: _Buffers, status: int, done: int, wall: float, library: Path) -> SimulationResult:
    """Decode the C loop's status: the result, or the exception that says what happened."""
    k = int(b.n_logged[0])
    t0, dt = plan.t0, plan.dt
    taken = np.array(plan.parameters[: plan.n_parameters])
    taken.setflags(write=False)

    def result(n_steps: int) -> SimulationResult:
        arrays = [np.array(a[:k]) for a in (b.log_t, b.log_x, b.log_y)]
        final = b.x.copy()
        for a in (*arrays, final):
            a.setflags(write=False)
        return SimulationResult(
            t=arrays[0],
            x=arrays[1],
            y=arrays[2],
            x_final=final,
            t_final=t0 + n_steps * dt,
            steps=n_steps,
            dt=dt,
            log_dt=plan.log_every * dt,
            sample_dt=plan.sample_every * dt if plan.mode == Mode.SAMPLED else None,
            mode=plan.mode,
            wall_s=wall,
            rtol=float(plan.tol[0]) if plan.tol[0] > 0 else None,
            substeps=int(b.adapt[1]),
            rejected=int(b.adapt[2]),
            parameters=taken,
        )

    if status == _STATUS_DIVERGED:
        bad_step = int(b.info[0])
        t_bad = t0 + bad_step * dt
        state = b.x_fail.copy()
        components = _offending(state, plan.bound)
        partial = result(bad_step - 1)
        t_last = float(partial.t[-1]) if k else t0
        message = _divergence_message(t_bad, bad_step, state, plan.bound, components, k, t_last)
        log.info(message)
        raise SimulationDiverged(
            message, t=t_bad, step=bad_step, state=state, components=components, bound=plan.bound, result=partial
        )
    if status == _STATUS_EVAL_FAILED:
        which = _FUNCTION_NAMES.get(int(b.info[1]), f"function #{int(b.info[1])}")
        at = t0 + int(b.info[0]) * dt
        raise SimulationError(
            f"the {which} function returned an error at t={at:.9g} s (step {int(b.info[0])}), "
            f"state {b.x.tolist()}; evaluate the problem's {which} there in Python to see why"
        )
    if status == _STATUS_STEP_FAILED:
        at = float(b.adapt[4])  # the integrator's own time, which may run ahead of the grid
        raise SimulationError(
            f"the adaptive substep fell to {b.adapt[0]:.3g} s near t={at:.9g} s (step {int(b.info[0])}) after "
            f"{int(b.adapt[1])} accepted and {int(b.adapt[2])} rejected substeps, state {b.x.tolist()}: the "
            f"right-hand side is not smooth there or the state runs away; loosen rtol={plan.tol[0]:g} or "
            "use the fixed-step scheme (no rtol; rled: --scheme exponential)"
        )
    if status != _STATUS_OK or done != plan.steps or k != plan.rows:
        raise RuntimeError(
            f"internal error in {library}: status {status} after {done}/{plan.steps} steps and "
            f"{k}/{plan.rows} log rows; rebuild with a clean cache (RLED_CACHE_DIR) and report this"
        )
    return result(plan.steps)


def _config_block(problem: ClosedLoopProblem, functions: dict[str, ca.Function]) -> str:
    """``#define`` lines telling the driver the sizes and which functions exist."""
    fs = list(functions.values())
    method = ADAPTIVE_METHODS[problem.method]
    values = {
        "NX": problem.nx,
        "NS": problem.ns,
        "NXP": problem.nxp,
        "NXC": problem.nxc,
        "NU": problem.nu,
        "NY": problem.ny,
        "NP": next((f.numel_in(3) for f in fs if f.n_in() > 3), 0),  # [p, w]
        "HAS_CONTINUOUS": int("rhs" in functions),
        "HAS_HOLD": int("hold" in functions),
        "HAS_LINEAR": int("linear" in functions),
        "HAS_SAMPLED": int("plant" in functions),
        "HAS_OUTPUTS": int("outputs" in functions),
        "HAS_STIFF": int("stiff" in functions),
        "STIFF_ROW": problem.stiff_row if problem.stiff is not None else 0,
        "STIFF_N": problem.stiff_count,
        "RODAS": int(isinstance(method, Rosenbrock)),
        "ROD_STAGES": method.stages if isinstance(method, Rosenbrock) else 0,
        "SZ_ARG": max([4, *(f.sz_arg() for f in fs)]),
        "SZ_RES": max([2, *(f.sz_res() for f in fs)]),
        "SZ_IW": max([0, *(f.sz_iw() for f in fs)]),
        "SZ_W": max([0, *(f.sz_w() for f in fs)]),
        "NOISE_ROW": problem.rows.noise,
        "NOISE_N": problem.rows.noise_count,
        "NOISE_SEED_ROW": problem.rows.seed,
        "NOISE_EVERY_ROW": problem.rows.every,
        "DELAY_ROW": problem.rows.delay,
        "SPLIT": problem.split,
        "SPLIT_STEPS": problem.split_steps,
    }
    return "\n".join(f"#define RLED_SIM_{k} {v}" for k, v in values.items())


_CASADI_TYPES = "#define casadi_real double\n#define casadi_int long long int"


def _prototypes(role: str) -> str:
    """Declarations of the CasADi entry points of ``rled_sim_f_<role>`` that the driver calls."""
    f = f"rled_sim_f_{role}"
    return "\n".join(
        [
            f"int {f}(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);",
            f"int {f}_checkout(void);",
            f"void {f}_release(int mem);",
            f"void {f}_incref(void);",
            f"void {f}_decref(void);",
        ]
    )


_PARAMETER_READ = re.compile(r"\barg\[3\]\? arg\[3\]\[(\d+)\] : 0")


def parameter_reads(code: str) -> str:
    """``code`` with CasADi's null check dropped from the reads of the fourth input, [p, w]: the
    driver passes that array in every call (``rled_sim_call``: ``arg[3] = ws->par``), so the check,
    one branch per read, only costs (about 40 reads per call of the two-link full law, the part of
    a run-time-parameter step that folding the numbers in saves besides the arithmetic)."""
    return _PARAMETER_READ.sub(r"arg[3][\1]", code)


def _sources(name: str, problem: ClosedLoopProblem, expand: bool) -> dict[str, str]:
    """The C sources of the simulator library, file name -> text.

    One translation unit per CasADi function (``<name>_<role>.c``), so that the compiler's time,
    superlinear in a function's size, is paid per function and the units compile in parallel
    (:func:`codegen.compiler.build_shared` with ``jobs``), and the driver ``<name>.c``: the
    configuration block, the functions' prototypes and ``templates/sim_driver.c``.
    """
    functions = problem.c_functions(expand=expand)
    files = {}
    for role, f in functions.items():
        cg = ca.CodeGenerator(f"{name}_{role}", {"casadi_real": "double", "casadi_int": "long long int"})
        cg.add(f)
        code = postprocess(cg.dump(), "double")
        if problem.parameters and f.n_in() == 4:
            code = parameter_reads(code)
        files[f"{name}_{role}.c"] = "\n".join(
            [
                f"/* Function {role} of the compiled closed-loop simulator {name!r}, generated by "
                "codegen.simulator; do not edit.",
                f" *   {f}",
                " */",
                _CASADI_TYPES,
                code,
            ]
        )
    signatures = "\n".join(f" *   {f}" for f in functions.values())
    files[f"{name}.c"] = "\n".join(
        [
            f"/* Compiled closed-loop simulator {name!r}, generated by codegen.simulator; do not edit.",
            f" * Driver; the functions are in {', '.join(f'{name}_{role}.c' for role in functions)}:",
            signatures,
            " */",
            _config_block(problem, functions),
            _CASADI_TYPES,
            "#if RLED_SIM_HAS_CONTINUOUS",
            rosenbrock_c_table(ADAPTIVE_METHODS[problem.method]),
            "#endif",
            *(_prototypes(role) for role in functions),
            "",
            TEMPLATE.read_text(),
        ]
    )
    return files


def simulator_sources(problem: ClosedLoopProblem, name: str = "rled_sim", expand: bool = True) -> dict[str, str]:
    """The C sources :func:`compile_simulator` builds for ``problem`` (file name -> text), for
    shipping the same loop in another library (an FMI unit, ``codegen.fmi``)."""
    return _sources(name, problem, expand)


def compile_simulator(
    problem: ClosedLoopProblem,
    *,
    name: str = "rled_sim",
    cache_dir: Path | str | None = None,
    expand: bool = True,
    compiler: str | None = None,
) -> CompiledSimulator:
    """Generate, compile (strict flags, cached by content hash) and load ``problem``'s simulator.

    ``name`` (a C identifier) names the library; ``cache_dir`` overrides ``$RLED_CACHE_DIR``;
    ``expand`` expands MX functions to SX where possible (faster C); ``compiler`` names the
    compiler a shipped library was built with (:func:`codegen.compiler.build_shared`). The
    generated sources (one per function and the driver, compiled in ``$RLED_BUILD_JOBS``
    processes, default the CPU count) are kept next to the library for inspection.
    """
    if not isinstance(problem, ClosedLoopProblem):
        raise TypeError(f"problem must be a ClosedLoopProblem, got {type(problem).__name__}")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ValueError(f"name={name!r} must be a C identifier (letters, digits, underscores), e.g. 'arm_sim'")
    sources = _sources(name, problem, expand)
    with tempfile.TemporaryDirectory(prefix="rled_sim_") as tmp:
        paths = [Path(tmp) / file for file in sources]
        for path in paths:
            path.write_text(sources[path.name])
        options: BuildOptions = {
            "name": name,
            "real": "double",
            "jobs": build_jobs(),
            "compiler": compiler,
            "cache_dir": Path(cache_dir) if cache_dir is not None else None,
        }
        built = build(paths, **options)
        fresh_options: BuildOptions = {**options, "fresh": True}
        driver_parameters = problem.driver_parameters(expand=expand)
        built, (lib, info) = load_verified(
            built,
            lambda library: _open(library, problem, driver_parameters),
            lambda: build(paths, **fresh_options),
        )
        for path in paths:
            kept = built.library.with_name(path.name)
            if not kept.exists():
                shutil.copyfile(path, kept)
    _declare(lib)
    log.info("simulator %s %s (%s)", name, "from cache" if built.cached else "compiled", built.library)
    return CompiledSimulator(
        problem=problem,
        name=name,
        library=built.library,
        key=built.key,
        cached=built.cached,
        _lib=lib,
        _info=info,
        _hoisted=problem.hoisted(expand=expand),
    )


def _open(library: Path, problem: ClosedLoopProblem, driver_parameters: int) -> tuple[ctypes.CDLL, dict[str, int]]:
    """Load a simulator library and check that its sizes and ABI are the problem's
    (``driver_parameters``: the size of its parameter vector [p, w])."""
    lib = ctypes.CDLL(str(library))
    info = _load_info(lib, library)
    expected = {
        "abi": ABI_VERSION,
        "nx": problem.nx,
        "ns": problem.ns,
        "nxp": problem.nxp,
        "nxc": problem.nxc,
        "nu": problem.nu,
        "ny": problem.ny,
        "np": driver_parameters,
        "int_size": 8,
        "real_size": 8,
    }
    mismatch = {k: (info[k], v) for k, v in expected.items() if info[k] != v}
    if mismatch:
        raise RuntimeError(
            f"{library} does not match the problem ({mismatch}, as (library, expected)); "
            "delete that cached build and compile again"
        )
    return lib, info


def _load_info(lib: ctypes.CDLL, path: Path) -> dict[str, int]:
    try:
        fn = lib.rled_sim_info
    except AttributeError as exc:
        raise RuntimeError(f"{path} has no rled_sim_info; it is not a simulator library") from exc
    out = (ctypes.c_longlong * len(_INFO_FIELDS))()
    fn.argtypes = [ctypes.POINTER(ctypes.c_longlong)]
    fn.restype = None
    fn(out)
    return dict(zip(_INFO_FIELDS, (int(v) for v in out), strict=False))


def _declare(lib: ctypes.CDLL) -> None:
    """Declare the ctypes signature of rled_sim_run."""

    def real_array(ndim: int) -> type:
        return np.ctypeslib.ndpointer(dtype=np.float64, ndim=ndim, flags=("C_CONTIGUOUS", "WRITEABLE"))

    int_array = np.ctypeslib.ndpointer(dtype=np.int64, ndim=1, flags=("C_CONTIGUOUS", "WRITEABLE"))
    const_real = np.ctypeslib.ndpointer(dtype=np.float64, ndim=1, flags="C_CONTIGUOUS")
    ll, dbl = ctypes.c_longlong, ctypes.c_double
    lib.rled_sim_run.restype = ctypes.c_int
    lib.rled_sim_run.argtypes = [
        ctypes.c_int,
        ll,
        ll,
        ll,
        ll,  # mode, k0, n, log_every, sample_every
        dbl,
        dbl,
        ctypes.c_int,  # t0, dt, log_initial
        real_array(1),
        real_array(1),
        real_array(1),
        const_real,  # x, u, par, bound
        const_real,
        const_real,  # coef, decay
        const_real,
        real_array(1),  # tol, adapt
        real_array(1),
        real_array(2),
        real_array(2),  # log_t, log_x, log_y
        ll,
        int_array,  # log_capacity, n_logged
        real_array(1),
        int_array,
        real_array(1),
        int_array,  # x_fail, info, w, iw
    ]
