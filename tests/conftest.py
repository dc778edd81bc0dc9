"""Shared fixtures: each catalogue robot is loaded and derived once per test session."""

from __future__ import annotations

import os

import pytest

from rled.robot_models import Dynamics, RLEDRobot, derive, load_robot

CATALOGUE_ROBOTS = ("two_link_benchmark", "ur5", "panda")


@pytest.hookimpl(trylast=True)  # after -m/-k deselection, so a deselected test starts nothing
def pytest_collection_modifyitems(session, config, items):
    """Start the slow fresh-install test in the background as soon as it is selected (see its module)."""
    if os.environ.get("RLED_SKIP_FRESH_INSTALL") == "1" or config.option.collectonly:
        return
    fresh = [item for item in items if item.get_closest_marker("fresh_install")]
    if fresh:
        fresh[0].module.start_in_background()
        items[:] = [item for item in items if item not in fresh] + fresh  # wait for it last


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


@pytest.fixture(scope="module")
def two_link_dynamics(derived_robot) -> Dynamics:
    """The symbolic dynamics of the paper's two-link arm (``two_link_benchmark``)."""
    return derived_robot("two_link_benchmark")[1]


@pytest.fixture()
def private_cache(tmp_path, monkeypatch):
    """A compiled-code cache of the test's own, so that every cache hit is the test's doing."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("RLED_CACHE_DIR", str(cache))
    return cache
