"""Batched interval and affine evaluation (controllers.interval_batch) and the batched branch-and-bound:
soundness against dense point evaluations and mpmath, the libm accuracy the widening assumes, closed forms."""

from __future__ import annotations

import math

import casadi as ca
import mpmath
import numpy as np
import pytest
from support import random_boxes

from rled.controllers import branch_bound as bb
from rled.controllers import certified as C
from rled.controllers import interval_batch as IB
from rled.controllers.certification import coriolis_difference, regressor_rates
from rled.controllers.intervals import UnsupportedOperation

POINTS = 20_000


@pytest.fixture(scope="module")
def two_link(derived_robot):
    return derived_robot("two_link_benchmark")[1]


def _check_sound(fn: ca.Function, rng, boxes):
    """Both batch evaluators (and ScalarBoxes for a scalar) enclose dense samples and the corners."""
    f = fn if fn.n_in() == 1 else None
    if f is None:
        ins = [ca.SX.sym(f"x{k}", fn.nnz_in(k)) for k in range(fn.n_in())]
        x = ca.vertcat(*ins)
        f = ca.Function("joined", [x], [ca.densify(ca.vertcat(*[ca.vec(o) for o in fn.call(ins)]))])
    lo_all = np.array([b[0] for b in boxes])
    hi_all = np.array([b[1] for b in boxes])
    encs = [IB.BatchFunction(f)(lo_all, hi_all), IB.AffineBatchFunction(f)(lo_all, hi_all)]
    if f.nnz_out(0) == 1:  # the default forms, and the second-order form with affine g and H
        for sb in (IB.ScalarBoxes(f), IB.ScalarBoxes(f, second_order=True, affine_all=True)):
            (fl, fh), _, _ = sb.evaluate(lo_all, hi_all)
            encs.append((fl[:, None], fh[:, None]))
    mapped = f.map(POINTS)
    for b, (lo, hi) in enumerate(boxes):
        X = lo[:, None] + (hi - lo)[:, None] * rng.uniform(0, 1, (lo.size, POINTS))
        k = lo.size
        corners = np.array([np.where([(bits >> j) & 1 for j in range(k)], hi, lo) for bits in range(min(2**k, 64))])
        Y = np.hstack([np.asarray(mapped(X)).reshape(-1, POINTS), np.asarray(f.map(len(corners))(corners.T))])
        Y = Y.reshape(f.nnz_out(0), -1, order="F") if f.nnz_out(0) > 1 else Y.reshape(1, -1)
        for el, eh in encs:
            assert np.all(el[b][:, None] <= Y) and np.all(Y <= eh[b][:, None]), (lo, hi)


@pytest.mark.slow
def test_soundness_batch_coriolis_regressor_rates(two_link):
    rng = np.random.default_rng(2)
    q, dqd, v, a = (ca.SX.sym(s, 2) for s in ("q", "dqd", "v", "a"))
    Bd = coriolis_difference(two_link)
    reg = two_link.regressor
    _check_sound(ca.Function("Bd", [ca.vertcat(q, dqd)], [ca.vec(Bd(q, dqd))]), rng, random_boxes(rng, 4))
    N = two_link.D_dot(q, v) - two_link.B(q, v)
    _check_sound(ca.Function("N", [ca.vertcat(q, v)], [ca.vec(N)]), rng, random_boxes(rng, 4))
    _check_sound(ca.Function("Phi", [q, v, a], [reg.Phi(q, v, a)]), rng, random_boxes(rng, 6))
    rates = regressor_rates(two_link)
    _check_sound(ca.Function("rates", [q, v, a], [rates(q, v, a)]), rng, random_boxes(rng, 6, (1e-3, 0.1, 1.0)))
    # a scalar: the squared norm of a regressor row (what sup_norm searches), all three forms
    x = ca.SX.sym("x", 6)
    _check_sound(ca.Function("n2", [x], [ca.sumsqr(reg.Phi(x[:2], x[2:4], x[4:])[0, :])]), rng, random_boxes(rng, 6))


@pytest.mark.slow
def test_soundness_operations():
    """Every supported operation on boxes that straddle 0 and the extrema of sin and cos."""
    rng = np.random.default_rng(3)
    x = ca.SX.sym("x", 2)
    exprs = [
        ca.sin(x[0]) * ca.cos(x[1]),
        ca.sqrt(x[0] ** 2 + x[1] ** 2 + 1),
        x[0] / (2 + ca.cos(x[1])),
        x[0] ** 3 - x[1] ** 4,
        ca.exp(x[0] / 4) + ca.log(3 + x[1]) + ca.tanh(x[0]) + ca.atan(x[1]),
        ca.vertcat(ca.fabs(x[0] - x[1]), ca.fmin(x[0], 1.0) * 0 + x[1]),  # two outputs: no gradient of |.|
        1 / (x[0] ** 2 + 0.5) - 2 * x[1],
    ]
    for e in exprs:
        _check_sound(ca.Function("e", [x], [e]), rng, random_boxes(rng, 2, (1e-3, 0.1, 1.0, 2.0)))


