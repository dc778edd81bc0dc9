"""``rled verify``: the Lyapunov design (11)-(12) and the certification of gains, against
hand derivations, NumPy eigenvalues and direct positivity checks."""

from __future__ import annotations

import json
import subprocess

import casadi as ca
import numpy as np
import pytest
from support import rled_command as _rled

from rled import robot_models
from rled.controllers import Gains
from rled.controllers import certification as cert
from rled.controllers import lyapunov as ly
from rled.robot_models import exact_algebra as exact
from rled.studies.jobs.verify import load_gains, verify

BENCHMARK = "two_link_benchmark"


@pytest.fixture(scope="module")
def benchmark(derived_robot):
    return derived_robot(BENCHMARK)[1]


@pytest.fixture(scope="module")
def report(benchmark):
    return verify(benchmark, samples=721, time_samples=101)


# --- independent constructions (by hand, in NumPy) --------------------------------------------


def hand_P(M, K, g, k):
    """P after (11), typed in from the paper."""
    Z = np.zeros_like(M)
    return np.block([[M, -M / g, k * M / g], [-M / g, K, Z], [k * M / g, Z, k * g**2 * K]])


def hand_Q(M, K, g, k):
    """1/2 (PA + A^T P) worked out by hand (see test_scalar_Q_by_hand)."""
    Z = np.zeros_like(M)
    return np.block([[(g - k / g) * M, -M, Z], [-M, g * K, Z], [Z, Z, k**2 * g * K]])


def random_spd(rng, n):
    X = rng.standard_normal((n, n))
    return X @ X.T + n * np.eye(n)


# --- 1. symbolic design ------------------------------------------------------------------------


def test_scalar_Q_by_hand():
    """n = 1, K = kN Gamma. By hand, with A = [[0, g^2 K/m, k g^2 K/m], [-g^2, 2g, 0], [-1, 0, 0]]:
    PA = [[(g - k/g) m, g^2 K - 2m, k g^2 K], [-g^2 K, g K, -k g K], [-k g^2 K, k g K, k^2 g K]],
    so 1/2 (PA + A^T P) = [[(g - k/g) m, -m, 0], [-m, g K, 0], [0, 0, k^2 g K]]."""
    s = ly.DesignSymbols.create(1)
    m, K, g, k = s.M[0, 0], s.kN * s.Gamma, s.gamma, s.kappa
    hand_PA = ca.blockcat(
        [
            [(g - k / g) * m, g**2 * K - 2 * m, k * g**2 * K],
            [-(g**2) * K, g * K, -k * g * K],
            [-k * g**2 * K, k * g * K, k**2 * g * K],
        ]
    )
    hand = ca.blockcat([[(g - k / g) * m, -m, 0], [-m, g * K, 0], [0, 0, k**2 * g * K]])
    A, P = ly.matrix_A(*s.args()), ly.matrix_P(*s.args())
    Q = ly.recompute_Q(A, P)
    assert exact.exact_zero(P @ A - hand_PA).zero
    assert exact.exact_zero(Q - hand).zero
    # and numerically, independent of the exact normal form
    f = ca.Function("f", [s.M[0, 0], s.kN, s.Gamma, s.gamma, s.kappa], [Q - hand, P @ A - hand_PA])
    rng = np.random.default_rng(1)
    for _ in range(20):
        vals = rng.uniform(0.2, 5.0, 5)
        for out in f(*vals):
            assert np.abs(np.array(out)).max() < 1e-12 * max(1.0, vals.max() ** 4)
    # the printed Q differs from this exactly in Q21 (printed -m/gamma)
    printed = ly.matrix_Q_printed(*s.args())
    assert not exact.exact_zero(printed[1, 0] - hand[1, 0]).zero
    assert exact.exact_zero(printed[1, 0] + m / g).zero


