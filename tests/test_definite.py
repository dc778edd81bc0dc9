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
from rled.controllers import sampling
from rled.robot_models import spatial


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


# ---------------------------------------------------------------------------------------------
# The articulated floor (controllers.articulated): a subtree set free
# ---------------------------------------------------------------------------------------------


def _pinocchio_split(model, root: int, q: np.ndarray):
    """W, J_root and D_R of the lemma from Pinocchio: body Jacobians and spatial inertias, body by body."""
    import pinocchio as pin

    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    n = model.nv
    light = list(range(root, n))  # a serial chain: the joints below root (velocity indices)
    W = np.zeros((6 + len(light), 6 + len(light)))
    D_R = np.zeros((n, n))
    for b in range(1, n + 1):
        I_b = model.inertias[b].matrix()
        Jb = pin.getJointJacobian(model, data, b, pin.LOCAL)
        if b < root:
            D_R += Jb.T @ I_b @ Jb
        else:
            Ad = (data.oMi[b].inverse() * data.oMi[root]).toActionMatrix()
            T = np.hstack([Ad, Jb[:, light]])
            W += T.T @ I_b @ T
    return W, pin.getJointJacobian(model, data, root, pin.LOCAL)[:, :root], D_R


@pytest.mark.slow
@pytest.mark.parametrize("name,root", [("ur5", 3), ("panda", 4)])
def test_subtree_inertia_and_root_jacobian_against_pinocchio(derived_robot, name, root):
    from rled.robot_models import composite, spatial

    dyn = derived_robot(name)[1]
    model = dyn.robot.model
    joints = spatial.joint_infos(model)
    q = ca.SX.sym("q", dyn.n)
    tr = spatial.joint_transforms(joints, q)
    W, light = composite.subtree_inertia(joints, tr, spatial.model_standard_parameters(model), root)
    Jr, heavy = composite.root_jacobian(joints, tr, root)
    assert light == list(range(root, dyn.n)) and heavy == list(range(root))
    assert not any(ca.depends_on(W, q[i]) for i in heavy)  # W depends on the light joints only
    f = ca.Function("f", [q], [W, Jr])
    rng = np.random.default_rng(4)
    for _ in range(5):
        qq = rng.uniform(-3, 3, dyn.n)
        W_p, J_p, D_R = _pinocchio_split(model, root, qq)
        W_c, J_c = (np.asarray(v) for v in f(qq))
        assert np.allclose(W_c, W_p, atol=1e-11) and np.allclose(J_c, J_p, atol=1e-11)
        T = np.zeros((6 + len(light), dyn.n))
        T[:6, heavy] = J_c
        T[6:, light] = np.eye(len(light))
        D = np.asarray(dyn.D(qq))
        assert np.allclose(D, T.T @ W_c @ T + D_R, atol=1e-11)  # the lemma's identity
        assert np.linalg.eigvalsh(D_R)[0] > -1e-12


@pytest.mark.slow
def test_choose_root_picks_the_deepest_split_above_the_level():
    from rled.controllers import articulated as Ar
    from rled.robot_models import load_robot

    ur5 = load_robot("ur5")
    assert Ar.choose_root(ur5, 0.214) == 3
    assert Ar.choose_root(load_robot("panda"), 0.203) == 4
    assert Ar.choose_root(ur5, 1.0) is None  # no rotor inertia above the level
    assert Ar.choose_root(load_robot("two_link_benchmark"), 6.9) is None  # lambda_min(M) above both J


def _pencil_eigvalsh(M: np.ndarray, K: np.ndarray | None) -> np.ndarray:
    """Eigenvalues of K^-1/2 M K^-1/2 (of M without K), batched: the oracle for the pencil (M, K)."""
    if K is None:
        return np.linalg.eigvalsh(M)
    r = 1.0 / np.sqrt(K)
    return np.linalg.eigvalsh(M * r[:, None] * r[None, :])


_PENCIL = np.array([30.0, 30.0, 30.0, 12.0, 12.0, 12.0])  # K_N Gamma of ur5's catalogue drives, Gamma = 3


