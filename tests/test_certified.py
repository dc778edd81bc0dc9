"""Certified verification: interval enclosures, branch-and-bound and the certified P/Q checks,
against dense point evaluations, mpmath at 50 digits, closed forms and NumPy eigenvalues."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import mpmath
import numpy as np
import pinocchio as pin
import pytest
from support import random_boxes

from rled import robot_models
from rled.controllers import Gains, sampling
from rled.controllers import branch_bound as bb
from rled.controllers import certified as C
from rled.controllers import lyapunov as ly
from rled.controllers.certification import coriolis_difference
from rled.controllers.intervals import IntervalFunction, UnsupportedOperation, compile_arb, lower, upper
from rled.controllers.reference import paper_reference

POINTS = 100_000


@pytest.fixture(scope="module")
def two_link(derived_robot):
    return derived_robot("two_link_benchmark")[1]


@pytest.fixture(scope="module")
def ur5(derived_robot):
    return derived_robot("ur5")[1]


def _check_sound(fn: ca.Function, rng, boxes):
    F = IntervalFunction(fn)
    mapped = F._numeric.map(POINTS)
    for lo, hi in boxes:
        enc = F.enclose(lo, hi)
        X = lo[:, None] + (hi - lo)[:, None] * rng.uniform(0, 1, (lo.size, POINTS))
        Y = np.asarray(mapped(X))
        assert np.all(enc.lower[:, None] <= Y) and np.all(Y <= enc.upper[:, None]), (lo, hi)
        k = lo.size
        for bits in range(min(2**k, 64)):  # the corners (all of them up to 6 coordinates)
            corner = np.where([(bits >> j) & 1 for j in range(k)], hi, lo)
            assert np.all(enc.contains(F.numeric(corner))), corner


@pytest.mark.slow
def test_soundness_mass_matrix_ur5(ur5):
    q = ca.SX.sym("q", ur5.n)
    _check_sound(
        ca.Function("M", [q], [ur5.M(q)]), np.random.default_rng(0), random_boxes(np.random.default_rng(1), ur5.n)
    )


def test_soundness_coriolis_regressor_reference(two_link):
    rng = np.random.default_rng(2)
    q, dqd = ca.SX.sym("q", 2), ca.SX.sym("dqd", 2)
    Bd = coriolis_difference(two_link)
    _check_sound(ca.Function("Bd", [q, dqd], [Bd(q, dqd)]), rng, random_boxes(rng, 4))
    v, a = ca.SX.sym("v", 2), ca.SX.sym("a", 2)
    reg = two_link.regressor
    _check_sound(ca.Function("Phi", [q, v, a], [reg.Phi(q, v, a)]), rng, random_boxes(rng, 6))
    j = ca.SX.sym("j", 2)
    _check_sound(
        ca.Function("Phi_dot", [q, v, a, dqd, j], [reg.Phi_dot(q, v, a, dqd, j)]),
        rng,
        random_boxes(rng, 10, (1e-3, 0.1, 0.5)),
    )
    t = ca.SX.sym("t")
    ref = paper_reference(2)
    _check_sound(
        ca.Function("ref", [t], list(ref.function(t))),
        rng,
        [(np.array([a]), np.array([b])) for a, b in ((0, 10), (2.49, 2.51), (0, 1e-3))],
    )


def test_cancellation_enclosed():
    """Rump's expression: double evaluation is wrong by ~1e21; mpmath at 50 digits gives the value."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    e = 333.75 * y**6 + x**2 * (11 * x**2 * y**2 - y**6 - 121 * y**4 - 2) + 5.5 * y**8 + x / (2 * y)
    f = ca.Function("rump", [x, y], [e])
    mpmath.mp.dps = 50
    X, Y = mpmath.mpf(77617), mpmath.mpf(33096)
    exact = 333.75 * Y**6 + X**2 * (11 * X**2 * Y**2 - Y**6 - 121 * Y**4 - 2) + 5.5 * Y**8 + X / (2 * Y)
    F = IntervalFunction(f)
    enc = F.enclose(np.array([77617.0, 33096.0]), np.array([77617.0, 33096.0]))
    assert enc.lower[0] <= float(exact) <= enc.upper[0]
    assert abs(float(f(77617.0, 33096.0)) - float(exact)) > 1.0  # the double evaluation is off
    # (1 + x) - 1 at x = 1e-17: double gives 0, below the exact 1e-17; the enclosure holds 1e-17
    g = ca.Function("g", [x], [(1 + x) - 1])
    enc = IntervalFunction(g).enclose(np.array([1e-17]), np.array([1e-17]))
    assert (1.0 + 1e-17) - 1.0 == 0.0 and enc.lower[0] <= 1e-17 <= enc.upper[0]
    mpmath.mp.dps = 15