@pytest.mark.parametrize("n", [1, 2, 3])
def test_design_check(n):
    d = ly.check_design(n)
    assert d.differing_blocks == ("Q21",)
    diff = d.printed_Q_differences[0]
    assert diff.printed == "-M/gamma" and diff.recomputed == "-M"
    assert diff.recomputed_scalar == "-M11" and "gamma" in diff.printed_scalar
    assert d.closed_form_Q_exact and not d.printed_Q_symmetric
    assert d.printed_A_consistent and d.printed_C_consistent
    assert d.PC_identity and not d.PC_identity_without_KN


def test_A_C_from_error_dynamics_numerically():
    """x' of (10) with (7) for x = [q~', w, q~], derived here in NumPy: -dx'/dx = A, dx'/dr = C."""
    rng = np.random.default_rng(2)
    n = 3
    M, kN, Gam = random_spd(rng, n), rng.uniform(1, 3, n), rng.uniform(1, 3, n)
    g, k = 1.7, 2.3

    def xdot(x, r):
        dq, w, e = x[:n], x[n : 2 * n], x[2 * n :]
        ddq = np.linalg.solve(M, kN * (-(g**2) * Gam * w - k * g**2 * Gam * e + r))
        return np.concatenate([ddq, -2 * g * w + g**2 * dq, dq])

    A = -np.column_stack([xdot(np.eye(3 * n)[i], np.zeros(n)) for i in range(3 * n)])
    C = np.column_stack([xdot(np.zeros(3 * n), np.eye(n)[j]) for j in range(n)])
    np.testing.assert_allclose(ly.matrix_A(M, kN, Gam, g, k), A, atol=1e-12)
    np.testing.assert_allclose(ly.matrix_C(M, kN), C, atol=1e-12)
    # x^T P C = z^T K_N with z of (9)
    x = rng.standard_normal(3 * n)
    z = x[:n] - x[n : 2 * n] / g + (k / g) * x[2 * n :]
    np.testing.assert_allclose(x @ ly.matrix_P(M, kN, Gam, g, k) @ C, z * kN, atol=1e-12)
    # the recomputed Q against the hand closed form for a random n = 3 instance
    P = ly.matrix_P(M, kN, Gam, g, k)
    np.testing.assert_allclose(0.5 * (P @ A + A.T @ P), hand_Q(M, np.diag(kN * Gam), g, k), atol=1e-10)


def test_exact_zero_decides():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    assert exact.exact_zero(ca.sin(x) * ca.sin(x) * y + y * ca.cos(x) * ca.cos(x) - y).zero
    assert not exact.exact_zero(x - 1e-17 * y).zero
    s = ly.DesignSymbols.create(3)
    assert exact.exact_zero(s.M @ ca.inv(s.M) - ca.SX.eye(3)).zero
    # CasADi alone cannot see it
    assert not all(e.is_zero() for e in ca.simplify(s.M @ ca.inv(s.M) - ca.SX.eye(3)).nonzeros())


def test_skew_symmetry_exact(benchmark):
    assert robot_models.skew_symmetry_exact(benchmark).zero
    q, v = ca.SX.sym("q", 2), ca.SX.sym("v", 2)
    not_skew = benchmark.D_dot(q, v) - benchmark.B(q, v)
    assert not exact.exact_zero(not_skew + not_skew.T).zero


# --- 2. positivity, lambda_p, lambda_q, gamma_min ------------------------------------------------


@pytest.mark.slow
def test_eigenvalue_bounds_against_numpy(report, benchmark):
    g, k = report.gains.gamma, report.gains.kappa
    act = benchmark.robot.actuators
    K = np.diag(act.KN * report.gains.Gamma)
    p = report.positivity
    Mp = np.array(benchmark.M(p.q_at_lambda_p))
    Mq = np.array(benchmark.M(p.q_at_lambda_q))
    assert p.lambda_p == pytest.approx(np.linalg.eigvalsh(hand_P(Mp, K, g, k)).min(), rel=1e-10)
    assert p.lambda_q == pytest.approx(np.linalg.eigvalsh(hand_Q(Mq, K, g, k)).min() / g, rel=1e-10)
    # no configuration does better than the reported infimum (random q, independent of the grid)
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, (200, 2)):
        M = np.array(benchmark.M(q))
        assert np.linalg.eigvalsh(hand_P(M, K, g, k)).min() >= p.lambda_p - 1e-6
        assert np.linalg.eigvalsh(hand_Q(M, K, g, k)).min() / g >= p.lambda_q - 1e-6
    assert p.P_positive_definite and p.Q_positive_definite


