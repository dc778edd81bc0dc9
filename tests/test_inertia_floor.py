"""The structural lower bound lambda_min(M(q)) >= min J (D(q) >= 0 when every body inertia is PSD):
against NumPy eigenvalues of sampled M(q), and refused for a non-physical inertia."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from rled import robot_models
from rled.controllers import certified as C
from rled.controllers import sampling


@pytest.fixture(scope="module")
def ur5(derived_robot):
    return derived_robot("ur5")[1]


@pytest.mark.slow
def test_floor_below_every_sampled_eigenvalue(ur5):
    floor = C.inertia_floor(ur5.robot.model)
    assert floor == pytest.approx(float(np.min(ur5.robot.model.armature)))
    ws = sampling.sample_workspace(ur5, ur5.M, 20_000, 3)
    lam = np.linalg.eigvalsh(sampling.mass_matrices(ur5, ws))[:, 0]
    assert lam.min() >= floor  # and close to it: the wrist's rotor inertia dominates the smallest eigenvalue
    assert lam.min() - floor < 0.05


def test_floor_refused_for_a_non_physical_inertia():
    model = pin.Model(robot_models.load_robot("two_link_benchmark").model)
    assert C.inertia_floor(model) == pytest.approx(float(np.min(model.armature)))
    # inertia about the joint too small for the mass at 1 m: the inertia about the centre of mass is indefinite
    model.inertias[2] = pin.Inertia.FromDynamicParameters(np.array([2.0, 2.0, 0, 0, 0.01, 0, 0.01, 0, 0, 0.01]))
    assert np.linalg.eigvalsh(model.inertias[2].matrix())[0] < 0
    assert C.inertia_floor(model) == -math.inf


@pytest.mark.slow
def test_certified_range_uses_the_floor(ur5):
    mm = C.MassMatrixBoxes.build(ur5)
    floor = C.inertia_floor(ur5.robot.model)
    r = C.eigen_range(mm, gap=0.01, budget=20, lambda_min_floor=floor)
    ws = sampling.sample_workspace(ur5, ur5.M, 5_000, 4)
    lam = np.linalg.eigvalsh(sampling.mass_matrices(ur5, ws))
    assert floor <= r.lambda_min.lower <= lam[:, 0].min() and lam[:, -1].max() <= r.lambda_max.upper
    assert r.lambda_min.gap < 0.1  # from gap ~1 without the floor
