"""The input of the compiled simulator: a closed loop described by CasADi functions.

:class:`ClosedLoopProblem` bundles the functions of one closed loop in either (or both) of two
forms, validates their signatures once, and derives the sizes. :func:`reference_step`
evaluates one step of the simulator's scheme with the same functions through CasADi in Python,
so tests can show that the C loop computes exactly that scheme. The scheme itself is described
in :mod:`codegen.simulator`.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

import casadi as ca
import numpy as np

from ..controllers.modes import Mode
from .schemes import ADAPTIVE_METHODS, check_decay, coefficients, exponential_rk4_step

_Expr = TypeVar("_Expr", ca.SX, ca.MX)

log = logging.getLogger(__name__)


MODES: tuple[str, ...] = tuple(Mode)
"""The mode names, in :class:`Mode`'s order."""


def _signature(f: ca.Function) -> str:
    """``name:(in[n],...)->(out[n],...)`` of a CasADi function, for error messages."""
    ins = ",".join(f"{f.name_in(i)}[{f.numel_in(i)}]" for i in range(f.n_in()))
    outs = ",".join(f"{f.name_out(i)}[{f.numel_out(i)}]" for i in range(f.n_out()))
    return f"{f.name()}:({ins})->({outs})"


class _Signature:
    """Shape checks on one function of the problem; every error names the function and a fix.

    ``parameters`` > 0: the function takes the run-time parameters p[parameters] as one more
    input, last; ``forms`` and the input indices count the inputs before it."""

    def __init__(
        self, role: str, f: ca.Function, forms: Sequence[tuple[int, int]], form: str, parameters: int = 0
    ) -> None:
        self.role, self.f = role, f
        self.n_in = f.n_in() - (1 if parameters else 0)
        if (self.n_in, f.n_out()) not in forms:
            suffix = f", with the run-time parameters p[{parameters}] as one more input, last" if parameters else ""
            raise ValueError(f"{self._label()} must have the form {form}{suffix}")
        if parameters and f.numel_in(self.n_in) != parameters:
            raise ValueError(
                f"{self._label()}: its last input {f.name_in(self.n_in)!r} has {f.numel_in(self.n_in)} "
                f"values; the problem's run-time parameters p have {parameters}"
            )
        self.size_in(0, 1, "t is a scalar time")

    def _label(self) -> str:
        return f"{self.role} function {_signature(self.f)}"

    def _size(self, kind: str, index: int, want: int | None, fix: str) -> int:
        f = self.f
        if index >= (self.n_in if kind == "input" else f.n_out()):
            return 0  # an omitted trailing argument is empty
        sp = f.sparsity_in(index) if kind == "input" else f.sparsity_out(index)
        name = f.name_in(index) if kind == "input" else f.name_out(index)
        if sp.numel() > 0 and sp.size1() != 1 and sp.size2() != 1:
            raise ValueError(
                f"{self._label()}: {kind} {name!r} has shape {sp.shape}; every input and output "
                "must be a vector (n x 1); reshape it with casadi.vec"
            )
        if kind == "input" and not sp.is_dense():
            raise ValueError(
                f"{self._label()}: input {name!r} is sparse ({sp.nnz()} of {sp.numel()} "
                f"entries); declare it as a dense symbol, e.g. SX.sym({name!r}, {sp.numel()})"
            )
        size = int(sp.numel())
        if want is not None and size != want:
            raise ValueError(f"{self._label()}: {kind} {index} ({name!r}) has size {size}, expected {want}; {fix}")
        return size

    def size_in(self, index: int, want: int | None = None, fix: str = "") -> int:
        """Size of input ``index`` (0 if omitted), checked against ``want`` if given."""
        return self._size("input", index, want, fix)

    def size_out(self, index: int, want: int | None = None, fix: str = "") -> int:
        """Size of output ``index`` (0 if omitted), checked against ``want`` if given."""
        return self._size("output", index, want, fix)


@dataclass(frozen=True)
class DriverRows:
    """Entries of the run-time parameters p that the compiled driver writes or reads:

    * ``noise``: ``noise_count`` entries from ``noise`` on that receive standard normal numbers,
      SplitMix64 of (seed, draw index, entry) through Box-Muller, with the seed read from entry
      ``seed``: in the continuous mode draw ``k // every`` at step k, ``every`` read from entry
      ``every`` (0: no draws, the entries keep their values); in the sampled mode draw ``k //
      sample_every`` at every sample instant;
    * ``delay`` (sampled mode): while that entry is non-zero, the command the controller computes
      at a sample is applied from the next sample on (0 before the first).

    -1 (the default) leaves a feature out of the library.
    """

    noise: int = -1
    noise_count: int = 0
    seed: int = -1
    every: int = -1
    delay: int = -1

    def check(self, parameters: int) -> None:
        """ValueError unless every entry lies in the run-time parameters p[parameters]."""
        limit = parameters
        rows = {"delay": self.delay}
        if self.noise_count:
            rows.update(
                noise=self.noise, seed=self.seed, every=self.every, last_noise=self.noise + self.noise_count - 1
            )
        bad = {k: v for k, v in rows.items() if v != -1 and not 0 <= v < limit}
        if bad or (self.noise_count and min(rows.values()) < 0):
            raise ValueError(
                f"DriverRows {bad or rows} must be entries of the run-time parameters p[{limit}] (0..{limit - 1}); "
                "give ClosedLoopProblem(parameters=...)"
            )