@pytest.mark.slow
def test_gamma_min_by_bisection(report, benchmark):
    gm = report.gamma_min
    assert gm.binding == "Q"
    act = benchmark.robot.actuators
    K = np.diag(act.KN * report.gains.Gamma)
    k = report.gains.kappa
    Ms = [np.array(benchmark.M(np.array([0.0, q2]))) for q2 in np.linspace(-np.pi, np.pi, 721)]

    def definite(g):
        P = all(np.linalg.eigvalsh(hand_P(M, K, g, k)).min() > 0 for M in Ms)
        Q = all(np.linalg.eigvalsh(hand_Q(M, K, g, k)).min() > 0 for M in Ms)
        return P, Q

    assert definite(gm.gamma_min * (1 + 1e-6)) == (True, True)
    assert definite(gm.gamma_min * (1 - 1e-6)) == (True, False)
    assert gm.gamma_min_Q == gm.gamma_min and gm.gamma_min_P < gm.gamma_min
    assert definite(gm.gamma_min_P * (1 + 1e-6))[0] and not definite(gm.gamma_min_P * (1 - 1e-6))[0]
    # Schur complement: Q > 0 iff gamma^2 > kappa and (gamma^2 - kappa) K > M
    Kh = np.diag(np.diag(K) ** -0.5)
    closed = np.sqrt(k + max(np.linalg.eigvalsh(Kh @ M @ Kh).max() for M in Ms))
    assert gm.gamma_min == pytest.approx(closed, rel=1e-8)


def test_tiny_gamma_makes_P_indefinite(benchmark):
    gains = Gains.paper().replace(gamma=0.05)
    r = verify(benchmark, gains, samples=91, time_samples=11)
    assert not r.positivity.P_positive_definite
    assert not any(c.holds for c in r.conditions)
    d = r.to_json_dict()
    assert d["P_positive_definite"] is False
    assert d["conditions"]["13"]["rhs"] is None  # +inf: lambda_p <= 0
    json.dumps(d, allow_nan=False)


# --- 3. the paper's conditions for its own gains -------------------------------------------------


def test_paper_conditions(report, benchmark):
    assert not report.assumption_holds and report.assumption_bound == 8.0
    b = report.bounds
    assert b.sup_norm_dqd == pytest.approx(np.sqrt(2) * np.radians(52.5) * 1.26, rel=1e-6)
    # B_d column k = B(q, e_k) qd' at an arbitrary point, against the definition
    q, dqd = np.array([0.3, -1.1]), np.array([0.7, -0.4])
    Bd = np.array(cert.coriolis_difference(benchmark)(q, dqd))
    dq = np.array([0.2, 0.5])
    lhs = np.array(benchmark.B(q, dq + dqd)) @ dqd - np.array(benchmark.B(q, dqd)) @ dqd
    np.testing.assert_allclose(Bd @ dq, lhs, atol=1e-12)
    for c in report.conditions:
        assert c.lhs == pytest.approx(report.gains.gamma * report.positivity.lambda_q)
        assert c.rhs == pytest.approx(sum(v for _, v in c.terms))
        assert not c.holds
    a = report.actuator
    assert a.lambda_r == 1.5 and a.beta == pytest.approx(3 + 25.05)
    assert a.mu == pytest.approx(28.05**2 / 6)
    np.testing.assert_allclose(report.initial.delta, [3e-5, 0.5, 25.05 - 16.53], rtol=1e-12)
    # L_a(0) = 1/2 x0^T P x0 + |alpha~|^2 / (2 sigma), x0 = [0, 0, q0 - qd0]
    x0 = np.concatenate([np.zeros(4), np.radians([60.0, 20.0])])
    np.testing.assert_allclose(report.initial.x0, x0, atol=1e-12)
    act = benchmark.robot.actuators
    K = np.diag(act.KN * report.gains.Gamma)
    P0 = hand_P(np.array(benchmark.M(np.radians([-30.0, -70.0]))), K, report.gains.gamma, report.gains.kappa)
    at = np.asarray(report.gains.alpha_hat0) - benchmark.regressor.alpha_ak(act.KN)
    assert report.initial.L_a0 == pytest.approx(0.5 * x0 @ P0 @ x0 + at @ at / (2 * report.gains.sigma), rel=1e-12)


