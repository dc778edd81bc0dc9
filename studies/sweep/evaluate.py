"""The one adapter between a sweep and the simulator: a parameter set in, table rows out.

Every sample runs on a parametric compiled closed loop (``studies.simulate.parametric_simulator.ParametricSimulator``):
its C takes the true plant, the nominal knowledge and the gains at run time, so one library
serves every sample of a :class:`Variant` -- a law, the reference's scales (the reference is a
function of time compiled into the loop), whether the law has a boundary layer and whether the
drive and sensor imperfections are compiled in (their levels, like the plant's numbers, are
run-time values). The sweep's
main process builds every variant's library before any task is sent (:func:`prepare_libraries`),
and the tasks carry a :class:`LibraryBundle`, the libraries' bytes with their SHA-256, which a
worker installs into its own cache (:func:`install_libraries`, hash checked) when that cache
does not already hold them, so a worker on another machine or with another ``RLED_CACHE_DIR``
loads the library instead of compiling it. Each worker process builds a variant's simulator
once (the C source is generated again to find the library by its content hash; nothing is
compiled when it is installed) and keeps it for every later sample.

``scenario_of`` describes a sample as a constant-folded :class:`~studies.scenario.model.Scenario`
(every number baked into its C, ``studies.simulate.run``): the oracle the parametric rows are tested against.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ... import robot_models
from ...codegen import cache_trust
from ...codegen.compiler import RECORD_NAME, cache_root, file_sha256, verify_cached, write_atomic
from ...codegen.schemes import Scheme
from ...codegen.simulator import SimulationDiverged, SimulationError
from ...controllers import Reference
from ...controllers.imperfections import Imperfections
from ...controllers.reference import DEFAULT_HORIZON
from ...robot_models import ACTUATOR_FIELDS
from ..results.metrics import law_metrics, window_label, windows
from ..scenario.model import Scenario, default_gains, default_scenario
from ..simulate.parametric_simulator import ParametricSimulator
from ..simulate.run import LawRun
from .spec import GAIN_DIMENSIONS, IMPERFECTION_BASE, IMPERFECTION_DIMENSIONS, SweepSpec

log = logging.getLogger(__name__)

STATUS = ("ok", "diverged", "failed", "invalid")
"""A row's status: simulated, state diverged (time and reason kept), a function failed in C,
or parameters the model rejects (e.g. a negative resistance drawn from a normal)."""


@dataclass(frozen=True)
class SweepScenario(Scenario):
    """A scenario whose reference is stretched: q_d(t) = q_d(0) + a (q_d_base(f t) - q_d(0))."""

    amplitude_scale: float = 1.0
    frequency_scale: float = 1.0

    def build_reference(self, n: int) -> Reference:
        """The base reference with the sample's amplitude and frequency scales about its start (ValueError for scales it cannot use)."""
        base = super().build_reference(n)
        a, f = self.amplitude_scale, self.frequency_scale
        if a == 1.0 and f == 1.0:
            return base
        if not (math.isfinite(a) and math.isfinite(f) and f > 0):
            raise ValueError(f"reference scales must be finite with frequency_scale > 0, got {a!r}, {f!r}")
        start = base.function(0.0)[0]
        return Reference.from_expression(
            f"{base.name}_a{a:g}_f{f:g}".replace(".", "p").replace("-", "m").replace("+", ""),
            lambda t: start + a * (base.function(f * t)[0] - start),
        )


def metric_columns(metrics: Sequence[str], horizon: float, n: int) -> list[str]:
    """The metric columns a sweep keeps, in table order."""
    labels = [window_label(w) for w in windows(horizon)]
    columns: list[str] = []
    for family in metrics:
        if family in ("rms_error", "max_abs_error"):
            columns += [f"{family}_deg_{label}_joint{j + 1}" for label in labels for j in range(n)]
        elif family == "max_abs_current_error":
            columns.append("max_abs_current_error_after_0.05s")
        else:
            columns.append(family)
    return columns


