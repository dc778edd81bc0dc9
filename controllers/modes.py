"""How a controller is realised against the plant: as an analogue loop or a digital one."""

from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    """How the controller meets the plant in the simulator."""

    CONTINUOUS = "continuous"
    """The law evaluated inside every stage of the scheme (an analogue controller)."""
    SAMPLED = "sampled"
    """A digital controller: the law every sample period, its voltage held in between."""