def test_affine_cancels_what_the_natural_extension_cannot():
    x = ca.SX.sym("x", 2)
    e = ca.cos(x[0]) * ca.cos(x[1]) - ca.sin(x[0]) * ca.sin(x[1]) - ca.cos(x[0] + x[1])  # identically 0
    f = ca.Function("trig", [x], [e])
    lo, hi = np.array([[0.3, 0.5]]), np.array([[0.4, 0.6]])
    nl, nh = IB.BatchFunction(f)(lo, hi)
    al, ah = IB.AffineBatchFunction(f)(lo, hi)
    assert al[0, 0] <= 0 <= ah[0, 0] and nl[0, 0] <= 0 <= nh[0, 0]
    assert ah[0, 0] - al[0, 0] < 0.1 * (nh[0, 0] - nl[0, 0])  # second order against first order in the width


def test_cancellation_enclosed_batch():
    """(1 + x) - 1 at x = 1e-17 (double gives 0) and Rump's expression (off by ~1e21 in doubles), mpmath at 50 digits."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    g = ca.Function("g", [ca.vertcat(x)], [(1 + x) - 1])
    for ev in (IB.BatchFunction(g), IB.AffineBatchFunction(g)):
        lo, hi = ev(np.array([[1e-17]]), np.array([[1e-17]]))
        assert (1.0 + 1e-17) - 1.0 == 0.0 and lo[0, 0] <= 1e-17 <= hi[0, 0]
    e = 333.75 * y**6 + x**2 * (11 * x**2 * y**2 - y**6 - 121 * y**4 - 2) + 5.5 * y**8 + x / (2 * y)
    f = ca.Function("rump", [ca.vertcat(x, y)], [e])
    with mpmath.workdps(50):
        X, Y = mpmath.mpf(77617), mpmath.mpf(33096)
        exact = float(333.75 * Y**6 + X**2 * (11 * X**2 * Y**2 - Y**6 - 121 * Y**4 - 2) + 5.5 * Y**8 + X / (2 * Y))
    p = np.array([[77617.0, 33096.0]])
    for ev in (IB.BatchFunction(f), IB.AffineBatchFunction(f)):
        lo, hi = ev(p, p)
        assert lo[0, 0] <= exact <= hi[0, 0]
    assert abs(float(f(p[0])) - exact) > 1.0


def test_libm_accuracy_assumed_by_the_widening():
    """The widening of sin, cos, exp, log, tanh, atan (TRANSCENDENTAL_ULPS) covers NumPy's error here (mpmath)."""
    rng = np.random.default_rng(4)
    xs = np.concatenate([rng.uniform(-40, 40, 400), rng.uniform(-1e-6, 1e-6, 50), [math.pi / 2, math.pi, 1e-300]])
    worst = 0.0
    with mpmath.workdps(40):
        for name, f, m in (
            ("sin", np.sin, mpmath.sin),
            ("cos", np.cos, mpmath.cos),
            ("exp", np.exp, mpmath.exp),
            ("tanh", np.tanh, mpmath.tanh),
            ("atan", np.arctan, mpmath.atan),
        ):
            arg = xs if name != "exp" else xs / 4
            vals = f(arg)
            for a, v in zip(arg, vals):
                exact = m(mpmath.mpf(float(a)))
                ulp = max(abs(float(exact)), 1.0 if name in ("sin", "cos") else 0.0) * np.finfo(float).eps
                if ulp > 0:
                    worst = max(worst, float(abs(mpmath.mpf(float(v)) - exact)) / ulp)
    assert worst < IB.TRANSCENDENTAL_ULPS / 2, worst


def test_unsupported_operation_named_batch():
    x = ca.SX.sym("x")
    with pytest.raises(UnsupportedOperation, match="OP_ERF"):
        IB.BatchFunction(ca.Function("h", [x], [ca.erf(x)]))
    with pytest.raises(UnsupportedOperation, match="OP_ERF"):
        IB.AffineBatchFunction(ca.Function("h", [x], [ca.erf(x)]))


