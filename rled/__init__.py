"""rled: motion control of robot manipulators driven by electric motors.

One import namespace for the whole toolkit, in the order data flows through it:

* :mod:`rled.robot_models`: what a robot is and its symbolic dynamics (D, B, G, the regressor and its exact rate);
* :mod:`rled.controllers`: the paper's control laws as CasADi functions, gains, imperfections, the Lyapunov design;
* :mod:`rled.codegen`: CasADi functions to C, host and microcontroller builds, the compiled closed-loop simulator;
* :mod:`rled.studies`: scenarios, runs, results, sweeps, the jobs behind the commands and the ``rled`` command line.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rled")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
