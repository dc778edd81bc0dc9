"""A firmware-facing C API around a control law, plus an example loop and its Makefile.

:func:`emit_capi` takes a control law (duck-typed: ``name``, ``robot_name``, ``n``, ``nxc``,
``step``, ``initial_state_fn``, ``state_layout``) and writes into one directory

* ``<prefix>_casadi.c/.h``: the CasADi unit (:func:`codegen.emitter.emit`) with the functions
  ``<prefix>_law`` (inputs q, dq, I, qd, dqd, ddqd, dddqd, xc, dt; outputs u, xc_next, Id, dId,
  Itilde, check, all dense: xc_next = xc + dt*dxc is the explicit Euler step and check the sum of
  the measurements, references, u and xc_next, finite only if each is) and
  ``<prefix>_initial_state`` (q0, qd0 -> xc0);
* ``<prefix>.c/.h``: the C API: a fixed-size state struct, ``<prefix>_init``, ``<prefix>_step``
  (evaluate, write u, accept xc_next by flipping a double buffer when check is finite) and
  diagnostics accessors; no malloc, no loop over the state;
* ``example_main.c`` and ``Makefile``: a fixed-rate loop against a clearly labelled stub plant
  (decoupled per-joint DC motor + inertia); ``make`` builds it, ``make run`` runs it.

One law per directory (the example and Makefile have fixed names). A law whose gains are run-time
inputs (``parameters``, :class:`RuntimeParameters`) gets a ``<prefix>_params`` struct of named
fields, ``<prefix>_params_default`` writing the default values, and an init taking the struct,
which it packs into the state; the constant-folded law's files do not change.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import casadi as ca

from ..robot_models.numbers import real_vector, whole_number
from .emitter import EmittedUnit, check_identifier, check_real, emit, write_if_changed

_Expr = TypeVar("_Expr", ca.SX, ca.MX)

log = logging.getLogger(__name__)

TEMPLATE_DIR = Path(__file__).parent / "templates"

CONTROL_PERIOD = 1e-3
"""Default control period [s] of the example fixed-rate loop, the firmware and ``rled pil``."""

# The roles the C API's source refers to by name (``<PREFIX>_IN_<NAME>``); their positions are
# read from the law's step function, so the law owns its layout and capi only checks the roles.
API_ROLES_IN: frozenset[str] = frozenset({"q", "dq", "I", "qd", "dqd", "ddqd", "dddqd", "xc"})
API_ROLES_OUT: frozenset[str] = frozenset({"u", "dxc", "Id", "dId", "Itilde"})
STATE_INPUT, STATE_RATE = "xc", "dxc"  # the controller state and its rate (sized nxc, not n)
INIT_INPUTS: tuple[str, ...] = ("q0", "qd0")
INIT_OUTPUTS: tuple[str, ...] = ("xc0",)

_PLACEHOLDER = re.compile(r"@([A-Z][A-Z0-9_]*)@")
_PLANT_FIELDS: tuple[str, ...] = ("J", "b", "Kt", "Ke", "R", "L", "q0")
PARAMS_INPUT, INITIAL_PARAMS_INPUT = "p", "p0"  # the run-time parameters (every step / init only)
_RESERVED_PARAMETER_FIELDS = frozenset({"p", "p0"})


@dataclass(frozen=True)
class StubPlant:
    """Parameters of the example's stub plant: per joint, a DC motor driving an inertia.

    Each field is one value for all joints or a tuple with one value per joint.
    """

    J: float | tuple[float, ...] = 0.05
    b: float | tuple[float, ...] = 0.01
    Kt: float | tuple[float, ...] = 0.5
    Ke: float | tuple[float, ...] = 0.5
    R: float | tuple[float, ...] = 1.0
    L: float | tuple[float, ...] = 0.005
    q0: float | tuple[float, ...] = 0.05
    substeps: int = 10
    """Explicit-Euler sub-steps of the plant per control period (resolve L/R with them)."""

    @classmethod
    def from_motors(cls, motors: Any, inertia: Any, **overrides: Any) -> StubPlant:
        """Stub plant with the motor constants of ``motors`` (any object with per-joint arrays
        ``L``, ``R``, ``Ke`` and ``KN``, the torque constant) and the per-joint ``inertia``
        (e.g. the diagonal of D(q0)); ``overrides`` replace any other field."""
        values: dict[str, Any] = {}
        for field, attr in (("L", "L"), ("R", "R"), ("Ke", "Ke"), ("Kt", "KN")):
            if not hasattr(motors, attr):
                raise TypeError(f"motors has no attribute {attr!r} (needs L, R, Ke, KN)")
            values[field] = tuple(float(v) for v in getattr(motors, attr))
        values["J"] = tuple(float(v) for v in inertia)
        values["b"] = 0.0
        values.update(overrides)
        return cls(**values)

    def __post_init__(self) -> None:
        for field in _PLANT_FIELDS:
            value = getattr(self, field)
            many = hasattr(value, "__len__")
            array = real_vector(  # the rule of robot_models.numbers: booleans and strings refused
                f"StubPlant.{field}", value, positive=field in ("J", "Kt", "R", "L"), nonnegative=field == "b"
            )
            object.__setattr__(self, field, tuple(map(float, array)) if many else float(array[0]))
        whole_number("StubPlant.substeps", self.substeps, minimum=1, integral_floats=False)

    def per_joint(self, field: str, n: int) -> tuple[float, ...]:
        """The values of ``field`` for ``n`` joints."""
        value = getattr(self, field)
        values = value if isinstance(value, tuple) else (value,) * n
        if len(values) != n:
            raise ValueError(f"StubPlant.{field} has {len(values)} values; the law has {n} joints")
        return values


@dataclass(frozen=True)
class RuntimeParameters:
    """The run-time inputs of a law whose gains are not folded in (``rled codegen --runtime-gains``).

    ``step`` lays out p, read by every step (name, size), ``initial`` lays out p0, read only by
    ``<prefix>_init``; ``defaults`` holds every entry's values (the numbers the constant-folded
    law of the same gains folds in), written by ``<prefix>_params_default``. In C the entries are
    the fields of ``<prefix>_params``, scalars for size 1 and arrays otherwise.
    """

    step: tuple[tuple[str, int], ...]
    initial: tuple[tuple[str, int], ...]
    defaults: Mapping[str, tuple[float, ...]]

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for name, size in (*self.step, *self.initial):
            check_identifier(name, "run-time parameter name")
            if name in seen or name in _RESERVED_PARAMETER_FIELDS:
                raise ValueError(f"run-time parameter {name!r} is named twice or clashes with the C API")
            seen.add(name)
            if isinstance(size, bool) or not isinstance(size, int) or size < 1:
                raise ValueError(f"run-time parameter {name!r} has size {size!r}; it must be an int >= 1")
            values = tuple(float(v) for v in self.defaults.get(name, ()))
            if len(values) != size or not all(math.isfinite(v) for v in values):
                raise ValueError(
                    f"run-time parameter {name!r} needs {size} finite default values, "
                    f"got {list(self.defaults.get(name, ()))}"
                )
        object.__setattr__(self, "defaults", {name: tuple(float(v) for v in self.defaults[name]) for name in seen})

    @property
    def size(self) -> tuple[int, int]:
        """(len(p), len(p0))."""
        return sum(n for _, n in self.step), sum(n for _, n in self.initial)


@dataclass(frozen=True)
class CapiUnit:
    """The files of a law's C API, its CasADi unit and the sizes a caller needs."""

    prefix: str
    real: str
    n: int
    nxc: int
    state_layout: tuple[tuple[str, int, int], ...]
    unit: EmittedUnit
    header: Path
    source: Path
    example: Path
    makefile: Path

    @property
    def out_dir(self) -> Path:
        """Directory holding all files."""
        return self.source.parent

    @property
    def sources(self) -> tuple[Path, Path]:
        """C sources of the library: the API and the CasADi unit."""
        return (self.source, self.unit.source)