def _flatten(m: Mapping[str, Any], metrics: Sequence[str]) -> dict[str, float]:
    """A law's metrics record (JSON values: numbers, lists, tables by window) as table columns."""
    row: dict[str, float] = {}
    for family in metrics:
        if family in ("rms_error", "max_abs_error"):
            for label, values in m[f"{family}_deg"].items():
                row.update({f"{family}_deg_{label}_joint{j + 1}": float(v) for j, v in enumerate(values)})
        elif family == "max_abs_current_error":
            value = m["max_abs_current_error_after_0.05s"]
            row["max_abs_current_error_after_0.05s"] = math.nan if value is None else float(value)
        elif family in ("saturated_fraction", "max_abs_applied_voltage") and family not in m:
            # an ideal drive (a library without imperfections) applies the command unchanged
            row[family] = 0.0 if family == "saturated_fraction" else float(m["max_abs_voltage"])
        else:
            row[family] = float(m[family])
    return row


def imperfections_of(base: Mapping[str, Any], params: Mapping[str, float], sample: int = 0) -> Imperfections:
    """The drive and sensor imperfections of a sample: ``[base]``'s, then the swept levels (0 is
    "off"); the noise seed is ``[base] noise_seed`` (default 0) plus the sample's index.
    ValueError for a level the model refuses (e.g. a negative limit, a fractional count)."""
    levels = {k: base[k] for k in IMPERFECTION_BASE if k in base}
    levels.update({k: v for k, v in params.items() if k in IMPERFECTION_DIMENSIONS})
    fields: dict[str, Any] = {}
    for key in ("voltage_limit", "current_limit", "encoder_counts"):
        if levels.get(key):
            fields[key] = levels[key]
    if "current_noise_std" in levels:
        fields["current_noise_std"] = float(levels["current_noise_std"])
    if "noise_dt" in levels:
        fields["noise_dt"] = float(levels["noise_dt"])
    if "delay" in levels:
        if levels["delay"] not in (0, 1, True, False):
            raise ValueError(f"delay={levels['delay']!r} must be 0 (none) or 1 (one sample)")
        fields["delay"] = bool(levels["delay"])
    fields["noise_seed"] = int(levels.get("noise_seed", 0)) + int(sample)
    return Imperfections(**fields)


def has_imperfections(base: Mapping[str, object], dimensions: Sequence[str]) -> bool:
    """Libraries with the drive's clamps and the sensors when the base sets or the sweep varies any."""
    return any(k in base for k in IMPERFECTION_BASE) or any(d in IMPERFECTION_DIMENSIONS for d in dimensions)


def _rel(params: Mapping[str, float], field: str, joint: int) -> float:
    return params.get(f"rel_{field}_joint{joint + 1}", 0.0) + params.get(f"rel_{field}", 0.0)


@functools.lru_cache(maxsize=16)
def _dynamics(robot: str, load_mass: float | None, factors: tuple[tuple[float, ...], ...]) -> robot_models.Dynamics:
    """Derived dynamics of one robot variant, kept per worker process (grids repeat variants)."""
    return robot_models.derive(robot_models.load_robot(robot, **_overrides(robot, load_mass, factors)))


def _overrides(robot: str, load_mass: float | None, factors: tuple[tuple[float, ...], ...]) -> dict[str, object]:
    overrides: dict[str, object] = {} if load_mass is None else {"load_mass": load_mass}
    if any(f != 1.0 for per_field in factors for f in per_field):
        true = robot_models.load_robot(robot, **overrides).actuators
        overrides["actuators"] = robot_models.Actuators(
            **{
                name: getattr(true, name) * np.array(per_field)
                for name, per_field in zip(ACTUATOR_FIELDS, factors, strict=False)
            }
        )
    return overrides


