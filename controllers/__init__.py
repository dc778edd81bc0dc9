"""The paper's control laws as CasADi functions with explicit controller state."""

from . import certification, lyapunov, sampling
from .gains import PAPER_ALPHA_HAT0, Gains
from .laws import (
    LAWS,
    OUTPUT_NAMES,
    TORQUE_LEVEL_VOLTAGES,
    ControlLaw,
    LawInputs,
    LawSpec,
    LawTerms,
    build_law,
    full,
    law_names,
    law_spec,
    register_law,
    simplified,
    torque_level,
)
from .loop import OUTPUT_LAYOUT, ClosedLoop, closed_loop, plant_rhs
from .lyapunov import DesignCheck, check_design, matrix_A, matrix_C, matrix_P, matrix_Q, minimal_gamma, positivity
from .modes import Mode
from .reference import Reference, ReferenceKind, paper_reference, sinusoid_reference
from .shared_loop import ControllerSymbols, ManipulatorLoop, manipulator_loop

__all__ = [
    "Mode",
    "ReferenceKind",
    "ClosedLoop",
    "ControlLaw",
    "ControllerSymbols",
    "DesignCheck",
    "Gains",
    "LAWS",
    "LawInputs",
    "LawSpec",
    "LawTerms",
    "ManipulatorLoop",
    "OUTPUT_LAYOUT",
    "OUTPUT_NAMES",
    "PAPER_ALPHA_HAT0",
    "Reference",
    "TORQUE_LEVEL_VOLTAGES",
    "build_law",
    "check_design",
    "closed_loop",
    "full",
    "law_names",
    "law_spec",
    "certification",
    "lyapunov",
    "manipulator_loop",
    "matrix_A",
    "matrix_C",
    "matrix_P",
    "matrix_Q",
    "minimal_gamma",
    "paper_reference",
    "plant_rhs",
    "positivity",
    "sampling",
    "register_law",
    "simplified",
    "sinusoid_reference",
    "torque_level",
]