def test_unsupported_operation_named():
    x = ca.SX.sym("x")
    with pytest.raises(UnsupportedOperation, match="OP_ERF"):
        compile_arb(ca.Function("h", [x], [ca.erf(x)]))


def test_centred_form_quadratic():
    """With the centred form the overestimation of the range shrinks quadratically: about 100x per
    10x narrower box (the natural extension alone: about 10x)."""
    x = ca.SX.sym("x")
    fn = ca.Function("f", [x], [x * ca.cos(x) - ca.sin(x) * x * x / 2])
    F, N = IntervalFunction(fn), IntervalFunction(fn, centred=False)
    c = 0.7
    excess, natural = [], []
    for w in (1e-2, 1e-3):
        grid = np.linspace(c - w, c + w, 20001)
        vals = grid * np.cos(grid) - np.sin(grid) * grid**2 / 2
        true = vals.max() - vals.min()
        excess.append(F.enclose(np.array([c - w]), np.array([c + w])).width[0] - true)
        natural.append(N.enclose(np.array([c - w]), np.array([c + w])).width[0] - true)
    assert excess[0] / excess[1] > 50
    assert natural[0] / natural[1] < 20


# --- certified eigenvalues: the two-link arm against the closed form ----------------------------


def _two_link_closed_form(two_link):
    """M(q2) = [[a + 2 b cos q2, c + b cos q2], [c + b cos q2, d]] from Pinocchio's crba at two points."""
    model = pin.Model(two_link.robot.model)
    data = model.createData()
    M0 = pin.crba(model, data, np.array([0.0, 0.0]))
    M90 = pin.crba(model, data, np.array([0.0, math.pi / 2]))
    b = 0.5 * (M0[0, 0] - M90[0, 0])
    a, c, d = M90[0, 0], M90[0, 1], M90[1, 1]
    cos = np.linspace(-1.0, 1.0, 2_000_001)
    m11, m12 = a + 2 * b * cos, c + b * cos
    return m11, m12, d


def _eig2(m11, m12, m22):
    tr, det = m11 + m22, m11 * m22 - m12**2
    root = np.sqrt(tr**2 / 4 - det)
    return tr / 2 - root, tr / 2 + root


def test_two_link_eigenvalue_range_closed_form(two_link):
    m11, m12, d = _two_link_closed_form(two_link)
    lmin, lmax = _eig2(m11, m12, d)
    mm = C.MassMatrixBoxes.build(two_link)
    assert mm.joints == (1,)
    for gap in (1e-2, 1e-4):
        r = C.eigen_range(mm, gap=gap, budget=5000)
        assert r.certified
        assert r.lambda_min.lower <= lmin.min() + 1e-9 and lmin.min() - 1e-9 <= r.lambda_min.upper
        assert r.lambda_max.lower - 1e-9 <= lmax.max() <= r.lambda_max.upper + 1e-9
        assert (r.lambda_min.upper - r.lambda_min.lower) <= gap * abs(r.lambda_min.upper) * (1 + 1e-12)
        assert (r.lambda_max.upper - r.lambda_max.lower) <= gap * abs(r.lambda_max.upper) * (1 + 1e-12)
    # generalised eigenvalues of (M, K_N Gamma): those of K^-1/2 M K^-1/2
    K = two_link.robot.actuators.KN * 15.0
    smin, smax = _eig2(m11 / K[0], m12 / math.sqrt(K[0] * K[1]), d / K[1])
    S = C.eigen_range(mm, lambda A: C.generalised(A, K), "S", 1e-3, 5000, tag=("S", K.tobytes()))
    assert S.lambda_min.lower <= smin.min() <= S.lambda_min.upper + 1e-12
    assert S.lambda_max.lower - 1e-12 <= smax.max() <= S.lambda_max.upper
    # the same range as the pencil (M, K) on batches of boxes: M - t K > 0, no rounded K^-1/2
    for gap in (1e-3, 1e-6):
        P = C.eigen_range(mm, name="S", gap=gap, budget=20_000, metric=K)
        assert P.certified
        assert P.lambda_min.lower <= smin.min() <= P.lambda_min.upper + 1e-12
        assert P.lambda_max.lower - 1e-12 <= smax.max() <= P.lambda_max.upper
        assert P.lambda_max.gap <= gap and P.lambda_min.gap <= gap