def scenario_of(
    base: Mapping[str, Any], laws: Sequence[str], params: Mapping[str, float], sample: int = 0
) -> tuple[SweepScenario, robot_models.Dynamics]:
    """The scenario and the true plant's dynamics of one sample (ValueError on rejected values)."""
    robot = str(base.get("robot", "two_link_benchmark"))
    nominal_robot = robot_models.load_robot(robot)
    n = nominal_robot.n
    load_mass = params.get("load_mass")
    # A robot without a load_mass override is refused by load_robot, naming its valid overrides.
    factors = tuple(tuple(1.0 + _rel(params, f, j) for j in range(n)) for f in ACTUATOR_FIELDS)
    dynamics = _dynamics(robot, load_mass, factors)
    gains = default_gains(nominal_robot)
    changes: dict[str, object] = {k: v for k, v in params.items() if k in GAIN_DIMENSIONS}
    if "epsilon" in base and "epsilon" not in changes:
        changes["epsilon"] = base["epsilon"]
    if "Gamma" in changes:
        changes["Gamma"] = np.full(n, changes["Gamma"])
    gains = gains.replace(**changes) if changes else gains
    fields = _scenario_fields(base)
    scenario = SweepScenario(
        **fields,
        laws=tuple(laws),
        gains=gains,
        imperfections=imperfections_of(base, params, sample),
        robot_overrides=_overrides(robot, load_mass, factors),
        amplitude_scale=params.get("amplitude_scale", 1.0),
        frequency_scale=params.get("frequency_scale", 1.0),
    )
    return scenario, dynamics


def _scenario_fields(base: Mapping[str, Any]) -> dict[str, Any]:
    """The Scenario fields ``[base]`` sets. The scheme is the fixed-step exponential one unless the base
    names another: every law of a sweep is integrated alike, sgn laws and boundary layers, and a
    sample's library is built per law (a scenario's own default would differ between its laws)."""
    fields = {k: v for k, v in base.items() if k not in ("q0_deg", "epsilon", *IMPERFECTION_BASE)}
    fields.setdefault("scheme", Scheme.EXPONENTIAL)
    if "q0_deg" in base:
        fields["q0"] = tuple(float(np.deg2rad(v)) for v in base["q0_deg"])
    if "robot" in base and ("q0_deg" not in base or "reference" not in base):
        # another robot than the paper's arm: its own study's initial state and reference
        # (``default_scenario``), not the two-link arm's q(0), unless the base sets them
        study = default_scenario(robot_models.load_robot(str(base["robot"])))
        fields.setdefault("q0", study.q0)
        fields.setdefault("reference", study.reference)
    return fields


def _failed(status: str, reason: str, columns: Sequence[str], at: float = math.nan) -> dict[str, object]:
    return {
        **{c: math.nan for c in columns},
        "diverged": status == "diverged",
        "status": status,
        "diverged_at_s": at,
        "reason": reason,
    }


@dataclass(frozen=True)
class Variant:
    """What decides one compiled library of a sweep: the base scenario (as sorted JSON), the law,
    the reference's scales, whether the law's robust term is a boundary layer and whether the
    loop has the drive's clamps and the sensors (``controllers.imperfections``; their levels are
    run-time values, so a sweep over them shares the library)."""

    base: str
    law: str
    amplitude_scale: float = 1.0
    frequency_scale: float = 1.0
    boundary_layer: bool = False
    imperfections: bool = False


def variant_of(
    base: Mapping[str, object], law: str, params: Mapping[str, float], boundary_layer: bool, imperfections: bool = False
) -> Variant:
    """The library a sample of ``law`` runs on."""
    return Variant(
        base=json.dumps(dict(base), sort_keys=True),
        law=law,
        amplitude_scale=float(params.get("amplitude_scale", 1.0)),
        frequency_scale=float(params.get("frequency_scale", 1.0)),
        boundary_layer=boundary_layer,
        imperfections=imperfections,
    )


