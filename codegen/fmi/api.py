"""The FMI functions a co-simulation unit exports but does not support, written as C.

Importers resolve every function of the standard's API when they load a binary (FMPy does),
so a unit defines all of them; those outside co-simulation with real variables return an
error status after one log line. The signatures are the standard's (``fmi3Functions.h``,
``fmi2Functions.h``); the implemented ones live in ``templates/fmi3_wrapper.c.in`` and
``templates/fmi2_wrapper.c.in``.
"""

from __future__ import annotations

import re

_VR = "const fmi3ValueReference valueReferences[], size_t nValueReferences"
_OTHER_TYPES = (
    "Float32",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
)
"""The FMI 3 variable types besides Float64, whose getters and setters the units define (and refuse)."""
_FMI3_UNSUPPORTED: tuple[str, ...] = (
    "fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken, "
    "fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, "
    "fmi3LogMessageCallback logMessage)",
    "fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken, "
    "fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, "
    "fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate, "
    "fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)",
    "fmi3Status fmi3EnterEventMode(fmi3Instance instance)",
    *(f"fmi3Status fmi3Get{t}(fmi3Instance instance, {_VR}, fmi3{t} values[], size_t nValues)" for t in _OTHER_TYPES),
    f"fmi3Status fmi3GetBinary(fmi3Instance instance, {_VR}, size_t valueSizes[], fmi3Binary values[], size_t nValues)",
    f"fmi3Status fmi3GetClock(fmi3Instance instance, {_VR}, fmi3Clock values[])",
    *(
        f"fmi3Status fmi3Set{t}(fmi3Instance instance, {_VR}, const fmi3{t} values[], size_t nValues)"
        for t in _OTHER_TYPES
    ),
    f"fmi3Status fmi3SetBinary(fmi3Instance instance, {_VR}, const size_t valueSizes[], const fmi3Binary values[], "
    "size_t nValues)",
    f"fmi3Status fmi3SetClock(fmi3Instance instance, {_VR}, const fmi3Clock values[])",
    "fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, "
    "size_t* nDependencies)",
    "fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, "
    "size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], "
    "fmi3DependencyKind dependencyKinds[], size_t nDependencies)",
    "fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState)",
    "fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)",
    "fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState)",
    "fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t* size)",
    "fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], "
    "size_t size)",
    "fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, "
    "fmi3FMUState* FMUState)",
    *(
        f"fmi3Status fmi3Get{kind}Derivative(fmi3Instance instance, const fmi3ValueReference unknowns[], "
        "size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, "
        "fmi3Float64 sensitivity[], size_t nSensitivity)"
        for kind in ("Directional", "Adjoint")
    ),
    "fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)",
    "fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)",
    f"fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, {_VR}, fmi3Float64 intervals[], "
    "fmi3IntervalQualifier qualifiers[])",
    f"fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, {_VR}, fmi3UInt64 counters[], "
    "fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])",
    f"fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, {_VR}, fmi3Float64 shifts[])",
    f"fmi3Status fmi3GetShiftFraction(fmi3Instance instance, {_VR}, fmi3UInt64 counters[], fmi3UInt64 resolutions[])",
    f"fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, {_VR}, const fmi3Float64 intervals[])",
    f"fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, {_VR}, const fmi3UInt64 counters[], "
    "const fmi3UInt64 resolutions[])",
    f"fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, {_VR}, const fmi3Float64 shifts[])",
    f"fmi3Status fmi3SetShiftFraction(fmi3Instance instance, {_VR}, const fmi3UInt64 counters[], "
    "const fmi3UInt64 resolutions[])",
    "fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)",
    "fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, "
    "fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, "
    "fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime)",
    "fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)",
    "fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, "
    "fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation)",
    "fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)",
    "fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], "
    "size_t nContinuousStates)",
    "fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], "
    "size_t nContinuousStates)",
    "fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)",
    "fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)",
    "fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], "
    "size_t nContinuousStates)",
    "fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators)",
    "fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates)",
    "fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], "
    "size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)",
    "fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, "
    "fmi3Float64 activationTime)",
)

_VR2 = "const fmi2ValueReference vr[], size_t nvr"
_FMI2_UNSUPPORTED: tuple[str, ...] = (
    *(f"fmi2Status fmi2Get{t}(fmi2Component c, {_VR2}, fmi2{t} value[])" for t in ("Integer", "Boolean", "String")),
    *(
        f"fmi2Status fmi2Set{t}(fmi2Component c, {_VR2}, const fmi2{t} value[])"
        for t in ("Integer", "Boolean", "String")
    ),
    "fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate)",
    "fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)",
    "fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate)",
    "fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size)",
    "fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)",
    "fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, "
    "fmi2FMUstate* FMUstate)",
    "fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], "
    "size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[], "
    "fmi2Real dvUnknown[])",
    "fmi2Status fmi2EnterEventMode(fmi2Component c)",
    "fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* fmi2eventInfo)",
    "fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)",
    "fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint, "
    "fmi2Boolean* enterEventMode, fmi2Boolean* terminateSimulation)",
    "fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)",
    "fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)",
    "fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)",
    "fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)",
    "fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)",
    "fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)",
    "fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, "
    "const fmi2Integer order[], const fmi2Real value[])",
    "fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, "
    "const fmi2Integer order[], fmi2Real value[])",
    "fmi2Status fmi2CancelStep(fmi2Component c)",
    "fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value)",
    "fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value)",
    "fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value)",
    "fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value)",
    "fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value)",
)

_SIGNATURE = re.compile(r"^(\w+\*?) (\w+)\((.*)\)$")


def _parameter_names(arguments: str) -> list[str]:
    names = []
    for arg in arguments.split(","):
        m = re.search(r"(\w+)\s*(\[\])?\s*$", arg.strip())
        if m is None:
            raise ValueError(f"cannot read the parameter name of {arg!r}")
        names.append(m.group(1))
    return names


def unsupported_functions(version: str) -> str:
    """C definitions of the FMI ``version`` functions the unit does not support: each logs through
    the instance's logger (``rled_fmu_unsupported``, defined by the wrapper) and returns an error
    (NULL for the other kinds of instantiation)."""
    table = _FMI3_UNSUPPORTED if version == "3" else _FMI2_UNSUPPORTED
    first = "instance" if version == "3" else "c"
    out = []
    for signature in table:
        m = _SIGNATURE.match(signature)
        if m is None:
            raise ValueError(f"bad signature {signature!r}")
        result, name, arguments = m.groups()
        names = _parameter_names(arguments)
        body = [f"  (void){n};" for n in names]
        if result.endswith("Instance"):
            body.append("  return NULL; /* this unit is a co-simulation unit only */")
        else:
            body[names.index(first)] = ""
            body.append(f'  return rled_fmu_unsupported({first}, "{name}");')
        out += [f"{result} {name}({arguments}) {{", *[b for b in body if b], "}", ""]
    return "\n".join(out)