@dataclass(frozen=True)
class ClosedLoopProblem:
    """A closed loop for :func:`codegen.simulator.compile_simulator`, as CasADi functions.

    Continuous mode (closed-loop right-hand side with quantities held over a step):

    * ``rhs(t[1], x[nx], s[ns]) -> dx[nx]``; ``s`` may be omitted (``rhs(t, x)``) when ns = 0;
    * ``hold(t[1], x[nx]) -> s[ns]`` or ``hold(t[1], x[nx], dt[1]) -> s[ns]`` (a hold that
      looks one step ahead, see :mod:`codegen.sliding`), evaluated once at the start of every step; required
      when ns > 0, absent otherwise.

    Sampled mode (digital controller with zero-order hold), state ``x = [xp, xc]``:

    * ``plant(t[1], xp[nxp], u[nu]) -> dxp[nxp]``;
    * ``controller(t[1], xp[nxp], xc[nxc]) -> (u[nu], dxc[nxc])``; a static controller
      (nxc = 0) may be written ``controller(t, xp) -> u``.

    Either mode:

    * ``outputs(t[1], x[nx]) -> y[ny]``, diagnostics logged with the state (optional);
    * ``decay[nx]``: the diagonal rates ``lambda >= 0`` of a linear part ``dx = -lambda*x + N``
      that the scheme integrates exactly (:mod:`codegen.schemes`; R/L on motor currents).
      Omitted (zeros), the scheme is classical RK4. The sampled mode uses its first nxp entries;
    * ``linear(t[1], x[nx], dt[1]) -> lambda[nx]`` (continuous mode, optional): rates taken at the start
      of every step and frozen over it, in place of ``decay`` (an exponential Rosenbrock-like
      choice for a state-dependent stiff part, e.g. a boundary layer's slope);
    * ``rows``: :class:`DriverRows`, sensor noise and a sampled command's delay written by the driver;
    * ``stiff(t[1], x[nx]) -> J[m*nx]`` (continuous mode, optional): the Jacobian rows
      ``stiff_row .. stiff_row + m - 1`` of ``rhs``, one row after the other, which the adaptive
      scheme (``CompiledSimulator.run(rtol=...)``) takes exactly into its W matrix (the motors'
      currents; :func:`stiff_rows`). Without it the adaptive scheme's W is ``1 + h*gamma*diag(lambda)``;
    * ``split``, ``split_steps`` (continuous mode, fixed step, optional): where the hold's entry
      ``s[split]`` exceeds 0.5 the driver takes that step as ``split_steps`` substeps of
      dt/split_steps, each with its own hold (and rates); -1 (the default) never splits
      (:func:`codegen.sliding.filippov_hold` asks for it where a switching component enters its
      surface inside the step);
    * ``method``: the adaptive scheme's method, ``"ros34pw2"`` (the Rosenbrock-W method, any ``stiff``
      block) or ``"rodas5p"`` (the classical Rosenbrock method Rodas5P, whose order needs the exact
      Jacobian: ``stiff(t[1], x[nx]) -> (J[nx*nx], f_t[nx])``, every row and df/dt,
      :func:`rosenbrock_jacobian`).

    Inputs and outputs are matched by position; their names are free. All must be dense
    vectors without free variables. When both modes are given they must agree on nx.

    ``parameters`` > 0: every function takes the run's parameters p[parameters] as one more
    input, last (``controllers.parametric``); ``CompiledSimulator.run(parameters=...)`` gives
    their values, which the driver passes to every call.
    """

    rhs: ca.Function | None = None
    hold: ca.Function | None = None
    plant: ca.Function | None = None
    controller: ca.Function | None = None
    outputs: ca.Function | None = None
    decay: np.ndarray | None = field(default=None, compare=False)
    linear: ca.Function | None = None
    rows: DriverRows = field(default_factory=DriverRows)
    stiff: ca.Function | None = None
    stiff_row: int = 0
    method: str = "ros34pw2"
    parameters: int = 0
    split: int = -1
    split_steps: int = 1
    _sizes: dict[str, int] = field(init=False, repr=False, compare=False)
    _forms: dict[bool, tuple[dict[str, ca.Function], ca.Function | None]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if (
            isinstance(self.parameters, bool)
            or not isinstance(self.parameters, (int, np.integer))
            or self.parameters < 0
        ):
            raise ValueError(f"parameters={self.parameters!r} must be the size of p, a whole number >= 0")
        for role in ("rhs", "hold", "plant", "controller", "outputs", "linear", "stiff"):
            f = getattr(self, role)
            if f is not None and not isinstance(f, ca.Function):
                raise TypeError(f"{role} must be a casadi.Function or None, got {type(f).__name__}")
            if f is not None and f.has_free():
                raise ValueError(
                    f"{role} function {_signature(f)} has free variables {f.get_free()}; "
                    "make them inputs or substitute their values before building the problem"
                )
        sizes: dict[str, int] = {"nx": -1, "ns": 0, "nxp": 0, "nxc": 0, "nu": 0, "ny": 0}
        if self.rhs is not None:
            self._check_continuous(self.rhs, self.hold, sizes, self.parameters)
        elif self.hold is not None:
            raise ValueError("hold is given without rhs; hold belongs to the continuous mode")
        if (self.plant is None) != (self.controller is None):
            given, missing = ("plant", "controller")
            if self.plant is None:
                given, missing = missing, given
            raise ValueError(f"{given} is given without {missing}; the sampled mode needs both")
        if self.plant is not None and self.controller is not None:
            self._check_sampled(self.plant, self.controller, sizes, self.parameters)
        if sizes["nx"] < 0:
            raise ValueError(
                "the problem has no mode: give rhs (continuous mode) or plant and controller (sampled mode)"
            )
        if sizes["nx"] == 0:
            raise ValueError("the state x is empty (nx = 0); there is nothing to simulate")
        if self.outputs is not None:
            out = _Signature(
                "outputs",
                self.outputs,
                [(2, 1), (3, 1)],
                "outputs(t, x) -> y, or outputs(t, x, s) -> y with the held s",
                self.parameters,
            )
            out.size_in(1, sizes["nx"], "outputs takes the whole state x")
            if out.n_in == 3:
                out.size_in(2, max(sizes["ns"], 0), "the third input of outputs is the held s of rhs")
            sizes["ny"] = out.size_out(0)
        if self.linear is not None:
            if self.rhs is None:
                raise ValueError("linear is given without rhs; it belongs to the continuous mode")
            lin = _Signature("linear", self.linear, [(3, 1)], "linear(t, x, dt) -> lambda", self.parameters)
            lin.size_in(1, sizes["nx"], "linear takes the whole state x")
            lin.size_in(2, 1, "the third input of linear is the step dt")
            lin.size_out(0, sizes["nx"], "linear returns one rate per state")
        sizes["stiff"] = self._check_stiff(sizes["nx"], self.stiff) if self.stiff is not None else 0
        if self.method != "ros34pw2" and self.stiff is None:
            raise ValueError(
                f"method={self.method!r} needs the exact Jacobian: give stiff=rosenbrock_jacobian(rhs) "
                "or method='ros34pw2'"
            )
        if not isinstance(self.rows, DriverRows):
            raise TypeError(f"rows must be a DriverRows, got {type(self.rows).__name__}")
        self.rows.check(self.parameters)
        if self.split != -1 and not (
            isinstance(self.split, int)
            and 0 <= self.split < sizes["ns"]
            and isinstance(self.split_steps, int)
            and self.split_steps >= 2
        ):
            raise ValueError(
                f"split={self.split!r} must be -1 or an entry of the held s (0..{sizes['ns'] - 1}) "
                f"with split_steps >= 2 substeps, got split_steps={self.split_steps!r}"
            )
        object.__setattr__(self, "_sizes", sizes)
        object.__setattr__(self, "_forms", {})
        object.__setattr__(self, "decay", check_decay(self.decay, sizes["nx"]))

    def _check_stiff(self, nx: int, stiff: ca.Function) -> int:
        """The number of stiff rows of ``stiff`` (the field), after checking it and the block's place."""
        if self.rhs is None:
            raise ValueError("stiff is given without rhs; it belongs to the continuous mode")
        if self.method not in ADAPTIVE_METHODS:
            raise ValueError(f"method={self.method!r} must be one of {tuple(ADAPTIVE_METHODS)}")
        if self.method == "rodas5p":
            sig = _Signature(
                "stiff",
                stiff,
                [(2, 2)],
                "stiff(t, x) -> (J, f_t), every row of d rhs/d x and d rhs/d t",
                self.parameters,
            )
            sig.size_in(1, nx, "stiff takes the whole state x")
            sig.size_out(0, nx * nx, "method 'rodas5p' takes the whole Jacobian (rosenbrock_jacobian)")
            sig.size_out(1, nx, "the second output is d rhs/d t (rosenbrock_jacobian)")
            if self.stiff_row != 0:
                raise ValueError(f"stiff_row={self.stiff_row!r}: method 'rodas5p' takes every row; give stiff_row=0")
            return nx
        sig = _Signature("stiff", stiff, [(2, 1)], "stiff(t, x) -> J (the stiff rows of d rhs/d x)", self.parameters)
        sig.size_in(1, nx, "stiff takes the whole state x")
        size = sig.size_out(0)
        rows, extra = divmod(size, nx)
        row = self.stiff_row
        if (
            extra
            or rows == 0
            or isinstance(row, bool)
            or not isinstance(row, (int, np.integer))
            or not 0 <= row <= nx - rows
        ):
            raise ValueError(
                f"{sig._label()}: returns {size} values, stiff_row={row!r}; it must return "
                f"m*nx values (m whole rows of nx = {nx}) for the rows stiff_row..stiff_row+m-1 "
                "inside the state"
            )
        return rows

    @property
    def stiff_count(self) -> int:
        """Rows of the stiff block that ``stiff`` returns (0 without it)."""
        return self._sizes["stiff"]

    @staticmethod
    def _check_continuous(f: ca.Function, h: ca.Function | None, sizes: dict[str, int], parameters: int) -> None:
        rhs = _Signature("rhs", f, [(3, 1), (2, 1)], "rhs(t, x, s) -> dx, or rhs(t, x) -> dx", parameters)
        nx, ns = rhs.size_in(1), rhs.size_in(2)
        rhs.size_out(0, nx, "dx must have the size of x")
        if h is None and ns > 0:
            raise ValueError(
                f"rhs function {_signature(f)} takes held quantities s[{ns}] but no hold function "
                "was given; pass hold(t, x) -> s"
            )
        if h is not None:
            hold = _Signature("hold", h, [(2, 1), (3, 1)], "hold(t, x) -> s, or hold(t, x, dt) -> s", parameters)
            hold.size_in(1, nx, "hold takes the state x of rhs")
            if hold.n_in == 3:
                hold.size_in(2, 1, "the third input of hold is the step dt")
            hold.size_out(0, ns, "hold must return the s that rhs takes")
        sizes["nx"], sizes["ns"] = nx, ns

    @staticmethod
    def _check_sampled(p: ca.Function, c: ca.Function, sizes: dict[str, int], parameters: int) -> None:
        plant = _Signature("plant", p, [(3, 1)], "plant(t, xp, u) -> dxp", parameters)
        nxp, nu = plant.size_in(1), plant.size_in(2)
        plant.size_out(0, nxp, "dxp must have the size of xp")
        if nxp == 0:
            raise ValueError(f"plant function {_signature(p)} has an empty state xp")
        controller = _Signature(
            "controller",
            c,
            [(3, 2), (2, 1), (2, 2)],
            "controller(t, xp, xc) -> (u, dxc), or controller(t, xp) -> u if static",
            parameters,
        )
        controller.size_in(1, nxp, "the controller measures the plant state xp")
        nxc = controller.size_in(2)
        controller.size_out(0, nu, "u must have the size of the plant input")
        controller.size_out(1, nxc, "dxc must have the size of xc")
        nx = nxp + nxc
        if sizes["nx"] >= 0 and sizes["nx"] != nx:
            raise ValueError(
                f"the continuous mode has nx = {sizes['nx']} but the sampled mode has "
                f"nxp + nxc = {nxp} + {nxc} = {nx}; both modes must use the same state x = [xp, xc]"
            )
        sizes["nx"], sizes["nxp"], sizes["nxc"], sizes["nu"] = nx, nxp, nxc, nu

    @property
    def nx(self) -> int:
        """Size of the state x."""
        return self._sizes["nx"]

    @property
    def ns(self) -> int:
        """Size of the held quantities s of the continuous mode (0 when there is no hold)."""
        return self._sizes["ns"]

    @property
    def nxp(self) -> int:
        """Size of the plant state xp of the sampled mode (0 without sampled mode)."""
        return self._sizes["nxp"]

    @property
    def nxc(self) -> int:
        """Size of the controller state xc of the sampled mode."""
        return self._sizes["nxc"]

    @property
    def nu(self) -> int:
        """Size of the held control u of the sampled mode."""
        return self._sizes["nu"]

    @property
    def ny(self) -> int:
        """Size of the logged outputs y (0 without outputs)."""
        return self._sizes["ny"]

    @property
    def modes(self) -> tuple[str, ...]:
        """The modes this problem supports, a subset of :data:`MODES`."""
        found = []
        if self.rhs is not None:
            found.append(Mode.CONTINUOUS)
        if self.plant is not None:
            found.append(Mode.SAMPLED)
        return tuple(found)

    def c_functions(self, *, expand: bool = True) -> dict[str, ca.Function]:
        """The functions in the uniform form the C driver calls, renamed ``rled_sim_f_<role>``.

        rhs always takes (t, x, s) (s possibly empty), the controller always returns (u, dxc)
        and takes (t, xp, xc); every function takes three inputs (the last possibly empty) and,
        with run-time parameters, the driver's parameter vector [p, w] as a fourth, the same in
        every call: p and w = :meth:`hoisted` (p), the parts of the graphs that depend on p alone,
        computed once per run instead of at every call (what folding the numbers in would save).
        Outputs are densified so the C side writes every entry. With ``expand``, MX functions are
        expanded to SX where CasADi can (faster generated code: scalar operations instead of MX's
        generic vector kernels).
        """
        return self._driver_form(expand)[0]

    def hoisted(self, *, expand: bool = True) -> ca.Function | None:
        """``hoisted(p) -> w``: the purely parametric parts of the driver's functions (CasADi's
        ``extract_parametric`` over all of them at once, the sensor-noise entries the driver
        writes excluded), which a run appends to p; None without run-time parameters or when a
        function stays MX."""
        return self._driver_form(expand)[1]

    def driver_parameters(self, *, expand: bool = True) -> int:
        """Size of the driver's parameter vector [p, w] (p alone without hoisted parts)."""
        hoisted = self.hoisted(expand=expand)
        return self.parameters + (0 if hoisted is None else int(hoisted.numel_out(0)))

    def _driver_form(self, expand: bool) -> tuple[dict[str, ca.Function], ca.Function | None]:
        """(:meth:`c_functions`, :meth:`hoisted`), built once per ``expand``."""
        if expand not in self._forms:
            self._forms[expand] = self._build_driver_form(expand)
        return self._forms[expand]

    def _build_driver_form(self, expand: bool) -> tuple[dict[str, ca.Function], ca.Function | None]:
        nx, ns, nxp, nxc, nu = self.nx, self.ns, self.nxp, self.nxc, self.nu
        t = ("t", 1)
        layout = {  # role: (function, inputs, outputs) of the uniform form
            "rhs": (self.rhs, [t, ("x", nx), ("s", ns)], [("dx", nx)]),
            "hold": (self.hold, [t, ("x", nx), ("dt", 1)], [("s", ns)]),
            "plant": (self.plant, [t, ("xp", nxp), ("u", nu)], [("dxp", nxp)]),
            "controller": (self.controller, [t, ("xp", nxp), ("xc", nxc)], [("u", nu), ("dxc", nxc)]),
            "outputs": (self.outputs, [t, ("x", nx), ("s", ns)], [("y", self.ny)]),
            "linear": (self.linear, [t, ("x", nx), ("dt", 1)], [("lam", nx)]),
            "stiff": (
                self.stiff,
                [t, ("x", nx), ("unused", 0)],
                [("J", self.stiff_count * nx)] + [("f_t", nx)] * (self.method != "ros34pw2"),
            ),
        }
        out: dict[str, ca.Function] = {}
        for role, (f, ins, outs) in layout.items():
            if f is not None:
                out[role] = _uniform(role, _expanded(role, f) if expand else f, ins, outs, self.parameters)
        if not self.parameters or not all(f.is_a("SXFunction") for f in out.values()):
            return out, None
        return _hoist(out, self.parameters, self.rows)

    def arity(self, f: ca.Function) -> int:
        """The inputs of one of the problem's functions before the run-time parameters p."""
        return f.n_in() - (1 if self.parameters else 0)


def stiff_rows(rhs: ca.Function, rows: range, name: str = "stiff_rows", with_time: bool = False) -> ca.Function:
    """``stiff(t, x) -> J``: the rows ``rows`` (contiguous) of the Jacobian of ``rhs(t, x)``, one
    row after the other, for :class:`ClosedLoopProblem`'s ``stiff`` (with ``with_time``, and their
    time derivative as a second output). ``rhs(t, x, p)``, with run-time parameters: ``stiff(t, x, p)``."""
    if rhs.n_in() not in (2, 3) or rows.step != 1 or len(rows) == 0:
        raise ValueError(
            f"stiff_rows takes rhs(t, x) -> dx (or rhs(t, x, p) with run-time parameters) and a "
            f"contiguous, non-empty range of rows; got {_signature(rhs)} and {rows}"
        )
    if rhs.is_a("SXFunction"):
        return _stiff_rows_graph(ca.SX, rhs, rows, name, with_time)
    return _stiff_rows_graph(ca.MX, rhs, rows, name, with_time)


def rosenbrock_jacobian(rhs: ca.Function, name: str = "rosenbrock_jacobian") -> ca.Function:
    """``stiff(t, x) -> (J, f_t)``: the whole Jacobian of ``rhs(t, x)`` (row after row) and its time
    derivative, what :class:`ClosedLoopProblem`'s ``method="rodas5p"`` takes (``rhs(t, x, p)``:
    ``stiff(t, x, p)``)."""
    return stiff_rows(rhs, range(rhs.numel_in(1)), name=name, with_time=True)


def _stiff_rows_graph(kind: type[_Expr], rhs: ca.Function, rows: range, name: str, with_time: bool) -> ca.Function:
    """:func:`stiff_rows` with symbols of ``kind``: ``ca.SX`` for an SX function, else ``ca.MX``."""
    t, x = kind.sym("t"), kind.sym("x", rhs.numel_in(1))
    p: list[Any] = [kind.sym("p", rhs.numel_in(2))] if rhs.n_in() == 3 else []
    inputs: list[Any] = [t, x, *p]  # the run-time parameters p pass through
    names = ["t", "x", *(["p"] * len(p))]
    dx = rhs(*inputs)[rows.start : rows.stop]
    jac = ca.vec(ca.densify(ca.jacobian(dx, x)).T)
    if with_time:
        return ca.Function(name, inputs, [jac, ca.densify(ca.jacobian(dx, t))], names, ["J", "f_t"])
    return ca.Function(name, inputs, [jac], names, ["J"])


def _expanded(role: str, f: ca.Function) -> ca.Function:
    """``f`` expanded to an SX function, or ``f`` itself if it is SX or cannot be expanded."""
    if f.is_a("SXFunction"):
        return f
    try:
        return f.expand()
    except RuntimeError as exc:  # e.g. calls to external or non-expandable functions
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        log.debug("%s function %s kept as MX (cannot expand: %s)", role, f.name(), reason)
        return f


def _uniform(
    role: str,
    f: ca.Function,
    ins: Sequence[tuple[str, int]],
    outs: Sequence[tuple[str, int]],
    parameters: int = 0,
) -> ca.Function:
    """``f`` as ``rled_sim_f_<role>`` with column-vector inputs ``ins``, then the run-time
    parameters p[parameters] (``f``'s last input when ``parameters`` > 0), and dense outputs ``outs``.

    Extra trailing inputs of ``ins`` that ``f`` lacks are ignored, missing trailing outputs are
    zeros. SX functions stay SX (the expression graph is replayed); MX functions are called.
    """
    if f.is_a("SXFunction"):
        return _uniform_graph(ca.SX, role, f, ins, outs, parameters)
    return _uniform_graph(ca.MX, role, f, ins, outs, parameters)


def _uniform_graph(
    kind: type[_Expr],
    role: str,
    f: ca.Function,
    ins: Sequence[tuple[str, int]],
    outs: Sequence[tuple[str, int]],
    parameters: int = 0,
) -> ca.Function:
    """:func:`_uniform` with symbols of ``kind``: ``ca.SX`` for an SX function, else ``ca.MX``."""
    ins = [*ins, *([("p", parameters)] if parameters else [])]  # the driver's fourth argument, else unused
    args = [kind.sym(name, n, 1) for name, n in ins]
    base = f.n_in() - (1 if parameters else 0)
    call_args = [ca.reshape(args[i], f.size_in(i)) for i in range(base)] + [args[-1]] * (parameters > 0)
    results = f.call(call_args)
    res = [ca.densify(ca.vec(r)) for r in results]
    res += [kind.zeros(n, 1) for _, n in outs[len(res) :]]
    # Common subexpressions eliminated: the laws' graphs repeat pieces (e.g. a hold's copy of
    # the right-hand side and its directional derivatives), 8-28 % fewer instructions for panda.
    options = {"cse": True} if f.is_a("SXFunction") else {}
    return ca.Function(f"rled_sim_f_{role}", args, res, [name for name, _ in ins], [name for name, _ in outs], options)


def _hoist(
    functions: dict[str, ca.Function], parameters: int, rows: DriverRows
) -> tuple[dict[str, ca.Function], ca.Function]:
    """``functions`` (uniform SX forms, p their fourth input) taking [p, w] instead, and
    ``hoisted(p) -> w``: every maximal subexpression of their graphs that depends on p alone
    (``casadi.extract_parametric`` over all the functions at once, so a part they share is
    computed once), except the entries the driver writes during a run (the sensor noise)."""
    p = ca.SX.sym("p", parameters)
    written = set(range(rows.noise, rows.noise + rows.noise_count)) if rows.noise_count else set()
    constant = ca.vertcat(*(p[i] for i in range(parameters) if i not in written))
    inputs, results, counts = {}, [], {}
    for role, f in functions.items():
        args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(3)]
        inputs[role] = args
        outs = f.call([*args, p])
        counts[role] = len(outs)
        results += outs
    extracted, symbols, parts = ca.extract_parametric(results, constant)
    reciprocals: list[ca.SX] = []
    denominators: list[ca.SX] = []
    size = sum(f.n_instructions() for f in functions.values())
    if size <= RECIPROCALS_UP_TO:
        extracted, reciprocals, denominators = _reciprocals(extracted, ca.vertcat(constant, *symbols))
    if denominators:  # 1/d of p alone: a part of w too
        known = ca.vertcat(*symbols) if symbols else ca.SX(0, 1)
        values = ca.vertcat(*parts) if parts else ca.SX(0, 1)
        symbols = [*symbols, *reciprocals]
        parts = [*parts, *(1 / d for d in ca.substitute(denominators, [known], [values]))]
    w = ca.vertcat(*symbols) if symbols else ca.SX(0, 1)
    hoisted = ca.Function(
        "rled_sim_hoisted", [p], [ca.vertcat(*parts) if parts else ca.SX(0, 1)], ["p"], ["w"], {"cse": True}
    )
    out, at = {}, 0
    for role, f in functions.items():
        mine = extracted[at : at + counts[role]]
        at += counts[role]
        names = [f.name_in(i) for i in range(3)] + ["p"]
        out[role] = ca.Function(
            f.name(),
            [*inputs[role], ca.vertcat(p, w)],
            mine,
            names,
            [f.name_out(i) for i in range(f.n_out())],
            {"cse": True},
        )
    return out, hoisted


