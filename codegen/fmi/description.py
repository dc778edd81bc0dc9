"""The XML an FMU carries: ``modelDescription.xml`` (FMI 2.0 and 3.0) and ``buildDescription.xml``.

A unit is described once, as a tuple of :class:`Variable` (every one a real scalar, its value
reference its index in the unit's C value array) and a :class:`UnitInfo`; the writers lay it out
in either standard's schema. Vectors are scalar variables with structured names (``q[1]``,
``gains.Gamma[2]``: ``variableNamingConvention="structured"``, 1-based like the standard's
examples), so the FMI 2 and FMI 3 descriptions name the same variables.
"""

from __future__ import annotations

import math
import re
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from xml.sax.saxutils import quoteattr

FMI_VERSIONS: tuple[str, ...] = ("3", "2")
"""The FMI versions the toolkit writes (3.0 by default)."""

CAUSALITIES = ("independent", "input", "output", "parameter")
VARIABILITIES = ("continuous", "discrete", "fixed", "tunable")

UNITS: dict[str, dict[str, int]] = {
    # SI base-unit exponents of every unit a variable may carry (FMI <BaseUnit>)
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "rad/s3": {"rad": 1, "s": -3},
    "A": {"A": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg": {"kg": 1},
    "kg.m": {"kg": 1, "m": 1},
    "A/s": {"A": 1, "s": -1},
}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[[1-9][0-9]*\])?(\.[A-Za-z_][A-Za-z0-9_]*(\[[1-9][0-9]*\])?)*$")


@dataclass(frozen=True)
class Variable:
    """One real scalar of a unit. ``start`` is required for inputs and parameters (FMI: initial
    "exact"); outputs are computed (initial "calculated", no start)."""

    name: str
    causality: str
    variability: str
    description: str
    unit: str | None = None
    start: float | None = None

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"FMU variable name {self.name!r} is not a structured name (a.b[1])")
        if self.causality not in CAUSALITIES:
            raise ValueError(f"{self.name}: causality {self.causality!r} is not one of {CAUSALITIES}")
        if self.variability not in VARIABILITIES:
            raise ValueError(f"{self.name}: variability {self.variability!r} is not one of {VARIABILITIES}")
        if self.unit is not None and self.unit not in UNITS:
            raise ValueError(f"{self.name}: unit {self.unit!r} is not defined; add it to UNITS")
        needs_start = self.causality in ("input", "parameter")
        if needs_start and (self.start is None or not math.isfinite(self.start)):
            raise ValueError(f"{self.name}: an {self.causality} needs a finite start value, got {self.start!r}")
        if not needs_start and self.start is not None:
            raise ValueError(f"{self.name}: a {self.causality} variable takes no start value")


