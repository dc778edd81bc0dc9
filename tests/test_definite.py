"""Proved levels of the eigenvalues (controllers.definite): interval Cholesky and the congruence test
against NumPy eigenvalues of sampled members, planted failures the tests must refuse, and the certified
range of ur5's M against 10^5 random configurations."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from rled.controllers import certified as C
from rled.controllers import definite as Dn


def _members(lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """Random symmetric members of the interval matrix [lo, hi] (entries uniform, corners included)."""
    n = lo.shape[-1]
    u = rng.uniform(size=(count, n, n))
    u[: count // 4] = np.round(u[: count // 4])  # corners
    A = lo + u * (hi - lo)
    low = np.tril(A)
    return low + np.swapaxes(np.tril(A, -1), -1, -2)


@pytest.mark.parametrize("test", [Dn.cholesky_definite, Dn.congruence_definite])
def test_definite_tests_are_sound_on_random_interval_matrices(test):
    rng = np.random.default_rng(5)
    n, N = 5, 400
    B = rng.normal(size=(N, n, n))
    C0 = B @ np.swapaxes(B, 1, 2) / n + rng.uniform(0.0, 0.3, (N, 1, 1)) * np.eye(n)
    R = rng.uniform(0, 1, (N, 1, 1)) * 10.0 ** rng.uniform(-4, -0.5, (N, 1, 1)) * np.abs(rng.normal(size=(N, n, n)))
    R = 0.5 * (R + np.swapaxes(R, 1, 2))
    lo, hi = C0 - R, C0 + R
    ok = test(lo, hi)
    assert 0 < ok.sum() < N  # both outcomes occur
    for k in np.flatnonzero(ok):
        ev = np.linalg.eigvalsh(_members(lo[k], hi[k], rng, 250))
        assert ev[:, 0].min() > 0, k


@pytest.mark.parametrize("test", [Dn.cholesky_definite, Dn.congruence_definite])
def test_definite_tests_refuse_a_family_with_one_singular_member(test):
    # [[1, x], [x, 1]] for x in [0.9, b]: singular at x = 1, so the family is definite iff b < 1
    for b, expect in ((0.999, True), (1.0, False), (1.0005, False)):
        lo = np.array([[[1.0, 0.9], [0.9, 1.0]]])
        hi = np.array([[[1.0, b], [b, 1.0]]])
        assert bool(test(lo, hi)[0]) is expect, b


def test_rayleigh_quotient_encloses_an_eigenvalue_bound():
    rng = np.random.default_rng(2)
    B = rng.normal(size=(200, 4, 4))
    A = B + np.swapaxes(B, 1, 2)
    w, V = np.linalg.eigh(A)
    v = V[:, :, 0] + 1e-3 * rng.normal(size=(200, 4))
    lo, hi = Dn.rayleigh(A, A, v)
    q = np.einsum("ni,nij,nj->n", v, A, v) / np.einsum("ni,ni->n", v, v)
    assert np.all(lo <= q) and np.all(q <= hi) and np.all(w[:, 0] <= hi)


def _planted() -> tuple[ca.Function, float]:
    """A(x) = [[2, s], [s, 1]] with s(x) = 1.42 / (1 + 1e4 (x - c)^2): lambda_min = 1.5 - sqrt(0.25 + s^2) < 0
    only where s > sqrt(2), a sub-box of width about 1.3e-3 rad around c (between two points of a 721-point grid)."""
    grid = np.linspace(-math.pi, math.pi, 721)
    c = 0.5 * (grid[400] + grid[401])
    x = ca.SX.sym("x", 1)
    s = 1.42 / (1 + 1e4 * (x[0] - c) ** 2)
    return ca.Function("planted", [x], [ca.vertcat(ca.horzcat(2, s), ca.horzcat(s, 1))]), c


@pytest.mark.slow
def test_planted_indefinite_sub_box_is_refused_where_sampling_says_yes():
    fn, c = _planted()
    mb = Dn.MatrixBoxes.build(fn)
    grid = np.linspace(-math.pi, math.pi, 721)[:, None]
    sampled = np.linalg.eigvalsh(mb.point(grid))[:, 0].min()
    assert sampled > 0  # the sampled check says "positive definite"
    dense = np.linspace(c - 0.01, c + 0.01, 200_001)[:, None]
    true_min = np.linalg.eigvalsh(mb.point(dense))[:, 0].min()
    assert true_min < 0
    r = Dn.extremal_eigen(mb, "inf", np.array([-math.pi]), np.array([math.pi]), gap=0.01, budget=4000)
    assert r.lower <= true_min <= r.upper + 1e-12
    assert r.upper < 0  # refused, with a point where it fails
    assert abs(r.argbest[0] - c) < 7e-4 and r.worst_box.lo[0] <= c + 7e-4 and r.worst_box.hi[0] >= c - 7e-4


def test_two_link_levels_against_the_closed_form(two_link_dynamics):
    """M depends on cos q2 only: lambda_min and lambda_max on [-pi, pi] from 2,000,001 values of cos."""
    mm = C.MassMatrixBoxes.build(two_link_dynamics)
    qs = np.linspace(-math.pi, math.pi, 200_001)[:, None]
    ev = np.linalg.eigvalsh(mm.batch.point(qs))
    for sense, exact in (("inf", ev[:, 0].min()), ("sup", ev[:, -1].max())):
        r = Dn.extremal_eigen(mm.batch, sense, mm.domain.lo, mm.domain.hi, gap=1e-4, budget=5000)
        assert r.certified and r.gap <= 1e-4
        assert r.lower - 1e-9 <= exact <= r.upper + 1e-9


@pytest.mark.slow
def test_ur5_certified_range_contains_random_configurations(derived_robot):
    ur5 = derived_robot("ur5")[1]
    mm = C.MassMatrixBoxes.build(ur5)
    floor = C.inertia_floor(ur5.robot.model)
    r = C.eigen_range(mm, gap=0.01, budget=3000, lambda_min_floor=floor)
    rng = np.random.default_rng(11)
    xs = rng.uniform(mm.domain.lo, mm.domain.hi, (100_000, mm.domain.lo.size))
    ev = np.linalg.eigvalsh(mm.batch.point(xs))
    assert r.lambda_min.lower <= ev[:, 0].min() and ev[:, -1].max() <= r.lambda_max.upper
    # the attained ends are values at points: no sample may beat them by more than the sampling error
    assert r.lambda_min.upper <= ev[:, 0].min() + 1e-6 and r.lambda_max.lower >= ev[:, -1].max() - 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_batched_mass_matrix_enclosures_contain_point_evaluations(derived_robot, name):
    """Natural extension, affine form and the PSD clamps (D = M - J >= 0): every sampled M(q) of a box
    lies in its enclosure, on boxes of several widths, some straddling 0 and +-pi/2."""
    from support import random_boxes

    dyn = derived_robot(name)[1]
    mm = C.MassMatrixBoxes.build(dyn)
    assert mm.batch.psd_offset is not None
    rng = np.random.default_rng(3)
    boxes = [b for _ in range(6) for b in random_boxes(rng, mm.domain.lo.size)]
    lo, hi = np.array([a for a, _ in boxes]), np.array([b for _, b in boxes])
    Al, Ah = mm.batch.enclose(lo, hi)
    for k in range(lo.shape[0]):
        xs = rng.uniform(lo[k], hi[k], (2_000, lo.shape[1]))
        xs[:8] = np.where(rng.uniform(size=(8, lo.shape[1])) < 0.5, lo[k], hi[k])  # corners
        Ms = mm.batch.point(xs)
        assert np.all(Al[k] <= Ms) and np.all(Ms <= Ah[k]), k