def has_boundary_layer(base: Mapping[str, object], dimensions: Sequence[str]) -> bool:
    """A boundary-layer library when the base sets epsilon or epsilon is swept."""
    return "epsilon" in base or "epsilon" in dimensions


@functools.lru_cache(maxsize=8)
def _structure(robot: str) -> robot_models.Dynamics:
    """The derived dynamics of a catalogue robot: the structure every parametric library is built on."""
    return robot_models.derive(robot_models.load_robot(robot))


def _build_scenario(v: Variant, placeholder_epsilon: float | None) -> SweepScenario:
    """The scenario a variant's library is built for (its numbers are only the defaults of a run)."""
    base = json.loads(v.base)
    robot = robot_models.load_robot(str(base.get("robot", "two_link_benchmark")))
    gains = default_gains(robot)
    epsilon = base.get("epsilon", placeholder_epsilon if v.boundary_layer else None)
    gains = gains.replace(epsilon=epsilon) if epsilon is not None else gains
    fields = _scenario_fields(base)
    return SweepScenario(
        **fields,
        laws=(v.law,),
        gains=gains,
        imperfections=Imperfections(delay=bool(base.get("delay", False))),
        amplitude_scale=v.amplitude_scale,
        frequency_scale=v.frequency_scale,
    )


_SIMULATORS: dict[Variant, ParametricSimulator] = {}
"""The simulators this process has built, one per variant (a worker keeps them across batches)."""


def simulator(v: Variant, placeholder_epsilon: float | None = None) -> ParametricSimulator:
    """The variant's simulator, built (its library compiled, or loaded from the cache) once per process."""
    if v not in _SIMULATORS:
        scenario = _build_scenario(v, placeholder_epsilon if placeholder_epsilon is not None else 1.0)
        _SIMULATORS[v] = ParametricSimulator.build(
            scenario, v.law, _structure(scenario.robot), compiler=_SHIPPED_COMPILER, imperfections=v.imperfections
        )
    return _SIMULATORS[v]


@dataclass(frozen=True)
class ShippedLibrary:
    """One compiled library as bytes: its cache entry's directory name, the library's file name,
    its build record (JSON) and the SHA-256 of the library's bytes."""

    entry: str
    filename: str
    library: bytes
    record: bytes
    sha256: str


@dataclass(frozen=True)
class LibraryBundle:
    """Every library a sweep needs, built before the tasks are sent; plain data, pickled once per worker."""

    libraries: tuple[ShippedLibrary, ...] = ()

    @classmethod
    def of(cls, simulators: Sequence[ParametricSimulator]) -> LibraryBundle:
        """The compiled libraries of ``simulators`` with their cache records, to ship to the workers."""
        shipped = []
        for sim in simulators:
            path = sim.simulator.library
            data = path.read_bytes()
            shipped.append(
                ShippedLibrary(
                    entry=path.parent.name,
                    filename=path.name,
                    library=data,
                    record=(path.parent / RECORD_NAME).read_bytes(),
                    sha256=hashlib.sha256(data).hexdigest(),
                )
            )
        return cls(tuple(shipped))


_INSTALLED: set[tuple[str, str]] = set()
_SHIPPED_COMPILER: str | None = None
"""The compiler path the shipped libraries were built with: part of their cache key, so this
process finds them without a compiler of its own (None: find this machine's compiler)."""