def emit_capi(
    law: Any,
    out_dir: Path | str,
    *,
    real: str = "double",
    prefix: str | None = None,
    plant: StubPlant = StubPlant(),
    dt: float = CONTROL_PERIOD,
    steps: int = 2000,
    parameters: RuntimeParameters | None = None,
) -> CapiUnit:
    """Write the C API, its CasADi unit, ``example_main.c`` and ``Makefile`` for ``law``.

    ``prefix`` defaults to ``"<law.robot_name>_<law.name>"``. ``plant``, ``dt`` (control period
    [s]) and ``steps`` only shape the example loop. Files are rewritten only when their bytes
    change, and are identical whenever regenerated from the same arguments. ``parameters``: the
    law takes its gains at run time (``law.step(..., xc, p)``, ``law.initial_state_fn(q0, qd0,
    p, p0)``, ``controllers.parametric.parametric_law``); the API then has a ``<prefix>_params``
    struct, ``<prefix>_params_default`` and ``<prefix>_init(state, q0, qd0, &params)``.
    """
    real = check_real(real)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0 < dt < float("inf"):
        raise ValueError(f"dt={dt!r} must be a finite control period > 0 [s]")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps={steps!r} must be an int >= 1")
    if not isinstance(plant, StubPlant):
        raise TypeError(f"plant must be a StubPlant, got {type(plant).__name__}")
    if parameters is not None and not isinstance(parameters, RuntimeParameters):
        raise TypeError(f"parameters must be a RuntimeParameters or None, got {type(parameters).__name__}")
    n, nxc, layout = _check_law(law)
    prefix = check_identifier(prefix or f"{law.robot_name}_{law.name}", "prefix")
    plant_values = {f: plant.per_joint(f, n) for f in _PLANT_FIELDS}
    step_inputs, step_outputs = _step_names(law.step, parameters is not None)
    n_p, n_p0 = parameters.size if parameters is not None else (0, 0)
    sizes = {**_io_sizes(law.step, n, nxc), PARAMS_INPUT: n_p}
    law_fn = _api_step(_canonical(law.step, "law", step_inputs, step_outputs, sizes, "law.step"))
    init_inputs = INIT_INPUTS + ((PARAMS_INPUT, INITIAL_PARAMS_INPUT) if parameters is not None else ())
    init_fn = _canonical(
        law.initial_state_fn,
        "initial_state",
        init_inputs,
        INIT_OUTPUTS,
        {"q0": n, "qd0": n, "xc0": nxc, PARAMS_INPUT: n_p, INITIAL_PARAMS_INPUT: n_p0},
        "law.initial_state_fn",
    )
    out = Path(out_dir)
    unit = emit([law_fn, init_fn], out, prefix=prefix, real=real, unit=f"{prefix}_casadi", nonnull_io=True)
    fns = unit.functions
    upper = prefix.upper()
    values = {
        "PREFIX": prefix,
        "UPREFIX": upper,
        "GUARD": f"{upper}_H_INCLUDED",
        "ROBOT": str(law.robot_name),
        "LAW": str(law.name),
        "REAL": real,
        "REAL_SIZE": "4" if real == "float" else "8",
        "N": str(n),
        "NXC": str(nxc),
        "NXC_ALLOC": str(max(1, nxc)),
        "CASADI_UNIT": unit.name,
        "LAW_FN": unit.function("law").name,
        "INIT_FN": unit.function("initial_state").name,
        "WORK_ARG": str(max(1, *(f.sz_arg for f in fns))),
        "WORK_RES": str(max(1, *(f.sz_res for f in fns))),
        "WORK_IW": str(max(1, *(f.sz_iw for f in fns))),
        "WORK_W": str(max(1, *(f.sz_w for f in fns))),
        "LAYOUT_DEFINES": _layout_defines(upper, layout),
        "IN_POSITIONS": _positions(upper, "IN", law_fn.name_in()),
        "OUT_POSITIONS": _positions(upper, "OUT", law_fn.name_out()),
        "FLOAT_WARNINGS": " -Wdouble-promotion -Wfloat-conversion" if real == "float" else "",
        "DT": repr(float(dt)),
        "STEPS": str(steps),
        "SUBSTEPS": str(plant.substeps),
        **_parameter_values(prefix, real, parameters),
    }
    for field, vals in plant_values.items():
        values[f"PLANT_{field.upper()}"] = ", ".join(repr(v) for v in vals)
    files = {
        "header": (out / f"{prefix}.h", "capi_header.h.in"),
        "source": (out / f"{prefix}.c", "capi_source.c.in"),
        "example": (out / "example_main.c", "capi_example_main.c.in"),
        "makefile": (out / "Makefile", "capi_Makefile.in"),
    }
    for path, template in files.values():
        write_if_changed(path, render(template, values))
    log.info("emitted C API %s (%s) in %s", prefix, real, out)
    return CapiUnit(
        prefix=prefix,
        real=real,
        n=n,
        nxc=nxc,
        state_layout=layout,
        unit=unit,
        **{key: path for key, (path, _) in files.items()},
    )