RECIPROCALS_UP_TO = 20_000
"""Largest loop (CasADi instructions over the driver's functions) whose divisions by values of p alone
:func:`_hoist` turns into products (:func:`_reciprocals`). The rewrite replays the graph in Python,
about 13 us an instruction at every build, cached or not (the library's key is its source): 0.06 s
for the two-link arm's 2,400 (sgn laws) to 4,000 (boundary layer with Rodas5P's Jacobian), where it
and :func:`codegen.simulator.parameter_reads` take the run-time step from 1.06-1.08 to 0.99-1.01
times the folded one's, and 0.4 s for ur5's 29,000, whose step it changes within the machine's
noise (``benchmarks/parametric_step.py``)."""


def _reciprocals(expressions: list[ca.SX], fixed: ca.SX) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX]]:
    """``expressions`` with every division by a value of ``fixed`` alone (the symbols a run sets
    once: p's unwritten entries and the hoisted w) by a product with a new symbol r standing for its
    reciprocal; returns (the expressions, the symbols r, their denominators). x / L becomes x * r,
    r = 1/L computed once per run (:func:`_hoist`): a multiplication in every call instead of a
    division, which folding the numbers in does not give either (CasADi keeps x / c, and a C compiler
    may not turn it into a product without fast-math). The product may differ from the quotient in
    the last bit."""
    leaves = ca.symvar(ca.vertcat(*expressions)) if expressions else []
    is_fixed = [bool(ca.depends_on(fixed, v)) for v in leaves]
    free = [v for v, f in zip(leaves, is_fixed, strict=True) if not f]
    sticky = [v for v, f in zip(leaves, is_fixed, strict=True) if f]
    # one work slot per value (no reuse of slots), so that a slot names one denominator
    f = ca.Function(
        "rled_sim_reciprocals", [ca.vertcat(*free), ca.vertcat(*sticky)], expressions, {"live_variables": False}
    )
    args = [ca.vertcat(*free), ca.vertcat(*sticky)]
    work: dict[int, ca.SX] = {}
    steady: dict[int, bool] = {}  # the work value depends on ``fixed`` and constants alone
    symbols: list[ca.SX] = []
    denominators: list[ca.SX] = []
    reciprocal: dict[int, ca.SX] = {}
    outs: list[ca.SX] = [ca.SX.zeros(f.sparsity_out(i)) for i in range(f.n_out())]
    for k in range(f.n_instructions()):
        op, ins, res = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            work[res[0]], steady[res[0]] = args[ins[0]].nz[ins[1]], ins[0] == 1
        elif op == ca.OP_OUTPUT:
            outs[res[0]].nz[res[1]] = work[ins[0]]
        elif op == ca.OP_CONST:
            work[res[0]], steady[res[0]] = ca.SX(f.instruction_constant(k)), True
        elif op == ca.OP_DIV and steady[ins[1]] and not steady[ins[0]]:
            key = ins[1]
            if key not in reciprocal:
                reciprocal[key] = ca.SX.sym(f"rled_r{len(symbols)}")
                symbols.append(reciprocal[key])
                denominators.append(work[key])
            work[res[0]], steady[res[0]] = work[ins[0]] * reciprocal[key], False
        elif len(ins) == 1:
            work[res[0]], steady[res[0]] = ca.SX.unary(op, work[ins[0]]), steady[ins[0]]
        elif len(ins) == 2:
            work[res[0]] = ca.SX.binary(op, work[ins[0]], work[ins[1]])
            steady[res[0]] = steady[ins[0]] and steady[ins[1]]
        else:  # an instruction this replay does not know (a call): keep the divisions
            log.debug("instruction %d (op %d) not replayed; divisions kept", k, op)
            return expressions, [], []
    return outs, symbols, denominators