@pytest.mark.slow
def test_positivity_reduction_and_gamma_min(two_link):
    """gamma_min = sqrt(kappa + sup lambda_max(S)) against bisection on NumPy eigenvalues of P, Q."""
    g = Gains.paper()
    KN = two_link.robot.actuators.KN
    pos = C.certified_positivity(two_link, KN, g.Gamma, g.gamma, g.kappa, gap=1e-6, budget=5000)
    m11, m12, d = _two_link_closed_form(two_link)
    K = KN * g.Gamma
    _, smax = _eig2(m11 / K[0], m12 / math.sqrt(K[0] * K[1]), d / K[1])
    closed = math.sqrt(g.kappa + smax.max())
    assert pos.gamma_min[0] <= closed <= pos.gamma_min[1]
    M0 = np.array(two_link.M(np.zeros(2)))  # lambda_max(S) peaks at q2 = 0 (cos q2 = 1)
    for gam, expect in ((closed * (1 + 1e-6), True), (closed * (1 - 1e-6), False)):
        Q = ly.matrix_Q(M0, KN, g.Gamma, gam, g.kappa)
        assert (np.linalg.eigvalsh(Q).min() > 0) == expect
    assert pos.P_definite.holds and pos.Q_definite.holds
    # lambda_p, lambda_q enclose a dense NumPy evaluation
    qs = np.stack([np.zeros(4001), np.linspace(-np.pi, np.pi, 4001)], axis=1)
    Ms = sampling.evaluate_batch(two_link.M, qs)
    lp = np.linalg.eigvalsh(ly.matrix_P(Ms, KN, g.Gamma, g.gamma, g.kappa))[:, 0].min()
    lq = np.linalg.eigvalsh(ly.matrix_Q(Ms, KN, g.Gamma, g.gamma, g.kappa))[:, 0].min() / g.gamma
    assert pos.lambda_p.lower <= lp <= pos.lambda_p.upper + 1e-9
    assert pos.lambda_q.lower <= lq <= pos.lambda_q.upper + 1e-9


def test_cholesky_cross_check_small_boxes(two_link):
    """On small boxes the Weyl/corner lower bound of lambda_min(Q) agrees with a direct interval
    Cholesky test: Q(X) - l I passes Cholesky for l just below the bound."""
    g = Gains.paper()
    KN = two_link.robot.actuators.KN
    mm = C.MassMatrixBoxes.build(two_link)
    for c in (-2.0, 0.0, 1.3):
        lo, hi = np.array([c - 1e-3]), np.array([c + 1e-3])
        Qb = C.Q_balls(mm.box(lo, hi), KN * g.Gamma, g.gamma, g.kappa)
        low = mm.function.eig_bounds(lo, hi, lambda A: C.Q_balls(A, KN * g.Gamma, g.gamma, g.kappa), "Qx")[0]
        shifted = [[v - (C.arb(low * 0.98) if i == j else 0) for j, v in enumerate(row)] for i, row in enumerate(Qb)]
        assert C.cholesky_positive(shifted)
        too_far = [
            [v - (C.arb(low * 1.05 + 1e-3) if i == j else 0) for j, v in enumerate(row)] for i, row in enumerate(Qb)
        ]
        assert not C.cholesky_positive(too_far)
        # and Gershgorin of the point matrix at the centre: a lower bound the certified one cannot beat by much
        Q = ly.matrix_Q(np.array(two_link.M(np.array([0.0, c]))), KN, g.Gamma, g.gamma, g.kappa)
        assert low <= np.linalg.eigvalsh(Q).min()


