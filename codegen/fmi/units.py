"""The two kinds of unit: a sampled controller and a closed loop, as :class:`FmuSources`.

* :func:`controller_sources`: a law's C API with run-time gains (:func:`codegen.capi.emit_capi`
  with :class:`codegen.capi.RuntimeParameters`) behind the FMI interface. Inputs q, dq, I and the
  reference (qd and its first three derivatives), outputs u, Id, Itilde; the parameters every
  step reads are tunable, those only the initial state reads are fixed; the sample period is the
  one communication step.
* :func:`closed_loop_sources`: a :class:`codegen.sim_problem.ClosedLoopProblem` with run-time
  parameters (an input of every call, x = [q, dq, I, xc]), integrated inside every step by the
  compiled simulator's own driver (:mod:`codegen.simulator`), so a unit's run is the
  simulator's run. Parameters: p, p0, the initial plant state and, for a robot with a payload,
  its mass (:class:`LoadParameter`: the initial-state function turns it into the true inertial
  parameters); outputs q, dq, I, u, the tracking error e = q - qd, Id and Itilde.

Which numbers a parameter name stands for (its description and unit) is the caller's: a
``describe(name, index)`` gives (variable name, description, unit) for entry ``index`` (1-based,
0 for a scalar) of the run-time parameter ``name``.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from ...controllers.modes import Mode
from ..capi import RuntimeParameters, emit_capi, render
from ..emitter import emit, postprocess
from ..simulator import ABI_VERSION, ADAPT_LEN, ADAPT_START, TOL_LEN
from .description import UnitInfo, Variable
from .package import FmuSources, c_table, content_token, kind_table, start_table

Describe = Callable[[str, int], tuple[str, str, "str | None"]]

MEASUREMENTS: tuple[tuple[str, str, str], ...] = (
    ("q", "rad", "joint position {i}, measured"),
    ("dq", "rad/s", "joint velocity {i}, measured"),
    ("I", "A", "motor current {i}, measured"),
    ("qd", "rad", "desired joint position {i}"),
    ("dqd", "rad/s", "desired joint velocity {i}"),
    ("ddqd", "rad/s2", "desired joint acceleration {i}"),
    ("dddqd", "rad/s3", "desired joint jerk {i}"),
)
CONTROLLER_OUTPUTS: tuple[tuple[str, str, str], ...] = (
    ("u", "V", "motor voltage {i} commanded by the law, held until the next sample"),
    ("Id", "A", "fictitious (desired) current {i} of the last sample"),
    ("Itilde", "A", "current error I - Id {i} of the last sample"),
)
CLOSED_LOOP_OUTPUTS: tuple[tuple[str, str, str], ...] = (
    ("q", "rad", "joint position {i}"),
    ("dq", "rad/s", "joint velocity {i}"),
    ("I", "A", "motor current {i}"),
    ("u", "V", "motor voltage {i} of the law"),
    ("e", "rad", "tracking error q - qd of joint {i}"),
    ("Id", "A", "fictitious (desired) current {i}"),
    ("Itilde", "A", "current error I - Id {i}"),
)
INITIAL_STATE: tuple[tuple[str, str, str], ...] = (
    ("q0", "rad", "initial joint position {i}"),
    ("dq0", "rad/s", "initial joint velocity {i}"),
    ("I0", "A", "initial motor current {i}"),
)


def _time() -> Variable:
    return Variable("time", "independent", "continuous", "simulation time", "s")


def _vectors(
    table: tuple[tuple[str, str, str], ...],
    n: int,
    causality: str,
    variability: str,
    starts: dict[str, list[float]] | None = None,
) -> list[Variable]:
    out = []
    for name, unit, text in table:
        for i in range(n):
            start = None if causality == "output" else (starts or {}).get(name, [0.0] * n)[i]
            out.append(Variable(f"{name}[{i + 1}]", causality, variability, text.format(i=i + 1), unit, start))
    return out


def _parameters(
    entries: tuple[tuple[str, int], ...], values: dict[str, tuple[float, ...]], variability: str, describe: Describe
) -> list[Variable]:
    out = []
    for name, size in entries:
        for i in range(size):
            label, text, unit = describe(name, i + 1 if size > 1 else 0)
            out.append(Variable(label, "parameter", variability, text, unit, float(values[name][i])))
    return out


def _first(variables: list[Variable], name: str) -> int:
    for vr, v in enumerate(variables):
        if v.name == name:
            return vr
    raise KeyError(name)


@dataclass(frozen=True)
class UnitNames:
    """How a unit is named in its description."""

    model_name: str
    model_identifier: str
    description: str
    generation_tool: str
    stop_time: float


def controller_sources(
    law: Any,
    parameters: RuntimeParameters,
    period: float,
    names: UnitNames,
    *,
    real: str = "double",
    describe: Describe,
    reference: ca.Function | None = None,
) -> FmuSources:
    """The controller unit of ``law`` (a law with run-time parameters, as ``emit_capi`` takes it).

    ``reference``: a built-in reference generator ``t -> (qd, dqd, ddqd, dddqd)`` evaluated in the
    unit at every communication point (then qd[i] is an output); None: the reference is an input.
    """
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ValueError(f"the controller unit needs a sample period > 0 [s], got {period!r}")
    n = int(law.n)
    measured = MEASUREMENTS[:3] if reference is not None else MEASUREMENTS
    variables = [_time(), *_vectors(measured, n, "input", "continuous")]
    variables += _parameters(parameters.step, dict(parameters.defaults), "tunable", describe)
    variables += _parameters(parameters.initial, dict(parameters.defaults), "fixed", describe)
    outputs = CONTROLLER_OUTPUTS + (
        (("qd", "rad", "desired joint position {i} (built-in reference)"),) if reference is not None else ()
    )
    variables += _vectors(outputs, n, "output", "discrete")
    prefix = names.model_identifier + "_law"
    extra: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="rled_fmu_capi_") as tmp:
        unit = emit_capi(law, tmp, real=real, prefix=prefix, parameters=parameters, dt=period)
        for path in (unit.header, unit.source, unit.unit.header, unit.unit.source):
            extra[path.name] = Path(path).read_text()
        if reference is not None:
            ref = emit(
                {"reference": _reference_function(reference, n)},
                tmp,
                prefix=f"{prefix}_ref",
                real=real,
                nonnull_io=True,
            )
            for path in (ref.header, ref.source):
                extra[path.name] = Path(path).read_text()
    ref_values = _reference_code(prefix, variables, ref if reference is not None else None)
    read, pack = [], []
    for vector, entries in (("p", parameters.step), ("p0", parameters.initial)):
        offset = 0
        for name, size in entries:
            for i in range(size):
                label = describe(name, i + 1 if size > 1 else 0)[0]
                field = name if size == 1 else f"{name}[{i}]"
                read.append(f"  c->params.{field} = (casadi_real)v[{_first(variables, label)}];")
                if vector == "p":
                    pack.append(f"  s->p[{offset + i}] = c->params.{field};")
            offset += size
    values = {
        "MODEL": names.model_name,
        "PREFIX": prefix,
        "UPREFIX": prefix.upper(),
        "PERIOD": repr(float(period)),
        "START": start_table(tuple(variables)),
        "KIND": kind_table(tuple(variables)),
        "READ_PARAMS": "\n".join(read) or "  (void)c;\n  (void)v;",
        "PACK_STEP": "\n".join(pack) or "  (void)c;\n  (void)s;",
        **{f"VR_{name.upper()}": str(_first(variables, f"{name}[1]")) for name, _, _ in measured},
        **{f"VR_{name.upper()}": str(_first(variables, f"{name}[1]")) for name, _, _ in CONTROLLER_OUTPUTS},
        **ref_values,
    }
    core = render("fmu_controller_core.c.in", values)
    token = content_token("controller", core, *extra.values(), repr(variables))
    info = UnitInfo(
        model_name=names.model_name,
        model_identifier=names.model_identifier,
        description=names.description,
        generation_tool=names.generation_tool,
        step_size=float(period),
        fixed_step=True,
        stop_time=names.stop_time,
        token=token,
        feedthrough=True,
    )
    return FmuSources(info=info, variables=tuple(variables), core=core, extra=extra, real=real)


def _reference_function(reference: ca.Function, n: int) -> ca.Function:
    """``reference`` as dense columns (t) -> (qd, dqd, ddqd, dddqd), checked."""
    names = ("qd", "dqd", "ddqd", "dddqd")
    if (
        reference.n_in() != 1
        or reference.numel_in(0) != 1
        or reference.n_out() != 4
        or any(reference.numel_out(k) != n for k in range(4))
    ):
        raise ValueError(f"the reference must be t -> (qd, dqd, ddqd, dddqd) with {n} values each, got {reference}")
    t = ca.SX.sym("t")
    outs = reference(t)
    return ca.Function("reference", [t], [ca.densify(ca.vec(o)) for o in outs], ["t"], list(names))


def _reference_code(prefix: str, variables: list[Variable], ref: Any) -> dict[str, str]:
    """The template fields of the reference: read from the inputs, or the built-in generator."""
    if ref is None:
        fields = ", ".join(f"{name}: v[{_first(variables, f'{name}[1]')}..]" for name, _, _ in MEASUREMENTS[3:])
        lines = [
            "  int i;",
            "  (void)t;",
            "  (void)msg;",
            "  (void)len;",
            f"  for (i = 0; i < {prefix.upper()}_N; ++i) {{",
        ]
        lines += [
            f"    r->{name}[i] = (casadi_real)v[{_first(variables, f'{name}[1]')} + i];"
            for name, _, _ in MEASUREMENTS[3:]
        ]
        lines.append("  }")
        return {
            "REF_INCLUDE": "",
            "REF_SOURCE": f"the inputs ({fields})",
            "REF_BODY": "\n".join(lines + ["  return 0;"]),
            "REF_OUTPUT": "",
        }
    f = ref.function("reference")
    body = [
        "  casadi_real time = (casadi_real)t;",
        f"  const casadi_real* arg[{max(1, f.sz_arg)}];",
        f"  casadi_real* res[{max(4, f.sz_res)}];",
        f"  casadi_int iw[{max(1, f.sz_iw)}];",
        f"  casadi_real w[{max(1, f.sz_w)}];",
        "  (void)v;",
        "  arg[0] = &time;",
        "  res[0] = r->qd;",
        "  res[1] = r->dqd;",
        "  res[2] = r->ddqd;",
        "  res[3] = r->dddqd;",
        f"  if ({f.name}(arg, res, iw, w, 0)) {{",
        '    snprintf(msg, len, "the built-in reference failed at t=%.17g s", t);',
        "    return 1;",
        "  }",
        "  return 0;",
    ]
    vr = _first(variables, "qd[1]")
    return {
        "REF_INCLUDE": f'\n#include "{ref.header.name}"',
        "REF_SOURCE": f"the built-in generator {f.name}",
        "REF_BODY": "\n".join(body),
        "REF_OUTPUT": f"\n    v[{vr} + i] = (double)r.qd[i];",
    }


@dataclass(frozen=True)
class LoadParameter:
    """The closed-loop unit's payload mass: a fixed parameter ``name`` [kg] with ``description``,
    starting at ``default``, refused at initialisation outside [0, ``limit``). The unit passes it to
    the initial-state function as its last argument (which adds the payload to the body parameters)."""

    name: str
    description: str
    default: float
    limit: float


@dataclass(frozen=True)
class ClosedLoopSpec:
    """What the closed-loop unit needs besides the problem: the layouts and defaults of p and p0,
    the initial-state function x0(q0, dq0, I0, p, p0[, load mass]), the simulator's C sources and
    work sizes, the run's fixed numbers (step, mode, sample period in steps, scheme, the driver's run
    options ``tol`` as :func:`codegen.simulator.run_options` gives them) and the payload mass
    parameter (``load``, None for a robot without one)."""

    n: int
    layout: tuple[tuple[str, int], ...]
    initial: tuple[tuple[str, int], ...]
    defaults: dict[str, tuple[float, ...]]
    initial_state: dict[str, list[float]]
    x0: ca.Function
    sources: dict[str, str]
    sz_w: int
    sz_iw: int
    nx: int
    ny: int
    nu: int
    output_offsets: dict[str, int]
    dt: float
    mode: str
    sample_every: int
    exponential: bool
    tol: tuple[float, ...]
    bound: float
    step_size: float
    positive: tuple[str, ...] = ("L", "R", "Ke", "KN", "J", "L0", "R0", "Ke0")
    load: LoadParameter | None = None
    fixed_zeros: tuple[int, ...] = ()  # entries of pi the compiled plant keeps at zero: must stay 0


def closed_loop_sources(spec: ClosedLoopSpec, names: UnitNames, *, describe: Describe) -> FmuSources:
    """The closed-loop unit: the simulator's sources, the initial state and the core."""
    n = spec.n
    if len(spec.tol) != TOL_LEN:
        raise ValueError(f"the run options tol have {len(spec.tol)} values; the driver takes {TOL_LEN} (run_options)")
    variables = [_time()]
    variables += _parameters(spec.layout, spec.defaults, "fixed", describe)
    variables += _parameters(spec.initial, spec.defaults, "fixed", describe)
    variables += _vectors(INITIAL_STATE, n, "parameter", "fixed", spec.initial_state)
    vr_load = len(variables)
    load = spec.load
    if load is not None:
        variables.append(Variable(load.name, "parameter", "fixed", load.description, "kg", float(load.default)))
    expected = 6 if load is not None else 5
    if spec.x0.n_in() != expected or spec.x0.n_out() != 2:
        raise ValueError(
            f"the initial-state function {spec.x0.name()} takes {spec.x0.n_in()} inputs and gives "
            f"{spec.x0.n_out()} outputs; the unit passes {expected} (q0, dq0, I0, p, p0 and the load "
            "mass when the spec has a load) and takes 2 (x(0) and the run's p)"
        )
    vr_out = len(variables)
    variables += _vectors(CLOSED_LOOP_OUTPUTS, n, "output", "continuous")
    sizes = dict(spec.layout)
    offsets, at = {}, 0
    for name, size in spec.layout:
        offsets[name] = at
        at += size
    np_, np0 = sum(sizes.values()), sum(size for _, size in spec.initial)
    positive, masses, zeros, vr = [], [], [], 1
    for name, size in spec.layout:
        if name in spec.positive:
            positive += list(range(vr, vr + size))
        if name == "pi":
            masses += list(range(vr, vr + size, 10))
            zeros = [vr + i for i in spec.fixed_zeros]
        vr += size
    x0 = spec.x0
    cg = ca.CodeGenerator("rled_fmu_x0", {"casadi_real": "double", "casadi_int": "long long int"})
    cg.add(x0)
    x0_source = "\n".join(
        [
            "/* The closed-loop unit's initial state, generated by codegen.fmi; do not edit. */",
            "#define casadi_real double",
            "#define casadi_int long long int",
            postprocess(cg.dump(), "double"),
        ]
    )
    values = {
        "MODEL": names.model_name,
        "X0_FN": x0.name(),
        "N": str(n),
        "NX": str(spec.nx),
        "NY": str(spec.ny),
        "NU": str(spec.nu),
        "NP": str(np_),
        "NP0": str(np0),
        "NPAR": str(max(1, int(x0.numel_out(1)))),
        "SZ_W": str(max(1, spec.sz_w)),
        "SZ_IW": str(max(1, spec.sz_iw)),
        "DT": repr(float(spec.dt)),
        "MODE": "1" if spec.mode == Mode.SAMPLED else "0",
        "SAMPLE_EVERY": str(spec.sample_every),
        "DECAY": "1" if spec.exponential else "0",
        "ABI": str(ABI_VERSION),
        "TOL_LEN": str(TOL_LEN),
        "ADAPT_LEN": str(ADAPT_LEN),
        "TOL": ", ".join(repr(float(v)) for v in spec.tol),
        "ADAPT_START": ", ".join(repr(float(v)) for v in ADAPT_START),
        "BOUND": repr(float(spec.bound)),
        "VR_P": "1",
        "VR_OUT": str(vr_out),
        "P_L": str(offsets["L"]),
        "P_R": str(offsets["R"]),
        "Y_U": str(spec.output_offsets["u"]),
        "Y_ID": str(spec.output_offsets["Id"]),
        "Y_ITILDE": str(spec.output_offsets["Itilde"]),
        "Y_QD": str(spec.output_offsets["qd"]),
        "X0_W": str(max(1, x0.sz_w())),
        "X0_IW": str(max(1, x0.sz_iw())),
        "X0_ARG": str(max(expected, x0.sz_arg())),
        "LOAD": "1" if load is not None else "0",
        "VR_LOAD": str(vr_load),
        "LOAD_LIMIT": repr(float(load.limit)) if load is not None else "0.0",
        "X0_RES": str(max(2, x0.sz_res())),
        "START": start_table(tuple(variables)),
        "KIND": kind_table(tuple(variables)),
        "POSITIVE": c_table([str(v) for v in positive] or ["-1"], 16).strip(),
        "MASSES": c_table([str(v) for v in masses] or ["-1"], 16).strip(),
        "ZEROS": c_table([str(v) for v in zeros] or ["-1"], 16).strip(),
    }
    core = render("fmu_closed_loop_core.c.in", values)
    extra = {**spec.sources, "rled_fmu_x0.c": x0_source}
    token = content_token("closed-loop", core, *extra.values(), repr(variables))
    info = UnitInfo(
        model_name=names.model_name,
        model_identifier=names.model_identifier,
        description=names.description,
        generation_tool=names.generation_tool,
        step_size=float(spec.step_size),
        fixed_step=False,
        stop_time=names.stop_time,
        token=token,
        internal_step=float(spec.dt),
    )
    return FmuSources(info=info, variables=tuple(variables), core=core, extra=extra, real="double")


__all__ = ["ClosedLoopSpec", "Describe", "LoadParameter", "UnitNames", "closed_loop_sources", "controller_sources"]