def install_libraries(bundle: LibraryBundle) -> int:
    """Put the bundle's libraries into this process's cache (``RLED_CACHE_DIR``) unless the entry
    there already holds the very same bytes under a record signed by this user; returns how many
    were written. The shipped bytes are checked first, against the shipped SHA-256, their record's
    ``binary_sha256`` and the source hash they carry; a damaged one is refused (RuntimeError).
    Whatever the worker's cache held under the key (another variant, a forged record) is replaced
    by the shipped bytes, never used in their place."""
    global _SHIPPED_COMPILER
    written = 0
    root = cache_root()
    for lib in bundle.libraries:
        if (str(root), lib.entry) in _INSTALLED:
            continue
        for part in (lib.entry, lib.filename):  # names, never paths: nothing is written outside the cache
            if not isinstance(part, str) or part in ("", ".", "..") or "/" in part or "\0" in part:
                raise RuntimeError(f"shipped library name {part!r} is not a plain file name; run the sweep again")
        record = json.loads(lib.record)
        actual = hashlib.sha256(lib.library).hexdigest()
        if actual != lib.sha256 or record.get("binary_sha256") != lib.sha256:
            raise RuntimeError(
                f"shipped library {lib.entry}/{lib.filename} is damaged: its bytes hash to "
                f"{actual[:16]}..., shipped {lib.sha256[:16]}..., recorded "
                f"{str(record.get('binary_sha256'))[:16]}...; run the sweep again"
            )
        if cache_trust.embedded_source_hash(lib.library) != record.get("source_sha256"):
            raise RuntimeError(
                f"shipped library {lib.entry}/{lib.filename} does not carry the source hash of its "
                "record; run the sweep again"
            )
        target = root / lib.entry / lib.filename
        expected = {k: record[k] for k in ("name", "source_sha256", "compiler", "flags", "libraries")}
        if verify_cached(target, expected, root) is not None or file_sha256(target) != lib.sha256:
            if os.path.lexists(target.parent) and not (target.parent.is_dir() and not target.parent.is_symlink()):
                target.parent.unlink()
            target.parent.mkdir(parents=True, exist_ok=True)
            own = cache_trust.sign(record, root)  # signed with this process's key
            write_atomic(target.parent / RECORD_NAME, json.dumps(own, indent=2) + "\n")  # the record first
            write_atomic(target, lib.library)
            written += 1
            log.info("installed the shipped library %s into %s", lib.entry, root)
        _INSTALLED.add((str(root), lib.entry))
        _SHIPPED_COMPILER = record.get("compiler")
    return written


def _overrides_of(robot: str, n: int, params: Mapping[str, float]) -> dict[str, object]:
    """The run-time overrides (``studies.simulate.parametric_simulator.parameter_set``) of one sample (the
    imperfections apart: :func:`imperfections_of`)."""
    factors = tuple(tuple(1.0 + _rel(params, f, j) for j in range(n)) for f in ACTUATOR_FIELDS)
    overrides: dict[str, object] = _overrides(robot, params.get("load_mass"), factors)
    for k, v in params.items():
        if k in GAIN_DIMENSIONS:
            overrides[k] = np.full(n, v) if k == "Gamma" else v
    return overrides


def evaluate_sample(
    base: Mapping[str, Any],
    laws: Sequence[str],
    metrics: Sequence[str],
    columns: Sequence[str],
    params: Mapping[str, float],
    boundary_layer: bool = False,
    imperfections: bool = False,
    sample: int = 0,
) -> list[dict[str, object]]:
    """One table row per law for one parameter set (sample number ``sample``: it seeds the
    sensor noise); a diverged or rejected sample is a row, not an error."""
    robot = str(base.get("robot", "two_link_benchmark"))
    horizon = float(base.get("horizon", DEFAULT_HORIZON))
    rows = []
    for law in laws:
        sim = simulator(variant_of(base, law, params, boundary_layer, imperfections), params.get("epsilon"))
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # an overflowing value is refused by parameters()
                overrides = _overrides_of(robot, sim.dynamics.n, params)
                if imperfections:
                    overrides["imperfections"] = imperfections_of(base, params, sample)
                parameters = sim.parameters(**overrides)
            result = sim.run(parameters)
        except SimulationDiverged as exc:
            rows.append(_failed("diverged", str(exc).split(";")[0], columns, at=float(exc.t)))
            continue
        except SimulationError as exc:
            rows.append(_failed("failed", str(exc), columns))
            continue
        except ValueError as exc:
            rows.append(_failed("invalid", str(exc), columns))
            continue
        values = _flatten(
            law_metrics(LawRun(law=law, loop=sim.loop, result=result, build_seconds=0.0), horizon), metrics
        )
        rows.append({**values, "diverged": False, "status": "ok", "diverged_at_s": math.nan, "reason": ""})
    return rows