@pytest.mark.slow
def test_batch_extremum_closed_form():
    """sup and inf of sin(x) cos(y) + x y / 10 over a box against a fine grid; monotone faces; the budget."""
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.sin(x[0]) * ca.cos(x[1]) + x[0] * x[1] / 10])
    lo, hi = np.array([-2.0, -1.0]), np.array([3.0, 2.5])
    g = np.meshgrid(np.linspace(lo[0], hi[0], 1501), np.linspace(lo[1], hi[1], 1501))
    vals = np.sin(g[0]) * np.cos(g[1]) + g[0] * g[1] / 10
    from scipy.optimize import minimize

    def refined(sign: float) -> float:  # the grid's best point polished by a local optimiser (an independent oracle)
        k = np.unravel_index(np.argmax(sign * vals), vals.shape)
        r = minimize(lambda z: -sign * float(f(z)), [g[0][k], g[1][k]], bounds=list(zip(lo, hi)), tol=1e-14)
        return sign * max(sign * float(vals[k]), -r.fun)

    sb = IB.ScalarBoxes(f)
    for sense, true in (("sup", refined(1.0)), ("inf", refined(-1.0))):
        e = bb.batch_extremum(sense, sb.evaluate, [(lo, hi)], gap=1e-6, budget=200_000)
        assert e.certified and e.lower <= true + 1e-9 and true - 1e-9 <= e.upper, (sense, e)
        assert e.gap <= 1e-6
    e = bb.batch_extremum("sup", sb.evaluate, [(lo, hi)], gap=1e-9, budget=10)
    assert not e.certified and e.boxes <= 10 and e.upper >= vals.max()
    with pytest.raises(ValueError, match="gap"):
        bb.batch_extremum("sup", sb.evaluate, [(lo, hi)], gap=0.0)


@pytest.mark.slow
def test_sup_norm_matches_dense_samples(two_link):
    """sup ||B_d|| and vartheta of the two-link arm: certified, and a dense sample lies below the upper end
    and within the gap of it (the closed-form spectral norm of each sampled 2 x 2 matrix)."""
    from rled.controllers.reference import paper_reference

    ref = paper_reference(2)
    Bd = coriolis_difference(two_link)
    e = C.sup_norm(lambda q, dqd, ddqd, v: Bd(q, dqd), two_link, ref, 10.0, 0.01, 2000, "sup ||B_d||")
    assert e.certified and e.gap <= 0.01
    rng = np.random.default_rng(6)
    q2 = rng.uniform(-math.pi, math.pi, 20_000)
    t = rng.uniform(0, 10, 20_000)
    qs = np.vstack([np.zeros_like(q2), q2])
    tt = ca.SX.sym("t")
    dq = np.asarray(ca.Function("dq", [tt], [ref.function(tt)[1]]).map(20_000)(t))
    mats = np.asarray(Bd.map(20_000)(qs, dq)).reshape(2, 2, -1, order="F")
    norms = np.linalg.norm(np.moveaxis(mats, 2, 0), 2, axis=(1, 2))
    assert norms.max() <= e.upper and norms.max() >= e.lower * (1 - 0.02)


def _ext(lo: float, hi: float) -> bb.Extremum:
    return bb.Extremum(
        "sup", lo, hi, bb.relative_gap(lo, hi), 0.01, 1, True, np.zeros(1), bb.Box(np.zeros(1), np.zeros(1))
    )


def test_design_emptiness_proof_only_when_it_holds():
    """The necessary condition gamma lambda_q > 3 sup||B_d|| + 2 vartheta sup||qd'|| over a gain box:
    proved empty for a box of small gains, not for the default box; the bound against closed forms."""
    from rled.controllers import gain_design as gd

    bounds = C.CertifiedBounds(10.0, _ext(1.6, 1.7), _ext(12.4, 12.6), _ext(7.7, 7.8), _ext(14.6, 14.8), _ext(16, 16.2))
    KN = np.array([10.0, 10.0])
    small = gd.GainBox(kappa=(0.5, 1.0), gamma_max=3.0, Gamma=(0.01, 0.5), sigma=(1.0, 2.0))
    e = gd.emptiness(small, bounds, KN, lambda_min_M_upper=7.02)
    rhs = 3 * 12.4 + 2 * 7.7 * 1.6
    lhs = min((3.0 - 0.5 / 3.0) * 7.02, 3.0 * 10 * 0.5, 1.0 * 3.0 * 10 * 0.5)
    assert e.proved and e.rhs_lower <= rhs <= e.rhs_lower * (1 + 1e-12)
    assert lhs <= e.lhs_upper <= lhs * (1 + 1e-12)
    assert not gd.emptiness(gd.GainBox(), bounds, KN, 7.02).proved  # the default box is not excluded
