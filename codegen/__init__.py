"""CasADi functions to C: emission, compilation, loading, and the compiled closed-loop simulator."""

from .capi import CapiUnit, RuntimeParameters, StubPlant, emit_capi
from .compiler import (
    FLOAT_FLAGS,
    STRICT_FLAGS,
    BuildResult,
    CompilationError,
    CompilerNotFoundError,
    build_executable,
    build_shared,
    compile_object,
    find_compiler,
)
from .emitter import REAL_TYPES, EmittedFunction, EmittedUnit, emit
from .host_build import (
    FLOAT_STRICT_FLAGS,
    HeapAllocationError,
    build,
    build_and_load,
    check_no_heap,
    load,
    undefined_symbols,
)
from .schemes import SCHEMES, Scheme
from .sim_problem import MODES, ClosedLoopProblem, reference_step
from .simulator import CompiledSimulator, SimulationDiverged, SimulationError, SimulationResult, compile_simulator
from .sliding import SWITCHINGS, Switching, implicit_switching_hold, rk4_step

__all__ = [
    "SCHEMES",
    "SWITCHINGS",
    "Scheme",
    "Switching",
    "FLOAT_FLAGS",
    "FLOAT_STRICT_FLAGS",
    "MODES",
    "REAL_TYPES",
    "STRICT_FLAGS",
    "BuildResult",
    "CapiUnit",
    "ClosedLoopProblem",
    "CompilationError",
    "CompiledSimulator",
    "CompilerNotFoundError",
    "EmittedFunction",
    "EmittedUnit",
    "HeapAllocationError",
    "RuntimeParameters",
    "SimulationDiverged",
    "SimulationError",
    "SimulationResult",
    "StubPlant",
    "build",
    "build_executable",
    "build_and_load",
    "build_shared",
    "check_no_heap",
    "compile_object",
    "compile_simulator",
    "emit",
    "emit_capi",
    "find_compiler",
    "implicit_switching_hold",
    "load",
    "reference_step",
    "rk4_step",
    "undefined_symbols",
]
