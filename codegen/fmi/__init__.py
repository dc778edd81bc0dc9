"""FMI 2.0/3.0 co-simulation units: a sampled controller or a whole closed loop, as ``.fmu``.

:mod:`.units` turns a law with run-time gains or a compiled closed-loop problem into
:class:`FmuSources`; :func:`write_fmu` compiles them with strict warnings and zips the unit
(``modelDescription.xml``, ``binaries/<platform>/``, ``sources/`` with ``buildDescription.xml``).
"""

from .description import FMI_VERSIONS, UNITS, UnitInfo, Variable, build_description, model_description
from .package import FmuFile, FmuSources, fmi_headers, platform_folder, write_fmu
from .units import ClosedLoopSpec, LoadParameter, UnitNames, closed_loop_sources, controller_sources

__all__ = [
    "FMI_VERSIONS",
    "UNITS",
    "ClosedLoopSpec",
    "FmuFile",
    "FmuSources",
    "LoadParameter",
    "UnitInfo",
    "UnitNames",
    "Variable",
    "build_description",
    "closed_loop_sources",
    "controller_sources",
    "fmi_headers",
    "model_description",
    "platform_folder",
    "write_fmu",
]
