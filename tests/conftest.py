"""Shared fixtures: each catalogue robot is loaded and derived once per test session."""

from __future__ import annotations

import pytest

from robot_models import Dynamics, RLEDRobot, derive, load_robot

CATALOGUE_ROBOTS = ("two_link_benchmark", "ur5", "panda")


@pytest.fixture(scope="session")
def derived_robot():
    """``derived_robot(name) -> (robot, dynamics)`` for a catalogue robot with default overrides, cached."""
    cache: dict[str, tuple[RLEDRobot, Dynamics]] = {}

    def get(name: str) -> tuple[RLEDRobot, Dynamics]:
        if name not in cache:
            robot = load_robot(name)
            cache[name] = (robot, derive(robot))
        return cache[name]

    return get