@pytest.mark.parametrize(
    "name,root,metric",
    [("ur5", 3, None), ("ur5", 3, _PENCIL), pytest.param("panda", 4, None, marks=pytest.mark.slow)],
)
def test_freed_subtree_levels_are_sound_and_refuse_above_the_minimum(derived_robot, name, root, metric):
    """Whenever the lemma proves lambda_min(M) >= t (of the pencil (M, K) with a metric) on a box of
    the light joints, 10^4 sampled M(q) with those light coordinates (and the heavy ones anywhere in
    the joint box) and the box corners have eigenvalues >= t; a level above a value attained in the
    box is refused."""
    from rled.controllers import articulated as Ar

    dyn = derived_robot(name)[1]
    fs = Ar.FreedSubtree.build(dyn.robot, root, metric=metric)
    lo_q, hi_q = dyn.robot.position_limits()
    rng = np.random.default_rng(8)
    c = np.asarray(fs.coords)
    proved_some = 0
    for w in (0.02, 0.1, 0.3, 1.0):
        centre = rng.uniform(fs.lo, fs.hi)
        a, b = np.maximum(centre - w / 2, fs.lo), np.minimum(centre + w / 2, fs.hi)
        qs = rng.uniform(lo_q, hi_q, (10_000, dyn.n))
        qs[:, c] = rng.uniform(a, b, (10_000, c.size))
        corners = (rng.uniform(size=(64, c.size)) < 0.5).astype(float)
        qs[: corners.shape[0], c] = a + corners * (b - a)
        lam = _pencil_eigvalsh(sampling.evaluate_batch(dyn.M, qs), metric)[:, 0].min()
        levels = np.array([lam * (1 - f) for f in (0.05, 0.02, 0.01, 0.005, 0.002)] + [lam + 1e-6, lam * 1.01])
        ok = fs.proves(a[None], b[None], levels)[0]
        assert not ok[-2:].any(), (w, lam)  # above the smallest sampled value: must refuse
        assert np.all(levels[ok] <= lam), (w, levels[ok], lam)
        proved_some += int(ok.any())
    assert proved_some >= 2  # the test proves something on the narrow boxes


def test_freed_subtree_rejects_levels_at_the_heavy_rotor_inertia():
    from rled.controllers import articulated as Ar
    from rled.robot_models import load_robot

    fs = Ar.FreedSubtree.build(load_robot("ur5"), 3)
    with pytest.raises(ValueError, match="below a_H"):
        fs.offsets(np.array([0.5, 1.0]))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_freed_lambda_min_certified_and_contains_samples(derived_robot, name):
    """eigen_range's lower end on ur5 and panda: certified to 1 % through the light joints, with 10^5
    random configurations above its lower end and its attained end a value at a configuration."""
    dyn = derived_robot(name)[1]
    mm = C.MassMatrixBoxes.build(dyn)
    floor = C.inertia_floor(dyn.robot.model)
    from rled.controllers import articulated as Ar

    r = Ar.freed_lambda_min(dyn.robot, mm.batch, mm.joints, mm.domain.lo, mm.domain.hi, 0.01, 200_000, floor)
    assert r is not None and r.certified and r.gap <= 0.01
    rng = np.random.default_rng(12)
    xs = rng.uniform(mm.domain.lo, mm.domain.hi, (100_000, mm.domain.lo.size))
    ev = np.linalg.eigvalsh(mm.batch.point(xs))[:, 0]
    assert r.lower <= ev.min() and r.upper <= ev.min() + 1e-6
    at = np.linalg.eigvalsh(mm.batch.point(r.argbest[None]))[0, 0]
    assert at <= r.upper + 1e-12 and r.lower > floor