def fill_placeholders(text: str, values: dict[str, str], origin: str) -> str:
    """Fill the ``@NAME@`` placeholders of ``text`` (``origin`` names it in the KeyError of a missing one)."""

    def fill(m: re.Match[str]) -> str:
        if m.group(1) not in values:
            raise KeyError(f"{origin} uses @{m.group(1)}@, which capi does not provide")
        return values[m.group(1)]

    return _PLACEHOLDER.sub(fill, text)


def render(template: str, values: dict[str, str]) -> str:
    """Fill the ``@NAME@`` placeholders of a template from ``codegen/templates``."""
    return fill_placeholders((TEMPLATE_DIR / template).read_text(), values, f"template {template}")


def _step_names(step: ca.Function, with_parameters: bool = False) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The step's input names (in its order, the controller state last, or before the run-time
    parameters p ``with_parameters``) and the API's outputs.

    The names come from the function; only the roles the C source uses are required.
    """
    inputs, outputs = tuple(step.name_in()), tuple(step.name_out())
    roles = API_ROLES_IN | ({PARAMS_INPUT} if with_parameters else set())
    tail = (STATE_INPUT, PARAMS_INPUT) if with_parameters else (STATE_INPUT,)
    missing_in = sorted(roles - set(inputs))
    extra_in = sorted(set(inputs) - roles)
    if missing_in or extra_in or inputs[-len(tail) :] != tail:
        raise ValueError(
            f"law.step has inputs {list(inputs)}; the C API needs the inputs {sorted(roles)} "
            f"(missing {missing_in}, unknown {extra_in}), ending with {list(tail)}"
        )
    missing_out = sorted(API_ROLES_OUT - set(outputs))
    if missing_out:
        raise ValueError(f"law.step has outputs {list(outputs)}; missing {missing_out}")
    return inputs, tuple(o for o in outputs if o in API_ROLES_OUT)


def _io_sizes(step: ca.Function, n: int, nxc: int) -> dict[str, int]:
    sizes = {name: n for name in (*step.name_in(), *step.name_out())}
    sizes.update({STATE_INPUT: nxc, STATE_RATE: nxc})
    return sizes


def _positions(upper: str, kind: str, names: list[str], per_line: int = 5) -> str:
    """The enum body naming each argument position of a generated function, as the C source uses."""
    entries = [f"{upper}_{kind}_{name.upper()}" for name in names]
    lines = [", ".join(entries[i : i + per_line]) for i in range(0, len(entries), per_line)]
    return ",\n".join(f"  {line}" for line in lines)


def _check_law(law: Any) -> tuple[int, int, tuple[tuple[str, int, int], ...]]:
    """Validate the duck-typed law; return (n, nxc, state_layout)."""
    for attr in ("name", "robot_name", "n", "nxc", "step", "initial_state_fn", "state_layout"):
        if not hasattr(law, attr):
            raise TypeError(
                f"{type(law).__name__} is not a control law: it has no attribute {attr!r} "
                "(needs name, robot_name, n, nxc, step, initial_state_fn, state_layout)"
            )
    for attr, lowest in (("n", 1), ("nxc", 0)):
        value = getattr(law, attr)
        if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
            raise ValueError(f"law.{attr}={value!r} must be an int >= {lowest}")
    for attr in ("step", "initial_state_fn"):
        kind = type(getattr(law, attr)).__name__
        if not isinstance(getattr(law, attr), ca.Function):
            raise TypeError(f"law.{attr} is a {kind}, not a casadi.Function")
    layout: list[tuple[str, int, int]] = []
    owner: dict[int, str] = {}
    seen: set[str] = set()
    for entry in law.state_layout:
        try:
            name, start, stop = entry
        except (TypeError, ValueError):
            msg = f"law.state_layout entry {entry!r} is not (name, start, stop)"
            raise ValueError(msg) from None
        check_identifier(name, "law.state_layout name")
        if not (isinstance(start, int) and isinstance(stop, int) and 0 <= start < stop <= law.nxc):
            raise ValueError(f"law.state_layout entry {entry!r} is not a slice 0 <= start < stop <= nxc={law.nxc}")
        if name.upper() in seen:
            raise ValueError(f"law.state_layout names {name!r} twice (case-insensitively)")
        seen.add(name.upper())
        for k in range(start, stop):
            if k in owner:
                raise ValueError(f"law.state_layout slices {owner[k]!r} and {name!r} overlap at xc[{k}]")
            owner[k] = name
        layout.append((name, start, stop))
    return law.n, law.nxc, tuple(layout)


def _canonical(
    f: ca.Function,
    quantity: str,
    inputs: tuple[str, ...],
    outputs: tuple[str, ...],
    sizes: dict[str, int],
    where: str,
) -> ca.Function:
    """``f`` with exactly ``inputs``/``outputs`` (matched by name) as dense column vectors."""
    if tuple(f.name_in()) != inputs:
        raise ValueError(f"{where} has inputs {f.name_in()}; the C API needs exactly {list(inputs)}")
    missing = [o for o in outputs if o not in f.name_out()]
    if missing:
        raise ValueError(f"{where} has outputs {f.name_out()}; missing {missing}")
    for name in (*inputs, *outputs):
        sp = f.sparsity_in(name) if name in inputs else f.sparsity_out(name)
        if sp.numel() != sizes[name] or min(sp.size1(), sp.size2()) > 1:
            raise ValueError(
                f"{where} {name!r} is {sp.size1()}x{sp.size2()}; the C API needs a vector of {sizes[name]}"
            )
    if f.is_a("SXFunction"):
        return _canonical_graph(ca.SX, f, quantity, inputs, outputs, sizes)
    return _canonical_graph(ca.MX, f, quantity, inputs, outputs, sizes)


def _canonical_graph(
    sym: type[_Expr],
    f: ca.Function,
    quantity: str,
    inputs: tuple[str, ...],
    outputs: tuple[str, ...],
    sizes: dict[str, int],
) -> ca.Function:
    """:func:`_canonical`'s function with symbols of ``sym``: ``ca.SX`` for an SX ``f``, else ``ca.MX``."""
    args = {name: sym.sym(name, sizes[name]) for name in inputs}
    call_args = {
        name: ca.reshape(args[name], f.sparsity_in(name).size1(), f.sparsity_in(name).size2()) for name in inputs
    }
    res = f.call(call_args) if sym is ca.SX else f.call(call_args, f.is_a("MXFunction"), False)
    outs = [ca.densify(ca.vec(res[name])) for name in outputs]
    return ca.Function(quantity, [args[name] for name in inputs], outs, list(inputs), list(outputs))


