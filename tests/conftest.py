"""Shared fixtures: each catalogue robot is loaded and derived once per test session."""

from __future__ import annotations

import os

import pytest

from rled.robot_models import Dynamics, RLEDRobot, derive, load_robot

CATALOGUE_ROBOTS = ("two_link_benchmark", "ur5", "panda")


MAX_TEST_WORKERS = 4
"""``-n auto`` (pyproject's addopts) starts at most this many pytest-xdist workers: each imports
CasADi and Pinocchio and derives the catalogue robots itself, and more than a handful of workers
only queue on the compiler and the shared compiled-code cache."""

HEAVY_FIRST = (
    "test_fresh_install.py",
    "test_tune.py",
    "test_sweep.py",
    "test_hostile_inputs.py",
    "test_verify.py",
    "test_notebooks.py",
    "test_hostile_manifest.py",
    "test_hostile_sweep.py",
    "test_certified.py",
    "test_studies.py",
    "test_parametric.py",
)
"""Test modules that take a minute or more, longest first. xdist hands out whole modules
(``--dist loadfile``) in collection order, so starting the long ones first keeps the last worker
from finishing alone long after the others."""


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per CPU this process may run on, at most :data:`MAX_TEST_WORKERS`."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cpus, MAX_TEST_WORKERS))


def _heavy_rank(item) -> int:
    name = item.path.name
    return HEAVY_FIRST.index(name) if name in HEAVY_FIRST else len(HEAVY_FIRST)


@pytest.hookimpl(trylast=True)  # after -m/-k deselection, so a deselected test starts nothing
def pytest_collection_modifyitems(session, config, items):
    """Long modules first (a stable sort: every xdist worker must collect the same order).

    In a single process (``-p no:xdist`` or ``-n 0``) the slow fresh-install test instead starts in
    the background as soon as it is selected and is waited for last (see its module); under xdist
    it is one more module that a worker runs while the other workers run the rest.
    """
    items.sort(key=_heavy_rank)
    if hasattr(config, "workerinput") or os.environ.get("RLED_SKIP_FRESH_INSTALL") == "1":
        return
    if config.option.collectonly:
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