@dataclass(frozen=True)
class UnitInfo:
    """What the description says about the unit besides its variables."""

    model_name: str
    model_identifier: str
    description: str
    generation_tool: str
    step_size: float
    """The default (and, with ``fixed_step``, the only) communication step [s]."""
    fixed_step: bool
    stop_time: float
    token: str = field(default_factory=lambda: "{" + str(uuid.uuid4()) + "}")
    date: str = field(default_factory=lambda: datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
    internal_step: float | None = None
    """The fixed step the unit integrates with inside a communication step [s] (FMI 3
    ``fixedInternalStepSize``); None: the communication step itself."""
    feedthrough: bool = False
    """The outputs depend on the inputs at the same communication point (a sampled controller's u);
    otherwise they depend on no input (they come from the last step)."""
    sources: tuple[str, ...] = ()
    """C sources of the unit, relative to ``sources/`` (buildDescription.xml, FMI 2 SourceFiles)."""


def check_variables(variables: tuple[Variable, ...]) -> None:
    """ValueError when two variables share a name or the independent variable is not first."""
    seen: set[str] = set()
    for v in variables:
        if v.name in seen:
            raise ValueError(f"FMU variable {v.name!r} is named twice")
        seen.add(v.name)
    if not variables or variables[0].causality != "independent":
        raise ValueError("the first FMU variable must be the independent variable (time)")


def _fmt(value: float) -> str:
    return repr(float(value))


def _units_block(variables: tuple[Variable, ...]) -> list[str]:
    used = sorted({v.unit for v in variables if v.unit})
    lines = ["  <UnitDefinitions>"]
    for name in used:
        exps = " ".join(f"{k}={quoteattr(str(e))}" for k, e in UNITS[name].items())
        lines += [f"    <Unit name={quoteattr(name)}>", f"      <BaseUnit {exps}/>", "    </Unit>"]
    lines.append("  </UnitDefinitions>")
    return lines if used else []


def _attrs(v: Variable, vr: int, version: str) -> str:
    parts = [
        f"name={quoteattr(v.name)}",
        f"valueReference={quoteattr(str(vr))}",
        f"description={quoteattr(v.description)}",
        f"causality={quoteattr(v.causality)}",
        f"variability={quoteattr(v.variability)}",
    ]
    if v.causality == "output":
        parts.append('initial="calculated"')
    elif v.causality == "parameter":
        parts.append('initial="exact"')
    if version == "3":
        if v.unit:
            parts.append(f"unit={quoteattr(v.unit)}")
        if v.start is not None:
            parts.append(f"start={quoteattr(_fmt(v.start))}")
    return " ".join(parts)


def model_description(version: str, info: UnitInfo, variables: tuple[Variable, ...]) -> str:
    """The text of ``modelDescription.xml`` for FMI ``version`` ("3" or "2")."""
    check_variables(variables)
    if version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {version!r} is not supported; use one of {FMI_VERSIONS}")
    head = [
        f"description={quoteattr(info.description)}",
        f"generationTool={quoteattr(info.generation_tool)}",
        f"generationDateAndTime={quoteattr(info.date)}",
        'variableNamingConvention="structured"',
    ]
    outputs = [vr for vr, v in enumerate(variables) if v.causality == "output"]
    inputs = [vr for vr, v in enumerate(variables) if v.causality == "input"] if info.feedthrough else []
    depends3 = f'dependencies="{" ".join(str(vr) for vr in inputs)}"'
    depends2 = f'dependencies="{" ".join(str(vr + 1) for vr in inputs)}"'
    variable_step = "false" if info.fixed_step else "true"
    experiment = (
        f'  <DefaultExperiment startTime="0.0" stopTime={quoteattr(_fmt(info.stop_time))} '
        f"stepSize={quoteattr(_fmt(info.step_size))}/>"
    )
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if version == "3":
        lines += [
            f'<fmiModelDescription fmiVersion="3.0" modelName={quoteattr(info.model_name)} '
            f"instantiationToken={quoteattr(info.token)} " + " ".join(head) + ">",
            f"  <CoSimulation modelIdentifier={quoteattr(info.model_identifier)} "
            f"canHandleVariableCommunicationStepSize={quoteattr(variable_step)} "
            f"fixedInternalStepSize={quoteattr(_fmt(info.internal_step or info.step_size))} "
            'canGetAndSetFMUState="false" canSerializeFMUState="false" '
            'providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false" '
            'hasEventMode="false"/>',
        ]
        lines += _units_block(variables)
        lines += [experiment, "  <ModelVariables>"]
        for vr, v in enumerate(variables):
            lines.append(f"    <Float64 {_attrs(v, vr, version)}/>")
        lines += ["  </ModelVariables>", "  <ModelStructure>"]
        lines += [f'    <Output valueReference="{vr}" {depends3}/>' for vr in outputs]
        lines += [f'    <InitialUnknown valueReference="{vr}"/>' for vr in outputs]
        lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
        return "\n".join(lines)
    lines += [
        f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(info.model_name)} '
        f"guid={quoteattr(info.token)} " + " ".join(head) + ">",
        f"  <CoSimulation modelIdentifier={quoteattr(info.model_identifier)} "
        f"canHandleVariableCommunicationStepSize={quoteattr(variable_step)} "
        'canGetAndSetFMUstate="false" canSerializeFMUstate="false">',
        "    <SourceFiles>",
        *(f"      <File name={quoteattr(s)}/>" for s in info.sources),
        "    </SourceFiles>",
        "  </CoSimulation>",
    ]
    lines += _units_block(variables)
    lines += [experiment, "  <ModelVariables>"]
    for vr, v in enumerate(variables):
        real = ["<Real"]
        if v.unit:
            real.append(f"unit={quoteattr(v.unit)}")
        if v.start is not None:
            real.append(f"start={quoteattr(_fmt(v.start))}")
        lines += [
            f"    <ScalarVariable {_attrs(v, vr, version)}>",
            f"      {' '.join(real)}/>",
            "    </ScalarVariable>",
        ]
    lines += ["  </ModelVariables>", "  <ModelStructure>"]
    if outputs:
        lines += [
            "    <Outputs>",
            *(f'      <Unknown index="{vr + 1}" {depends2}/>' for vr in outputs),
            "    </Outputs>",
            "    <InitialUnknowns>",
            *(f'      <Unknown index="{vr + 1}"/>' for vr in outputs),
            "    </InitialUnknowns>",
        ]
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def build_description(info: UnitInfo, version: str) -> str:
    """The text of ``sources/buildDescription.xml``: one source file set, compiled as C99 with
    the standard's headers (``fmi3Functions.h``/``fmi2Functions.h``, which the importer provides)."""
    files = "\n".join(f"      <SourceFile name={quoteattr(s)}/>" for s in info.sources)
    fmi = "3.0" if version == "3" else "2.0"
    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<fmiBuildDescription fmiVersion="3.0">',
            f"  <!-- {info.model_identifier}: FMI {fmi} co-simulation; C99, link with the maths library (-lm); "
            "the FMI headers come from the importing tool -->",
            f"  <BuildConfiguration modelIdentifier={quoteattr(info.model_identifier)}>",
            '    <SourceFileSet language="C99">',
            files,
            "    </SourceFileSet>",
            '    <Library name="m"/>',
            "  </BuildConfiguration>",
            "</fmiBuildDescription>",
            "",
        ]
    )