def _api_step(step: ca.Function) -> ca.Function:
    """The law as the C API evaluates it: ``step`` plus dt, the Euler step and the finite check.

    ``check`` adds every measurement, reference, voltage and next-state entry: NaN or infinite
    as soon as one of them is (or, conservatively, when the sum overflows), so one ``isfinite``
    in C replaces a loop over all of them.
    """
    if step.is_a("SXFunction"):
        return _api_step_graph(ca.SX, step)
    return _api_step_graph(ca.MX, step)


def _api_step_graph(sym: type[_Expr], step: ca.Function) -> ca.Function:
    """:func:`_api_step` with symbols of ``sym``: ``ca.SX`` for an SX ``step``, else ``ca.MX``."""
    names = step.name_in()
    args = {name: sym.sym(name, step.sparsity_in(name).size1()) for name in names}
    dt = sym.sym("dt")
    res = step.call(args)
    xc_next = args[STATE_INPUT] + dt * res[STATE_RATE]
    measured = sum(ca.sum1(args[name]) for name in names if name != STATE_INPUT)
    check = measured + ca.sum1(res["u"]) + ca.sum1(xc_next)
    outputs = {name: (xc_next if name == STATE_RATE else res[name]) for name in step.name_out()}
    out_names = [("xc_next" if name == STATE_RATE else name) for name in step.name_out()] + ["check"]
    # list concatenation, not [*a, b]: mypy cannot type the starred form in a constrained-TypeVar body
    ex_in, ex_out = list(args.values()) + [dt], list(outputs.values()) + [check]
    return ca.Function(step.name(), ex_in, ex_out, names + ["dt"], out_names)