# --- a planted failure that sampling misses ----------------------------------------------------


@pytest.mark.slow
def test_planted_failure_on_a_narrow_box():
    """Link 2's centre of mass moved sideways, so lambda_max(S(q2)) peaks between two grid points of the
    sampled check; gamma chosen so that Q is indefinite only for |q2 - q2*| < 5e-4 (width 1e-3 rad)."""
    robot = robot_models.load_robot("two_link_benchmark")
    model = pin.Model(robot.model)
    inertia = model.inertias[2]
    h = 2 * math.pi / 720  # the sampled check's grid step over [-pi, pi] with 721 points
    cx = inertia.lever[0]
    cy = -cx * math.tan(h / 2)  # D12 ~ cos(q2 + phi) with phi = -h/2: the peak at q2* = h/2
    model.inertias[2] = pin.Inertia(inertia.mass, np.array([cx, cy, 0.0]), inertia.inertia)
    dyn = robot_models.derive(dataclasses.replace(robot, model=model))
    g = Gains.paper()
    KN = dyn.robot.actuators.KN
    K = KN * g.Gamma

    def s_max(q2):
        M = np.array(dyn.M(np.array([0.0, q2])))
        return np.linalg.eigvalsh(M / np.sqrt(np.outer(K, K))).max()

    grid = np.linspace(h / 2 - 0.01, h / 2 + 0.01, 20001)
    values = np.array([s_max(x) for x in grid])
    q_star = grid[values.argmax()]
    assert abs(q_star - h / 2) < 2e-3
    edge = max(s_max(q_star - 5e-4), s_max(q_star + 5e-4))
    gamma = math.sqrt(g.kappa + edge)
    # sampled: the 721-point grid over q2 says Q > 0
    ws = sampling.sample_workspace(dyn, dyn.M, 721)
    sampled = ly.positivity(ws, sampling.mass_matrices(dyn, ws), KN, g.Gamma, gamma, g.kappa)
    assert sampled.Q_positive_definite
    # certified: refuted, with a box and a point where Q is indefinite
    pos = C.certified_positivity(dyn, KN, g.Gamma, gamma, g.kappa, gap=1e-2, budget=4000)
    dec = pos.Q_definite
    assert dec.holds is False and dec.point is not None and dec.box is not None
    x = float(dec.point[0])
    assert dec.box.lo[0] <= x <= dec.box.hi[0] and abs(x - q_star) < 6e-4
    Q = ly.matrix_Q(np.array(dyn.M(np.array([0.0, x]))), KN, g.Gamma, gamma, g.kappa)
    assert np.linalg.eigvalsh(Q).min() < 0  # NumPy agrees: a genuine failure


# --- branch-and-bound ---------------------------------------------------------------------------


def test_budget_exhaustion_is_not_certified():
    """inf of sin(20 x) + x^2 on [-3, 3] with a 3-box budget: reported with its gap, not certified."""
    x = ca.SX.sym("x")
    F = IntervalFunction(ca.Function("f", [x], [ca.sin(20 * x) + x**2]))
    bound = lambda a, b: lower(F.balls(a, b)[0])
    probe = lambda p: upper(F.point_balls(p)[0])
    r = bb.extremum("inf", bound, probe, np.array([-3.0]), np.array([3.0]), gap=1e-3, budget=3)
    assert not r.certified and r.gap > 1e-3 and r.boxes <= 3
    full = bb.extremum("inf", bound, probe, np.array([-3.0]), np.array([3.0]), gap=1e-3, budget=20000)
    xs = np.linspace(-3, 3, 2_000_001)
    dense = (np.sin(20 * xs) + xs**2).min()
    assert full.certified and full.lower <= dense <= full.upper + 1e-9
    assert r.lower <= full.lower  # the partial enclosure is still sound