@pytest.mark.slow
def test_freed_subtree_lemma_on_random_robots():
    """ur5's chain with random link inertias and rotor inertias: wherever the lemma proves a level on a
    box of the light joints, Pinocchio's CRBA at 10^4 configurations (light coordinates in the box, the
    heavy ones anywhere, box corners included) has lambda_min >= that level; above their minimum it refuses."""
    import dataclasses

    import pinocchio as pin

    from rled.controllers import articulated as Ar
    from rled.robot_models import load_robot, with_motors

    base = load_robot("ur5")
    rng = np.random.default_rng(21)
    proved_some = 0
    for trial in range(3):
        model = pin.Model(base.model)
        for b in range(1, model.njoints):
            I = model.inertias[b]
            if I.mass > 0:
                lever = np.asarray(I.lever) + rng.normal(0, 0.03, 3)
                model.inertias[b] = pin.Inertia(I.mass * rng.uniform(0.5, 2.0), lever, np.asarray(I.inertia))
        J = np.concatenate([rng.uniform(0.3, 1.5, 3), rng.uniform(0.02, 0.3, 3)])
        acts = base.actuators.replace(J=J)
        robot = dataclasses.replace(base, model=with_motors(model, acts), actuators=acts)
        fs = Ar.FreedSubtree.build(robot, 3)
        data = robot.model.createData()
        lo_q, hi_q = robot.position_limits()
        c = np.asarray(fs.coords)
        for w in (0.05, 0.3, 1.5):
            centre = rng.uniform(fs.lo, fs.hi)
            a, b = np.maximum(centre - w / 2, fs.lo), np.minimum(centre + w / 2, fs.hi)
            qs = rng.uniform(lo_q, hi_q, (10_000, robot.n))
            qs[:, c] = rng.uniform(a, b, (10_000, c.size))
            corners = (rng.uniform(size=(64, c.size)) < 0.5).astype(float)
            qs[:64, c] = a + corners * (b - a)
            lam = min(np.linalg.eigvalsh(pin.crba(robot.model, data, qq), UPLO="U")[0] for qq in qs)
            levels = np.array([lam * (1 - f) for f in (0.2, 0.05, 0.01, 0.003)] + [lam + 1e-9, lam * 1.01])
            levels = levels[levels < fs.a_heavy]
            ok = fs.proves(a[None], b[None], levels)[0]
            assert np.all(levels[ok] <= lam), (trial, w, levels[ok], lam)
            assert not ok[levels > lam].any()
            proved_some += int(ok.any())
    assert proved_some >= 3