# --- 4. gain files --------------------------------------------------------------------------------


def test_gain_files(tmp_path):
    paper = Gains.paper()
    j = tmp_path / "g.json"
    j.write_text(json.dumps({"kappa": 2.0, "gamma": 4.0, "Gamma": [10, 12]}))
    g = load_gains(j, base=paper)
    assert (g.kappa, g.gamma, g.Gamma.tolist(), g.sigma) == (2.0, 4.0, [10.0, 12.0], paper.sigma)
    t = tmp_path / "g.toml"
    t.write_text(
        "kappa = 2.0\ngamma = 4.0\nGamma = [10, 12]\nsigma = 0.2\neta = [1e-11, 1e-6, 1e-6]\ndelta_hat0 = [8e-5, 1, 10]\n"
    )
    g2 = load_gains(t)
    assert g2.as_dict() == g.replace(alpha_hat0=None).as_dict()

    bad = tmp_path / "bad.json"
    bad.write_text('{\n  "kappa": 2.0,\n  "gamma" 4.0\n}\n')
    with pytest.raises(ValueError, match="line 3"):
        load_gains(bad, base=paper)
    bad_t = tmp_path / "bad.toml"
    bad_t.write_text("kappa = 2.0\ngamma = \n")
    with pytest.raises(ValueError, match="line 2"):
        load_gains(bad_t, base=paper)
    unknown = tmp_path / "u.json"
    unknown.write_text(json.dumps({"kappa": 2.0, "gamma_squared": 10.0}))
    with pytest.raises(ValueError, match="gamma_squared"):
        load_gains(unknown, base=paper)
    negative = tmp_path / "n.toml"
    negative.write_text("gamma = -1.0\n")
    with pytest.raises(ValueError, match="Gains.gamma"):
        load_gains(negative, base=paper)
    with pytest.raises(ValueError, match="missing"):
        load_gains(j)


# --- 5. the real command line -------------------------------------------------------------------


REQUIRED_KEYS = (
    "skew_symmetry_max_residual",
    "printed_Q_differences",
    "P_positive_definite",
    "Q_positive_definite",
    "lambda_p",
    "lambda_q",
    "gamma_min",
    "binding",
    "assumption_gamma_ge_max_1_kappa",
    "sup_norm_B_d",
    "conditions",
)


@pytest.mark.slow
def test_cli_verify_json(tmp_path):
    out = subprocess.run(
        _rled() + ["verify", "--json", "--samples", "181"], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for key in REQUIRED_KEYS:
        assert key in data, key
    assert data["printed_Q_differences"] == ["Q21"]
    assert data["binding"] == "Q" and data["assumption_gamma_ge_max_1_kappa"] is False
    assert data["skew_symmetry_max_residual"] < 1e-10
    assert set(data["conditions"]) == {"13", "19", "25"}
    for c in data["conditions"].values():
        assert set(c) >= {"lhs", "rhs", "holds"} and c["holds"] is False


@pytest.mark.slow
def test_cli_verify_gains_file(tmp_path):
    gains = tmp_path / "tiny.toml"
    gains.write_text("gamma = 0.05\n")
    out = subprocess.run(
        _rled() + ["verify", "--json", "--samples", "61", "--gains", str(gains)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["P_positive_definite"] is False
    gains.write_text("gamma = 0.05\nkappa =\n")
    out = subprocess.run(_rled() + ["verify", "--gains", str(gains)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "line 2" in out.stderr