def _layout_defines(upper: str, layout: tuple[tuple[str, int, int], ...]) -> str:
    lines = []
    for name, start, stop in layout:
        lines.append(f"#define {upper}_XC_{name.upper()}_OFFSET {start}")
        lines.append(f"#define {upper}_XC_{name.upper()}_SIZE {stop - start}")
    return "\n".join(lines) if lines else "/* (no layout given) */"


def _c_number(value: float, real: str) -> str:
    """A C literal of ``value`` in the unit's real type (an ``f`` suffix for float)."""
    text = repr(float(value))
    return f"{text}f" if real == "float" else text


def _parameter_values(prefix: str, real: str, parameters: RuntimeParameters | None) -> dict[str, str]:
    """The template fields of the run-time parameters; all empty for a constant-folded law, so
    its files are byte-identical to those of a C API without them."""
    keys = (
        "PARAMS_DEFINES",
        "PARAMS_STRUCT",
        "PARAMS_STATE",
        "PARAMS_FUNCTIONS",
        "INIT_PARAMS",
        "INIT_USAGE",
        "INIT_NULL",
        "INIT_ARGS",
        "STEP_ARGS",
        "EXAMPLE_PARAMS_DECL",
        "EXAMPLE_PARAMS_INIT",
    )
    if parameters is None:
        return dict.fromkeys(keys, "")
    upper = prefix.upper()
    n_p, n_p0 = parameters.size
    fields, defaults, pack = [], [], []
    for vector, entries in (("p", parameters.step), ("p0", parameters.initial)):
        offset = 0
        for name, size in entries:
            values = parameters.defaults[name]
            where = f"{vector}[{offset}]" if size == 1 else f"{vector}[{offset}..{offset + size})"
            if size == 1:
                fields.append(f"  casadi_real {name}; /* {where} */")
                defaults.append(f"  params->{name} = {_c_number(values[0], real)};")
                pack.append(f"  {vector}[{offset}] = params->{name};")
            else:
                fields.append(f"  casadi_real {name}[{size}]; /* {where} */")
                numbers = ", ".join(_c_number(v, real) for v in values)
                defaults.append(
                    f"  {{\n    static const casadi_real value[{size}] = {{{numbers}}};\n"
                    f"    for (i = 0; i < {size}; ++i) params->{name}[i] = value[i];\n  }}"
                )
                pack.append(f"  for (i = 0; i < {size}; ++i) {vector}[{offset} + i] = params->{name}[i];")
            offset += size
    counter = ["  int i;"] if any(size > 1 for _, size in (*parameters.step, *parameters.initial)) else []
    return {
        "PARAMS_DEFINES": f"\n#define {upper}_NP {n_p}          /* run-time parameters every step reads (p) */"
        f"\n#define {upper}_NP0 {n_p0}         /* run-time parameters only {prefix}_init reads (p0) */",
        "PARAMS_STRUCT": "\n\n/* The law's gains and nominal motor data, read at run time (rled codegen --runtime-gains).\n"
        f" * {prefix}_params_default writes the values the constant-folded law folds in;\n"
        f" * {prefix}_init copies them into the controller state (call it again to change them). */\n"
        "typedef struct {\n" + "\n".join(fields) + f"\n}} {prefix}_params;\n\n"
        f"/* Fill params with the default gains and nominal motor data. */\n"
        f"void {prefix}_params_default({prefix}_params* params);",
        "PARAMS_STATE": f"\n  casadi_real p[{upper}_NP];    /* the run-time parameters, packed by {prefix}_init */"
        f"\n  casadi_real p0[{upper}_NP0];  /* those only the initial state reads */",
        "PARAMS_FUNCTIONS": "\n".join(
            [
                "",
                f"void {prefix}_params_default({prefix}_params* params) {{",
                *counter,
                "  if (!params) return;",
                *defaults,
                "}",
                "",
                f"static void {prefix}_pack(const {prefix}_params* params, casadi_real* p, casadi_real* p0) {{",
                *counter,
                *pack,
                "}",
                "",
            ]
        ),
        "INIT_PARAMS": f",\n                  const {prefix}_params* params",
        "INIT_USAGE": ", &params",
        "INIT_NULL": " || !params",
        "INIT_ARGS": f"\n  {prefix}_pack(params, s->p, s->p0);\n  s->arg[2] = s->p;\n  s->arg[3] = s->p0;",
        "STEP_ARGS": f"\n  s->arg[{upper}_IN_P] = s->p;",
        "EXAMPLE_PARAMS_DECL": f"\n  {prefix}_params params;",
        "EXAMPLE_PARAMS_INIT": f"  {prefix}_params_default(&params);\n",
    }