@pytest.mark.slow
def test_cli_certify_json(tmp_path):
    script = Path(sys.executable).parent / "rled"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "studies.cli"]
    out = subprocess.run(
        cmd + ["verify", "--json", "--samples", "61", "--certify", "--budget", "60"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    cert = data["certified"]
    lp = cert["positivity"]["lambda_p"]
    assert set(lp) >= {"lower", "upper", "gap", "boxes", "certified"}
    assert lp["lower"] <= data["lambda_p"] + 1e-9  # the sampled value cannot be below the certified lower end
    for key in ("sup_norm_B_d", "vartheta", "rho", "varrho", "sup_norm_dqd"):
        e = cert["bounds"][key]
        assert e["upper"] >= data[key] - 1e-9, key  # a sampled supremum is a lower bound
    assert set(cert["conditions"]) == {"13", "19", "25"}
    for c in cert["conditions"].values():
        assert c["inside"] is False and c["level"] == 0.0  # the paper's gains admit no initial state


# --- design mode --------------------------------------------------------------------------------


def test_initial_data_matches_the_law(two_link):
    """L_a(0), V(0), V(0) of (40) from InitialData (closed form in the gains) against verify(), which
    steps the full law at t = 0, for the paper's gains and for other gains."""
    from rled.studies.jobs.verify import initial_data, verify
    from rled.studies.scenario.model import default_scenario

    scenario = default_scenario(two_link.robot)
    for gains in (scenario.gains, scenario.gains.replace(kappa=2.0, gamma=5.0, Gamma=np.array([3.0, 4.0]), sigma=0.7)):
        rep = verify(two_link, gains, samples=31, time_samples=11, scenario=scenario)
        data = initial_data(two_link, scenario.gains, scenario, rep.actuator.zeta2)
        vals = data.values(two_link.robot.actuators.KN, gains.Gamma, gains.gamma, gains.kappa, gains.sigma)
        assert vals["13"] == pytest.approx(rep.initial.L_a0, rel=1e-10)
        assert vals["19"] == pytest.approx(rep.initial.V0, rel=1e-10)
        assert vals["25"] == pytest.approx(rep.initial.V0_simplified, rel=1e-10)


def test_admissible_level_closed_form():
    """level = lambda_p m^2 / (8 vartheta^2): at V(0) just below it the condition holds, just above it fails."""
    args = dict(gamma=50.0, lambda_q=7.0, lambda_p=6.0, sup_B_d=12.0, vartheta=8.0, sup_dqd=1.6, mu=100.0)
    lv = C.admissible_level("19", value=1.0, **args)
    m = 50 * 7 - 36 - 100 - 2 * 8 * 1.6
    assert lv.margin == pytest.approx(m, rel=1e-12) and lv.level == pytest.approx(6 * m**2 / (8 * 64), rel=1e-12)
    for V, holds in ((lv.level * (1 - 1e-6), True), (lv.level * (1 + 1e-6), False)):
        rhs = 36 + 100 + 2 * 8 * (1.6 + math.sqrt(2 * V / 6))
        assert (350 > rhs) == holds
    assert C.admissible_level("13", value=1.0, **dict(args, gamma=1.0)).level == 0.0  # no initial state


def test_each_condition_is_certified_by_the_enclosures_it_uses():
    """rho and varrho enter mu_1 of (25) only: when they miss their gap, (13) and (19) stay
    certified and (25) does not; the levels are the same numbers either way (sound outer ends)."""

    def enclosure(lo: float, hi: float, certified: bool = True, sense: str = "sup") -> bb.Extremum:
        return bb.Extremum(sense, lo, hi, (hi - lo) / hi, 0.01, 1, certified, np.zeros(1), None)

    bounds = C.CertifiedBounds(
        horizon=10.0,
        sup_norm_dqd=enclosure(1.0, 1.005),
        sup_norm_B_d=enclosure(2.0, 2.01),
        vartheta=enclosure(3.0, 3.01),
        rho=enclosure(4.0, 9.0, certified=False),
        varrho=enclosure(5.0, 5.02),
    )
    positivity = SimpleNamespace(  # the fields levels_for reads
        gamma=50.0, lambda_p=enclosure(0.5, 0.501, sense="inf"), lambda_q=enclosure(40.0, 40.1, sense="inf")
    )
    values = {"13": 1.0, "19": 1.0, "25": 1.0}
    partial = C.levels_for(positivity, bounds, mu=2.0, mu1=3.0, values=values)
    assert [lv.certified for lv in partial] == [True, True, False]
    full = C.levels_for(positivity, dataclasses.replace(bounds, rho=enclosure(4.0, 4.01)), 2.0, 3.0, values)
    assert [lv.certified for lv in full] == [True, True, True]
    assert [lv.level for lv in full] == [lv.level for lv in partial]
    missing_b = C.levels_for(
        positivity, dataclasses.replace(bounds, sup_norm_B_d=enclosure(2.0, 3.0, False)), 2.0, 3.0, values
    )
    assert not any(lv.certified for lv in missing_b)


@pytest.mark.slow
def test_design_writes_a_gains_file_that_verify_accepts(tmp_path):
    script = Path(sys.executable).parent / "rled"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "studies.cli"]
    gains = tmp_path / "designed.json"
    out = subprocess.run(
        cmd
        + ["verify", "--design", "--design-iterations", "4", "--budget", "80", "--write-gains", str(gains), "--json"],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    g = data["gains"]
    assert g["gamma"] >= max(1.0, g["kappa"]) * (1 - 1e-12)
    from rled.studies.jobs.verify import load_gains

    loaded = load_gains(gains)
    assert loaded.gamma == pytest.approx(g["gamma"]) and loaded.kappa == pytest.approx(g["kappa"])
    # the certified levels are consistent with the certified enclosures they come from
    cert = data["certificate"]
    lq, lp = cert["positivity"]["lambda_q"]["lower"], cert["positivity"]["lambda_p"]["lower"]
    assert lp > 0 and lq > 0
    b = cert["bounds"]
    m13 = g["gamma"] * lq - 3 * b["sup_norm_B_d"]["upper"] - 2 * b["vartheta"]["upper"] * b["sup_norm_dqd"]["upper"]
    assert cert["conditions"]["13"]["margin"] == pytest.approx(m13, rel=1e-9, abs=1e-9)
    out = subprocess.run(
        cmd + ["verify", "--gains", str(gains), "--samples", "61", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr


@pytest.mark.slow
def test_corner_bound_sound_and_second_order(two_link):
    """The corner (second-order) bound of lambda_max(M) over a box holds against dense sampling and
    overestimates quadratically in the width (ratio > 30 per 10x), Weyl's only linearly."""
    mm = C.MassMatrixBoxes.build(two_link)
    bf = mm.function
    c = 0.9
    excess, weyl = [], []
    for w in (1e-1, 1e-2):
        lo, hi = np.array([c - w]), np.array([c + w])
        grid = np.linspace(c - w, c + w, 4001)
        top = max(np.linalg.eigvalsh(np.array(two_link.M(np.array([0.0, g])))).max() for g in grid)
        corners, r2, _ = bf._corners(lo, hi, lambda A: A)
        bound = max(C.eig_range_family(M)[3] for M in corners) + r2
        assert bound >= top
        excess.append(bound - top)
        weyl.append(C.eig_range_family(mm.box(lo, hi))[3] - top)
    assert excess[0] / excess[1] > 30 and weyl[0] / weyl[1] < 20


@pytest.mark.slow
def test_cli_rejects_bad_gap_and_budget():
    script = Path(sys.executable).parent / "rled"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "studies.cli"]
    for extra, message in ((["--gap", "0"], "--gap"), (["--budget", "0"], "--budget")):
        out = subprocess.run(cmd + ["verify", "--certify", *extra], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and message in out.stderr, out.stderr


def test_soundness_vartheta_and_rates(two_link):
    """The other functions the certified bounds use: D_dot - B (vartheta) and d(phi_i)/dq (varrho)."""
    from rled.controllers.certification import regressor_rates

    rng = np.random.default_rng(5)
    q, v, a = ca.SX.sym("q", 2), ca.SX.sym("v", 2), ca.SX.sym("a", 2)
    _check_sound(ca.Function("DdotB", [q, v], [two_link.D_dot(q, v) - two_link.B(q, v)]), rng, random_boxes(rng, 4))
    rates = regressor_rates(two_link)
    _check_sound(ca.Function("rates", [q, v, a], [rates(q, v, a)]), rng, random_boxes(rng, 6, (1e-3, 0.1, 1.0)))