# ---------------------------------------------------------------------------------------------
# The folded leaf (controllers.articulated.folded_lambda_max): the upper end with one joint fewer
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["ur5", pytest.param("panda", marks=pytest.mark.slow)])
def test_folded_leaf_parameters_give_the_heavy_block_exactly(name):
    """With weight 1 the parent's folded parameters at the leaf's angle make the CRBA of the robot
    without the leaf equal to M's block of the other joints (Pinocchio's CRBA as the oracle)."""
    import pinocchio as pin

    from rled.robot_models import composite, load_robot, spatial

    robot = load_robot(name)
    model, n = robot.model, robot.n
    joints = spatial.joint_infos(model)
    q = ca.SX.sym("q", n)
    tr = spatial.joint_transforms(joints, q)
    params = spatial.model_standard_parameters(model)
    folded = ca.Function("pf", [q], [composite.folded_leaf(joints, tr, params, joints[-1].index)])
    rng = np.random.default_rng(6)
    data = model.createData()
    for _ in range(5):
        qq = rng.uniform(-3, 3, n)
        p2 = params[: 10 * (n - 1)].copy()
        p2[10 * (n - 2) :] = np.asarray(folded(qq)).ravel()
        M_t = ca.Function("Mt", [q], [composite.crba(joints[:-1], tr, p2, np.asarray(model.armature)[:-1])])
        M = pin.crba(model, data, qq)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.allclose(np.asarray(M_t(qq)), M[: n - 1, : n - 1], atol=1e-12)
    with pytest.raises(ValueError, match="no children"):
        composite.folded_leaf(joints, tr, params, joints[-2].index)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_folded_leaf_bound_holds_pointwise(derived_robot, name):
    """lambda_max(M(q)) <= max(lambda_max(M~(q_H)), J_n + (1 + 1/eps) D_nn) at 20,000 random q, and the
    fold is tight: the largest sampled lambda_max(M~) within 0.5 % of the largest lambda_max(M)."""
    from rled.controllers import articulated as Ar

    dyn = derived_robot(name)[1]
    lo, hi = dyn.robot.position_limits()
    rng = np.random.default_rng(9)
    qs = rng.uniform(lo, hi, (20_000, dyn.n))
    lam = np.linalg.eigvalsh(sampling.evaluate_batch(dyn.M, qs))[:, -1]
    fold = Ar.FoldedLeaf.build(dyn.robot, 1.004 * lam.max())
    assert fold is not None and fold.leaf == dyn.n - 1 and fold.leaf not in fold.coords
    folded = np.linalg.eigvalsh(fold.M_folded.point(qs[:, list(fold.coords)]))[:, -1]
    assert np.all(lam <= np.maximum(folded, fold.second) + 1e-12)
    assert folded.max() <= 1.005 * lam.max()  # the fold costs little at the top (M~ covers every q_n)
    # a target below the leaf's own inertia J_n + D_nn cannot be met: no fold
    assert Ar.FoldedLeaf.build(dyn.robot, float(dyn.robot.model.armature[-1])) is None


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_shoulder_relaxation_bounds_the_folded_matrix_and_is_tight(derived_robot, name):
    """lambda_max(M~(q)) <= widen(lambda_max(N(q_L))) at 20,000 random q of the folded robot (N does not
    depend on the first two joints), equality up to round-off when the second joint is set to the
    angle N's top eigenvector names, and no relaxation for the two-link arm (parallel axes)."""
    from rled.controllers import articulated as Ar

    dyn = derived_robot(name)[1]
    lo, hi = dyn.robot.position_limits()
    fold = Ar.FoldedLeaf.build(dyn.robot, 1.01 * 5.8)
    assert fold is not None
    sh = Ar.ShoulderRelaxation.build(dyn.robot, fold.rest, fold.rest_params, fold.rest_armature)
    assert sh is not None and sh.shoulder == 1 and 1 not in sh.coords and 0 not in sh.coords
    assert sh.extra < 1e-15 and sh.eta <= 1e-9
    rng = np.random.default_rng(19)
    qs = rng.uniform(lo, hi, (20_000, dyn.n))
    top_folded = np.linalg.eigvalsh(fold.M_folded.point(qs[:, list(fold.coords)]))[:, -1]
    N = sh.N.point(qs[:, list(sh.coords)])
    top_N = np.linalg.eigvalsh(N)[:, -1]
    assert np.all(top_folded <= np.array([sh.widen(v) for v in top_N]) + 1e-12)
    at = qs.copy()
    at[:, sh.shoulder] = sh.shoulder_angle(np.linalg.eigh(N)[1][:, :2, -1], lo[sh.shoulder], hi[sh.shoulder])
    again = np.linalg.eigvalsh(fold.M_folded.point(at[:, list(fold.coords)]))[:, -1]
    assert np.max(np.abs(again - top_N)) < 1e-9 * top_N.max()
    two = derived_robot("two_link_benchmark")[1]
    specs = spatial.joint_infos(two.robot.model)
    params = spatial.model_standard_parameters(two.robot.model)
    assert Ar.ShoulderRelaxation.build(two.robot, specs, params, np.asarray(two.robot.model.armature)) is None