@dataclass(frozen=True)
class BatchTask:
    """A batch of samples for one worker: plain data, cheap to pickle."""

    base: Mapping[str, object]
    laws: tuple[str, ...]
    metrics: tuple[str, ...]
    columns: tuple[str, ...]
    samples: tuple[tuple[int, Mapping[str, float]], ...]
    batch: int
    boundary_layer: bool = False
    imperfections: bool = False


@dataclass(frozen=True)
class BatchResult:
    """The rows of one evaluated batch of a sweep, with the batch's wall time [s]."""

    batch: int
    rows: list[dict[str, object]]
    wall_s: float


def evaluate_batch(task: BatchTask, libraries: LibraryBundle | None = None) -> BatchResult:
    """Evaluate every sample of a batch (runs on a Dask worker, or in-process for --workers 0),
    after installing the shipped ``libraries`` this process's cache lacks."""
    start = time.perf_counter()
    if libraries is not None:
        install_libraries(libraries)
    rows = []
    for index, params in task.samples:
        evaluated = evaluate_sample(
            task.base, task.laws, task.metrics, task.columns, params, task.boundary_layer, task.imperfections, index
        )
        for law, row in zip(task.laws, evaluated, strict=False):
            rows.append({"sample": index, "law": law, **params, **row})
    return BatchResult(batch=task.batch, rows=rows, wall_s=time.perf_counter() - start)


def sweep_variants(spec: SweepSpec, plan: Sequence[Mapping[str, float]]) -> list[tuple[Variant, float | None]]:
    """Every library the plan needs (with an epsilon to build a boundary-layer one), in first-use order."""
    names = [d.name for d in spec.dimensions]
    boundary_layer, imperfections = has_boundary_layer(spec.base, names), has_imperfections(spec.base, names)
    seen: dict[Variant, float | None] = {}
    for params in plan:
        for law in spec.laws:
            seen.setdefault(variant_of(spec.base, law, params, boundary_layer, imperfections), params.get("epsilon"))
    return list(seen.items())


def prepare_libraries(spec: SweepSpec, plan: Sequence[Mapping[str, float]]) -> tuple[LibraryBundle, int]:
    """Build (compile or load) every library of the plan in this process; the bundle to ship and
    how many were compiled now (the others came from the cache)."""
    bundle, compiled = build_libraries(sweep_variants(spec, plan))
    log.info("sweep %s: %d libraries ready (%d compiled now)", spec.name, len(bundle.libraries), compiled)
    return bundle, compiled


def build_libraries(variants: Sequence[tuple[Variant, float | None]]) -> tuple[LibraryBundle, int]:
    """Build (compile or load) the libraries of ``variants`` (with an epsilon to build a
    boundary-layer one) in this process; the bundle to ship and how many were compiled now."""
    sims, compiled = [], 0
    for v, epsilon in variants:
        new = v not in _SIMULATORS
        sims.append(simulator(v, epsilon))
        compiled += int(new and not sims[-1].simulator.cached)
    return LibraryBundle.of(sims), compiled


def load_libraries(bundle: LibraryBundle, variants: Sequence[tuple[Variant, float | None]]) -> int:
    """Install ``bundle`` and build every variant's simulator in this (worker) process; how many
    libraries were installed from the bundle."""
    written = install_libraries(bundle)
    for v, epsilon in variants:
        simulator(v, epsilon)
    return written


def spec_columns(spec: SweepSpec) -> tuple[int, list[str]]:
    """The robot's joint count and the metric columns of ``spec``."""
    n = robot_models.load_robot(str(spec.base.get("robot", "two_link_benchmark"))).n
    return n, metric_columns(spec.metrics, spec.horizon, n)