def _evaluate(f: ca.Function, *args: np.ndarray | float) -> list[np.ndarray]:
    """Evaluate ``f`` numerically; every result as a flat float array."""
    dm_args = [ca.DM(np.reshape(np.asarray(a, dtype=float), f.size_in(i), order="F")) for i, a in enumerate(args)]
    return [np.asarray(ca.densify(r).full(), dtype=float).ravel(order="F") for r in f.call(dm_args)]


def _step(
    f: ca.Function, t: float, x: np.ndarray, held: np.ndarray, dt: float, decay: np.ndarray, *extra: np.ndarray
) -> np.ndarray:
    """One step of the simulator's scheme (:mod:`codegen.schemes`) of dx = f(t, x, held, *extra),
    ``held`` held (``extra``: the run-time parameters p, when the function takes them)."""
    coef = coefficients(decay, dt)
    return exponential_rk4_step(
        lambda tt, xx, hh: _evaluate(f, tt, xx, hh, *extra)[0], t, x, held, dt, list(coef), decay
    )


def reference_step(
    problem: ClosedLoopProblem,
    t: float,
    x: Sequence[float] | np.ndarray,
    dt: float,
    *,
    mode: str = Mode.CONTINUOUS,
    sample_every: int = 1,
    parameters: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """The simulator's scheme evaluated in Python through CasADi, for testing the C loop.

    ``mode="continuous"``: one step of size ``dt`` from ``(t, x)``: ``s = hold(t, x)``, then the
    scheme's step with ``s`` held (RK4 when the problem has no decay). ``mode="sampled"``: one sample period ``Ts = sample_every*dt`` from a sample
    instant ``t``: ``(u, dxc) = controller(t, xp, xc)``, ``xc + Ts*dxc``, and ``sample_every``
    steps of the plant with ``u`` held. ``parameters``: the run-time parameters p of a problem
    that takes them. Slow (CasADi's virtual machine per stage); for tests.
    """
    if mode not in problem.modes:
        raise ValueError(f"mode={mode!r} is not available; this problem supports {problem.modes}")
    xv = np.asarray(x, dtype=float).ravel()
    if xv.shape != (problem.nx,):
        raise ValueError(f"x has {xv.size} entries, expected nx = {problem.nx}")
    pv = np.zeros(0) if parameters is None else np.asarray(parameters, dtype=float).ravel()
    if pv.size != problem.parameters:
        raise ValueError(f"parameters has {pv.size} entries, the problem takes {problem.parameters}")
    extra = [pv] if problem.parameters else []
    if mode == Mode.CONTINUOUS and problem.rhs is not None:
        if problem.hold is None:
            s = np.zeros(0)
        else:
            s = _evaluate(problem.hold, t, xv, *([dt] if problem.arity(problem.hold) == 3 else []), *extra)[0]
        rhs = (
            problem.rhs
            if problem.arity(problem.rhs) == 3
            else _uniform(
                "rhs", problem.rhs, [("t", 1), ("x", problem.nx), ("s", 0)], [("dx", problem.nx)], problem.parameters
            )
        )
        decay = cast(np.ndarray, problem.decay)  # an array after __post_init__ (check_decay)
        if problem.split >= 0 and s[problem.split] > 0.5:  # the driver's split step: substeps, each held anew
            h = dt / problem.split_steps
            split = dataclasses.replace(problem, split=-1, split_steps=1)
            for j in range(problem.split_steps):
                xv = reference_step(split, t + j * h, xv, h, parameters=pv)
            return xv
        if problem.linear is not None:
            decay = _evaluate(problem.linear, t, xv, dt, *extra)[0]
        return _step(rhs, t, xv, s, dt, decay, *extra)
    plant, controller = problem.plant, problem.controller
    if plant is None or controller is None:  # unreachable: mode is in problem.modes
        raise ValueError(f"mode={mode!r} needs plant and controller")
    if not isinstance(sample_every, (int, np.integer)) or sample_every < 1:
        raise ValueError(f"sample_every={sample_every!r} must be a positive integer")
    xp, xc = xv[: problem.nxp], xv[problem.nxp :]
    c_args: list[np.ndarray | float] = [t, xp, xc] if problem.arity(controller) == 3 else [t, xp]
    c_out = _evaluate(controller, *c_args, *extra)
    u = c_out[0]
    dxc = c_out[1] if len(c_out) > 1 else np.zeros(0)
    xc_next = xc + (float(sample_every) * dt) * dxc
    for j in range(int(sample_every)):
        xp = _step(plant, t + j * dt, xp, u, dt, cast(np.ndarray, problem.decay)[: problem.nxp], *extra)
    return np.concatenate([xp, xc_next])