@pytest.mark.slow
def test_roll_relaxation_bounds_the_shoulders_matrix_and_is_tight_on_panda(derived_robot):
    """Panda's upper-arm roll: lambda_max(N(q)) <= widen(lambda_max(N3(q_L'))) at 20,000 random q (N3
    does not depend on q3), with the sup of N3 within 0.6 % of the sampled sup of M; ur5's elbow
    (parallel to its shoulder axis) gets no roll relaxation."""
    from rled.controllers import articulated as Ar

    dyn = derived_robot("panda")[1]
    lo, hi = dyn.robot.position_limits()
    fold = Ar.FoldedLeaf.build(dyn.robot, 5.7)
    sh = Ar.ShoulderRelaxation.build(dyn.robot, fold.rest, fold.rest_params, fold.rest_armature)
    roll = Ar.RollRelaxation.build(dyn.robot, sh)
    assert roll is not None and roll.roll == 2 and 2 not in roll.coords and roll.extra < 1e-15
    assert 1.0 <= roll.factor < 1 + 1e-8
    rng = np.random.default_rng(23)
    qs = rng.uniform(lo, hi, (20_000, dyn.n))
    top_N = np.linalg.eigvalsh(sh.N.point(qs[:, list(sh.coords)]))[:, -1]
    top_N3 = np.linalg.eigvalsh(roll.N.point(qs[:, list(roll.coords)]))[:, -1]
    assert np.all(top_N <= np.array([roll.widen(v) for v in top_N3]) + 1e-12)
    top_M = np.linalg.eigvalsh(sampling.evaluate_batch(dyn.M, qs))[:, -1]
    assert top_M.max() <= top_N3.max() <= 1.006 * top_M.max()
    ur5 = derived_robot("ur5")[1]
    f5 = Ar.FoldedLeaf.build(ur5.robot, 5.8)
    s5 = Ar.ShoulderRelaxation.build(ur5.robot, f5.rest, f5.rest_params, f5.rest_armature)
    assert Ar.RollRelaxation.build(ur5.robot, s5) is None


@pytest.mark.slow
def test_generalised_eigenvalue_range_of_ur5_is_certified_and_contains_samples(derived_robot):
    """eigen_range with a metric (the pencil (M, K_N Gamma)) on ur5: both ends certified to 1 % through
    the freed subtree, the fold and the shoulder relaxation, with 10^5 random configurations' values
    of K^-1/2 M K^-1/2 inside and both attained ends values at configurations."""
    dyn = derived_robot("ur5")[1]
    mm = C.MassMatrixBoxes.build(dyn)
    floor = C.inertia_floor(dyn.robot.model)
    J = np.asarray(dyn.robot.model.armature, float)
    r = C.eigen_range(mm, name="S", gap=0.01, budget=200_000, lambda_min_floor=floor / _PENCIL.max(), metric=_PENCIL)
    assert r.certified and r.lambda_min.gap <= 0.01 and r.lambda_max.gap <= 0.01
    rng = np.random.default_rng(17)
    xs = rng.uniform(mm.domain.lo, mm.domain.hi, (100_000, mm.domain.lo.size))
    ev = _pencil_eigvalsh(mm.batch.point(xs), _PENCIL)
    assert r.lambda_min.lower <= ev[:, 0].min() and ev[:, -1].max() <= r.lambda_max.upper
    assert r.lambda_min.upper <= ev[:, 0].min() + 1e-7 and r.lambda_max.lower >= ev[:, -1].max() - 1e-6
    for end, col in ((r.lambda_min, 0), (r.lambda_max, -1)):
        at = _pencil_eigvalsh(mm.batch.point(end.argbest[None]), _PENCIL)[0, col]
        assert end.lower - 1e-12 <= at <= end.upper + 1e-12
    assert r.lambda_min.lower >= np.min(J / _PENCIL) - 1e-15


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_folded_lambda_max_certified_and_contains_samples(derived_robot, name):
    """The upper end through the fold and the shoulder (and on panda the upper-arm roll): certified
    to 1 %, with 10^5 random configurations below it and its attained end a value at a configuration."""
    dyn = derived_robot(name)[1]
    mm = C.MassMatrixBoxes.build(dyn)
    from rled.controllers import articulated as Ar

    r = Ar.folded_lambda_max(dyn.robot, mm.batch, mm.joints, mm.domain.lo, mm.domain.hi, 0.01, 200_000)
    assert r is not None and r.certified and r.gap <= 0.01
    rng = np.random.default_rng(13)
    xs = rng.uniform(mm.domain.lo, mm.domain.hi, (100_000, mm.domain.lo.size))
    ev = np.linalg.eigvalsh(mm.batch.point(xs))[:, -1]
    assert ev.max() <= r.upper and r.lower >= ev.max() - 1e-6
    assert np.linalg.eigvalsh(mm.batch.point(r.argbest[None]))[0, -1] >= r.lower - 1e-12
