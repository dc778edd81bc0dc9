"""Control laws (6)-(9), (15)-(24), the torque-level baseline and the closed loop.

Every check uses an oracle independent of the code under test: finite differences along a
simulated trajectory, the paper's equations written out by hand (the regressor (27) of the
two-link arm, the gains and motor data of Section IV as literal numbers), and Pinocchio's
``aba`` for the plant.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from rled import controllers
from rled.controllers import Gains

# --- Section IV of the paper, typed in from PAPER_NOTES.md (not imported from the code) --------
G = 9.81
KAPPA, GAMMA2, GAMMA_J, SIGMA = 8.0, 10.0, 15.0, 0.2
GAMMA = math.sqrt(GAMMA2)
ETA = np.array([1e-11, 1e-6, 1e-6])
DELTA_HAT0 = np.array([8e-5, 1.0, 10.0])
ALPHA_HAT0 = np.array([1.0657, 0.3575, 0.1888, 0.1051, 2.1869, 2.2911, 1.2297, 0.4125, 0.2179, 0.1213, 2.5234, 2.6434])
TRUE_L, TRUE_R, TRUE_KE, TRUE_KN = np.full(2, 8e-5), np.full(2, 1.5), np.array([25.05, 21.07]), np.array([25.05, 21.07])
L0, R0, KE0, KN0 = np.full(2, 5e-5), np.full(2, 1.0), np.array([16.53, 14.54]), np.array([16.53, 14.54])
J_ROTOR = np.array([4.77, 3.58])
# Default motors of the example-robot-data arms (catalogue notes): large joints then wrist joints;
# nominal L0 = 5/8 L, R0 = 2/3 R, Ke0 = 2/3 Ke, KN0 = KN.
ARM_LARGE = {"ur5": 3, "panda": 4}

OUT = {name: i for i, name in enumerate(("u", "dxc", "Id", "dId", "Itilde"))}


def arm_motors(name: str, n: int) -> dict[str, np.ndarray]:
    """True and nominal motor data of a catalogue robot, written out from the paper / catalogue notes."""
    if name == "two_link_benchmark":
        return dict(L=TRUE_L, R=TRUE_R, Ke=TRUE_KE, KN=TRUE_KN, L0=L0, R0=R0, Ke0=KE0)
    k = ARM_LARGE[name]
    big, wrist = np.arange(n) < k, np.arange(n) >= k
    L = np.where(big, 2e-4, 3e-4)
    R = np.where(big, 0.5, 1.0)
    Ke = np.where(big, 10.0, 4.0)
    assert wrist.sum() == n - k
    return dict(L=L, R=R, Ke=Ke, KN=Ke.copy(), L0=5 / 8 * L, R0=2 / 3 * R, Ke0=2 / 3 * Ke)


def phi_27(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The regressor (27) of the two-link arm, evaluated at (q, q_d', q_d'')."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    return np.array(
        [
            [
                a[0],
                0.0,
                a[1],
                c2 * (2 * a[0] + a[1]) - s2 * (v[1] ** 2 + 2 * v[0] * v[1]),
                G * math.cos(q[0]),
                G * math.cos(q[0] + q[1]),
            ],
            [0.0, a[1], a[0], c2 * a[0] + s2 * v[0] ** 2, 0.0, G * math.cos(q[0] + q[1])],
        ]
    )


def hand_loop(q, dq, qd, dqd, ddqd, nu, alpha_hat):
    """(6)-(9) for the two-link arm with the paper's gains: Id, nu', alpha_hat', w, z."""
    q_err, dq_err = q - qd, dq - dqd
    w = nu + GAMMA2 * q_err
    Phi = phi_27(q, dqd, ddqd)
    blocks = alpha_hat.reshape(2, 6)
    Id = np.array([Phi[i] @ blocks[i] for i in range(2)]) - GAMMA2 * GAMMA_J * (w + KAPPA * q_err)
    z = dq_err - w / GAMMA + (KAPPA / GAMMA) * q_err
    dalpha = -SIGMA * np.concatenate([Phi[i] * z[i] for i in range(2)])  # Phi_a^T z, Phi_a = blockdiag(rows)
    dnu = -2 * GAMMA * (nu + GAMMA2 * q_err)
    return Id, dnu, dalpha, w, z


def col(x) -> np.ndarray:
    return np.array(x, dtype=float).ravel()


def evaluate(fn: ca.Function, *args) -> list[np.ndarray]:
    """All outputs of ``fn`` as flat arrays (a list even for one output)."""
    result = fn(*args)
    return [col(result)] if fn.n_out() == 1 else [col(o) for o in result]


def random_inputs(rng: np.random.Generator, law: controllers.ControlLaw, lower=None, upper=None) -> dict:
    """Random measurements, reference and controller state for ``law``."""
    n = law.n
    lower = -np.pi * np.ones(n) if lower is None else lower
    upper = np.pi * np.ones(n) if upper is None else upper
    q = rng.uniform(lower, upper)
    xc = np.zeros(law.nxc)
    xc[law.state_slice("nu")] = rng.uniform(-2, 2, n)
    alpha = law.initial_state(np.zeros(n), np.zeros(n))[law.state_slice("alpha_hat")]
    xc[law.state_slice("alpha_hat")] = alpha * rng.uniform(0.5, 1.5, alpha.size)
    if law.name.startswith(("full", "simplified")):
        xc[law.state_slice("delta_hat")] = rng.uniform(0.1, 2.0, 3) * DELTA_HAT0
    return dict(
        q=q,
        dq=rng.uniform(-2, 2, n),
        I=rng.uniform(-30, 30, n),
        qd=q + rng.uniform(-0.3, 0.3, n),
        dqd=rng.uniform(-2, 2, n),
        ddqd=rng.uniform(-5, 5, n),
        dddqd=rng.uniform(-10, 10, n),
        xc=xc,
    )


def args_of(inputs: dict) -> list[np.ndarray]:
    return [inputs[k] for k in ("q", "dq", "I", "qd", "dqd", "ddqd", "dddqd", "xc")]


def gains_for(name: str, n: int, epsilon: float | None = None) -> Gains:
    return Gains.paper(epsilon) if name == "two_link_benchmark" else Gains.default(n, epsilon)


@pytest.fixture(scope="module")
def two_link(derived_robot):
    return derived_robot("two_link_benchmark")[1]


# --- I_d' of the full law is the time derivative of I_d ------------------------------------------


@pytest.mark.slow
def test_full_law_dId_is_time_derivative_of_Id_along_closed_loop(two_link):
    """Central differences of I_d along a simulated boundary-layer trajectory converge to dId."""
    n = 2
    law = controllers.full(two_link, Gains.paper(epsilon=0.5))
    simple = controllers.simplified(two_link, Gains.paper(epsilon=0.5))
    ref = controllers.paper_reference()
    loop = controllers.closed_loop(two_link, law, ref)
    t0 = 0.2  # away from t = 0 where q_d' = 0 and the norms in (16)-(18) are not differentiable
    qd0 = ref(t0)[0]
    q0 = qd0 + np.array([0.05, -0.03])
    xc0 = law.initial_state(q0, qd0)
    Id0 = evaluate(law.step, q0, np.zeros(n), np.zeros(n), *ref(t0), xc0)[OUT["Id"]]
    x0 = np.concatenate([q0, np.zeros(n), Id0 + 0.01, xc0])
    t_sym, x_sym = ca.SX.sym("t"), ca.SX.sym("x", loop.nx)
    jacobian = ca.Function("rhs_jacobian", [t_sym, x_sym], [ca.jacobian(loop.rhs(t_sym, x_sym), x_sym)])
    sol = solve_ivp(
        lambda t, x: col(loop.rhs(t, x)),
        (t0, t0 + 0.1),
        x0,
        method="Radau",
        rtol=1e-10,
        atol=1e-10,
        dense_output=True,
        jac=lambda t, x: np.array(jacobian(t, x)),
    )
    assert sol.success, sol.message

    def step_at(fn, t):
        x = sol.sol(t)
        p = loop.split(x)
        return evaluate(fn, p["q"], p["dq"], p["I"], *ref(t), x[3 * n :])

    for t in (t0 + 0.03, t0 + 0.06, t0 + 0.09):
        dId = step_at(law.step, t)[OUT["dId"]]
        errors = []
        for h in (1e-3, 1e-4):
            fd = (step_at(law.step, t + h)[OUT["Id"]] - step_at(law.step, t - h)[OUT["Id"]]) / (2 * h)
            errors.append(np.abs(fd - dId).max() / np.abs(dId).max())
        assert errors[1] < 3e-5, (t, errors)
        assert errors[1] < 0.05 * errors[0], f"central difference does not converge to dId (h^2): {errors}"
        # Negative control: the simplified law's I_m' misses the feedforward derivative.
        x = sol.sol(t)
        p = loop.split(x)
        xc_s = x[3 * n :]
        dIm = evaluate(simple.step, p["q"], p["dq"], p["I"], *ref(t), xc_s)[OUT["dId"]]
        assert np.abs(fd - dIm).max() / np.abs(fd).max() > 1e-3


# --- full versus simplified ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", ["two_link_benchmark", "ur5", "panda"])
def test_simplified_differs_from_full_by_feedforward_derivative_only(derived_robot, robot_name):
    robot, dyn = derived_robot(robot_name)
    n, reg = dyn.n, dyn.regressor
    gains = gains_for(robot_name, n)
    full = controllers.full(dyn, gains)
    simple = controllers.simplified(dyn, gains)
    motors = arm_motors(robot_name, n)
    Gam = gains.Gamma
    rng = np.random.default_rng(11)
    lower, upper = robot.position_limits()
    for _ in range(5):
        x = random_inputs(rng, full, lower, upper)
        xc = x["xc"]
        nu, alpha_hat, delta_hat = (xc[full.state_slice(p)] for p in ("nu", "alpha_hat", "delta_hat"))
        q_err, dq_err = x["q"] - x["qd"], x["dq"] - x["dqd"]
        w = nu + GAMMA2 * q_err
        z = dq_err - w / GAMMA + (KAPPA / GAMMA) * q_err  # (9)
        Phi_a = np.array(reg.Phi_a(x["q"], x["dqd"], x["ddqd"]))
        Phi_a_dot = np.array(reg.Phi_a_dot(x["q"], x["dq"], x["dqd"], x["ddqd"], x["dddqd"]))
        dalpha = -SIGMA * Phi_a.T @ z  # (8)
        feedforward = Phi_a_dot @ alpha_hat + Phi_a @ dalpha
        dw = -2 * GAMMA * w + GAMMA2 * dq_err  # (7)
        dIm = -GAMMA2 * Gam * (dw + KAPPA * dq_err)  # (20)
        dId = dIm + feedforward

        of = evaluate(full.step, *args_of(x))
        os_ = evaluate(simple.step, *args_of(x))
        Id, Itilde = of[OUT["Id"]], of[OUT["Itilde"]]
        scale = np.abs(of[OUT["dId"]]).max()
        np.testing.assert_allclose(of[OUT["dId"]] - os_[OUT["dId"]], feedforward, rtol=1e-9, atol=1e-10 * scale)
        np.testing.assert_allclose(os_[OUT["dId"]], dIm, rtol=1e-10, atol=1e-10 * scale)
        np.testing.assert_allclose(of[OUT["dId"]], dId, rtol=1e-9, atol=1e-10 * scale)

        sgn = np.sign(Itilde)
        rho_full = delta_hat @ [np.linalg.norm(dId), np.linalg.norm(Id), np.linalg.norm(x["dqd"])]  # (15)
        rho_simple = delta_hat @ [np.linalg.norm(dIm), np.linalg.norm(Id), np.linalg.norm(x["dqd"])]  # (21)
        expected_du = motors["L0"] * feedforward - (rho_full - rho_simple) * sgn
        np.testing.assert_allclose(
            of[OUT["u"]] - os_[OUT["u"]], expected_du, rtol=1e-8, atol=1e-12 * np.abs(of[OUT["u"]]).max()
        )
        # Both voltages written out in full, (15) and (21), with the nominal motors.
        base = motors["R0"] * Id + motors["Ke0"] * x["dqd"]
        np.testing.assert_allclose(of[OUT["u"]], motors["L0"] * dId + base - rho_full * sgn, rtol=1e-10)
        np.testing.assert_allclose(os_[OUT["u"]], motors["L0"] * dIm + base - rho_simple * sgn, rtol=1e-10)

        for key in ("Id", "Itilde"):
            np.testing.assert_array_equal(of[OUT[key]], os_[OUT[key]])
        np.testing.assert_allclose(Itilde, x["I"] - Id, rtol=1e-14, atol=1e-12)
        dxf, dxs = of[OUT["dxc"]], os_[OUT["dxc"]]
        for part in ("nu", "alpha_hat"):
            sl = full.state_slice(part)
            np.testing.assert_array_equal(dxf[sl], dxs[sl])
        np.testing.assert_allclose(dxf[full.state_slice("alpha_hat")], dalpha, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(dxf[full.state_slice("nu")], -2 * GAMMA * (nu + GAMMA2 * q_err), rtol=1e-12)
        ddf, dds = dxf[full.state_slice("delta_hat")], dxs[simple.state_slice("delta_hat")]
        nI = np.linalg.norm(Itilde)
        np.testing.assert_allclose(
            ddf, ETA * [np.linalg.norm(dId), np.linalg.norm(Id), np.linalg.norm(x["dqd"])] * nI, rtol=1e-9
        )
        np.testing.assert_allclose(
            dds, ETA * [np.linalg.norm(dIm), np.linalg.norm(Id), np.linalg.norm(x["dqd"])] * nI, rtol=1e-9
        )
        np.testing.assert_array_equal(ddf[1:], dds[1:])
        assert ddf[0] != dds[0]


# --- boundary layer --------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["full", "simplified"])
def test_boundary_layer(two_link, kind):
    build = getattr(controllers, kind)
    sgn_law = build(two_link, Gains.paper())
    huge = build(two_link, Gains.paper(epsilon=1e12))
    huger = build(two_link, Gains.paper(epsilon=1e20))
    eps = 1e-3
    thin = build(two_link, Gains.paper(epsilon=eps))
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = random_inputs(rng, sgn_law)
        delta_hat = x["xc"][sgn_law.state_slice("delta_hat")]
        # epsilon -> infinity: the robust term vanishes (it is rho I~/epsilon inside the layer).
        u, dxc, Id, dId, Itilde = evaluate(huge.step, *args_of(x))
        plain = L0 * dId + R0 * Id + KE0 * x["dqd"]
        rho = delta_hat @ [np.linalg.norm(dId), np.linalg.norm(Id), np.linalg.norm(x["dqd"])]
        np.testing.assert_allclose(u, plain - rho * Itilde / 1e12, rtol=1e-13, atol=1e-12)
        assert np.abs(u - plain).max() < 1e-8 * np.abs(u).max()
        u = evaluate(huger.step, *args_of(x))[OUT["u"]]
        np.testing.assert_allclose(u, plain, rtol=1e-14, atol=1e-13)
        # Small epsilon and |I~_i| > epsilon: identical to the sgn law.
        assert np.all(np.abs(Itilde) > eps)
        for a, b in zip(evaluate(thin.step, *args_of(x)), evaluate(sgn_law.step, *args_of(x)), strict=False):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-12)
        # Inside the layer (joint 0) and outside it (joint 1): pi(I~) = (I~_0/eps, sgn I~_1).
        c = rng.uniform(-0.95, 0.95)
        inside = dict(x)
        inside["I"] = Id + np.array([c * eps, 7.0 * np.sign(rng.uniform(-1, 1))])
        u, dxc, Id2, dId2, Itilde2 = evaluate(thin.step, *args_of(inside))
        np.testing.assert_array_equal(Id2, Id)  # I_d does not depend on the current
        pi_expected = np.array([Itilde2[0] / eps, np.sign(Itilde2[1])])
        np.testing.assert_allclose(pi_expected[0], c, rtol=1e-6)
        np.testing.assert_allclose(evaluate(thin.switching, *args_of(inside))[0], pi_expected, rtol=1e-12)
        rho = delta_hat @ [np.linalg.norm(dId2), np.linalg.norm(Id2), np.linalg.norm(x["dqd"])]
        np.testing.assert_allclose(u, L0 * dId2 + R0 * Id2 + KE0 * x["dqd"] - rho * pi_expected, rtol=1e-12)
        # ... and the sgn law would push with the full robust gain on joint 0.
        u_sgn = evaluate(sgn_law.step, *args_of(inside))[0]
        np.testing.assert_allclose(u_sgn[0] - u[0], -rho * (np.sign(c) - c), rtol=1e-9)


@pytest.mark.parametrize("epsilon", [None, 0.5])
def test_step_equals_step_switched_with_switching(two_link, epsilon):
    law = controllers.full(two_link, Gains.paper(epsilon))
    rng = np.random.default_rng(2)
    for _ in range(3):
        x = random_inputs(rng, law)
        s = evaluate(law.switching, *args_of(x))[0]
        Itilde = evaluate(law.step, *args_of(x))[OUT["Itilde"]]
        expected = np.sign(Itilde) if epsilon is None else np.clip(Itilde / epsilon, -1, 1)
        np.testing.assert_array_equal(s, expected)
        for a, b in zip(evaluate(law.step, *args_of(x)), evaluate(law.step_switched, *args_of(x), s), strict=False):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-12)


# --- (6) with (27) written out by hand -------------------------------------------------------------


def test_two_link_Id_equals_hand_computation_with_27(two_link):
    law = controllers.full(two_link, Gains.paper())
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = random_inputs(rng, law)
        x["xc"][law.state_slice("alpha_hat")] = ALPHA_HAT0
        nu = x["xc"][law.state_slice("nu")]
        Id, dnu, dalpha, _, _ = hand_loop(x["q"], x["dq"], x["qd"], x["dqd"], x["ddqd"], nu, ALPHA_HAT0)
        u, dxc, Id_law, dId, Itilde = evaluate(law.step, *args_of(x))
        np.testing.assert_allclose(Id_law, Id, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(Itilde, x["I"] - Id, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(dxc[law.state_slice("nu")], dnu, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(dxc[law.state_slice("alpha_hat")], dalpha, rtol=1e-11, atol=1e-12)
    # One state fully by hand: on the reference at rest only gravity remains.
    q = np.array([0.0, 0.0])
    x = dict(q=q, dq=np.zeros(2), I=np.zeros(2), qd=q, dqd=np.zeros(2), ddqd=np.zeros(2), dddqd=np.zeros(2))
    x["xc"] = law.initial_state(q, q)
    Id_law = evaluate(law.step, *args_of(x))[OUT["Id"]]
    expected = [G * (2.1869 + 2.2911), G * 2.6434]
    np.testing.assert_allclose(Id_law, expected, rtol=1e-12)


# --- torque-level baseline ---------------------------------------------------------------------


@pytest.mark.parametrize("voltage", ["velocity", "desired_velocity", "resistive"])
def test_torque_level_voltages_by_hand(two_link, voltage):
    law = controllers.torque_level(two_link, Gains.paper(), voltage=voltage)
    by_name = controllers.build_law(
        "torque_level" if voltage == "velocity" else f"torque_level_{voltage}", two_link, Gains.paper()
    )
    assert law.nxc == 2 + 12 and [p for p, _, _ in law.state_layout] == ["nu", "alpha_hat"]
    rng = np.random.default_rng(4)
    for _ in range(5):
        x = random_inputs(rng, law)
        nu, alpha_hat = x["xc"][:2], x["xc"][2:]
        Id, dnu, dalpha, _, _ = hand_loop(x["q"], x["dq"], x["qd"], x["dqd"], x["ddqd"], nu, alpha_hat)
        back_emf = {"velocity": KE0 * x["dq"], "desired_velocity": KE0 * x["dqd"], "resistive": np.zeros(2)}[voltage]
        for candidate in (law, by_name):
            u, dxc, Id_law, dId, Itilde = evaluate(candidate.step, *args_of(x))
            np.testing.assert_allclose(u, R0 * Id + back_emf, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(dxc, np.concatenate([dnu, dalpha]), rtol=1e-11, atol=1e-12)
            np.testing.assert_array_equal(dId, np.zeros(2))
            np.testing.assert_allclose(Itilde, x["I"] - Id, rtol=1e-12, atol=1e-9)


# --- initial state -------------------------------------------------------------------------------


def test_initial_state(two_link):
    q0, qd0 = np.array([-30.0, -70.0]) * np.pi / 180, np.array([-0.4, 0.25])
    for build in (controllers.full, controllers.simplified, controllers.torque_level):
        law = build(two_link, Gains.paper())
        xc0 = law.initial_state(q0, qd0)
        nu0 = xc0[law.state_slice("nu")]
        np.testing.assert_allclose(nu0, -GAMMA2 * (q0 - qd0), rtol=1e-14)
        np.testing.assert_allclose(nu0 + GAMMA2 * (q0 - qd0), 0.0, atol=1e-14)  # w(0) = 0
        np.testing.assert_array_equal(xc0[law.state_slice("alpha_hat")], ALPHA_HAT0)
        if build is controllers.torque_level:
            assert xc0.size == 14
            with pytest.raises(KeyError, match="delta_hat"):
                law.state_slice("delta_hat")
        else:
            assert xc0.size == 17
            np.testing.assert_array_equal(xc0[law.state_slice("delta_hat")], DELTA_HAT0)
    # The closed loop starts at rest with I(0) = 0, q_d(0) = -90 deg and w(0) = 0.
    law = controllers.full(two_link, Gains.paper())
    loop = controllers.closed_loop(two_link, law, controllers.paper_reference())
    x0 = loop.initial_state(q0)
    parts = loop.split(x0)
    np.testing.assert_array_equal(parts["q"], q0)
    np.testing.assert_array_equal(parts["dq"], 0.0)
    np.testing.assert_array_equal(parts["I"], 0.0)
    np.testing.assert_allclose(parts["nu"], -GAMMA2 * (q0 + np.pi / 2), rtol=1e-14)
    np.testing.assert_array_equal(parts["alpha_hat"], ALPHA_HAT0)
    np.testing.assert_array_equal(parts["delta_hat"], DELTA_HAT0)


def test_default_gains_start_from_nominal_alpha_ak(two_link):
    """Gains.default: alpha_hat(0) = alpha_ak of the nominal 20 kg load, (26) written out, over KN0."""
    ml, m1, m2, l1, lc1, lc2, lcl = 20.0, 100.0, 25.0, 0.45, 0.15, 0.10, 0.20
    zz2 = 0.61 + 7.68  # link 2 and load about joint 2
    mx2 = m2 * lc2 + ml * lcl
    alpha = np.array(
        [6.25 + zz2 + l1**2 * (m2 + ml) + J_ROTOR[0], zz2 + J_ROTOR[1], zz2, l1 * mx2, m1 * lc1 + l1 * (m2 + ml), mx2]
    )
    law = controllers.full(two_link, Gains.default(2))
    np.testing.assert_allclose(
        law.initial_state(np.zeros(2), np.zeros(2))[law.state_slice("alpha_hat")],
        np.concatenate([alpha / KN0[0], alpha / KN0[1]]),
        rtol=1e-12,
    )


# --- closed loop: the TRUE plant driven by the law with NOMINAL motors ------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    "robot_name, kind",
    [("two_link_benchmark", "full"), ("two_link_benchmark", "torque_level"), ("ur5", "simplified"), ("panda", "full")],
)
def test_closed_loop_uses_true_plant_and_nominal_law(derived_robot, robot_name, kind):
    robot, dyn = derived_robot(robot_name)
    n = dyn.n
    motors = arm_motors(robot_name, n)
    law = getattr(controllers, kind)(dyn, gains_for(robot_name, n))
    lower, upper = robot.position_limits()
    ref = (
        controllers.paper_reference()
        if robot_name == "two_link_benchmark"
        else controllers.sinusoid_reference(0.5 * (lower + upper))
    )
    loop = controllers.closed_loop(dyn, law, ref)
    model = robot.model
    data = model.createData()
    np.testing.assert_allclose(
        model.armature,
        J_ROTOR if robot_name == "two_link_benchmark" else np.where(np.arange(n) < ARM_LARGE[robot_name], 1.0, 0.2),
    )
    rng = np.random.default_rng(7)
    for t in (0.3, 1.7):
        inputs = random_inputs(rng, law, lower, upper)
        q, dq, current, xc = inputs["q"], inputs["dq"], inputs["I"], inputs["xc"]
        x = np.concatenate([q, dq, current, xc])
        qd, dqd, ddqd, dddqd = ref(t)
        u, dxc, Id, dId, Itilde = evaluate(law.step, q, dq, current, qd, dqd, ddqd, dddqd, xc)
        # The law's voltage from the nominal motors, written out.
        if kind == "torque_level":
            expected_u = motors["R0"] * Id + motors["Ke0"] * dq
        else:
            delta_hat = xc[law.state_slice("delta_hat")]
            rho = delta_hat @ [np.linalg.norm(dId), np.linalg.norm(Id), np.linalg.norm(dqd)]
            expected_u = motors["L0"] * dId + motors["R0"] * Id + motors["Ke0"] * dqd - rho * np.sign(current - Id)
        np.testing.assert_allclose(u, expected_u, rtol=1e-10, atol=1e-10 * np.abs(u).max())

        dx = col(loop.rhs(t, x))
        np.testing.assert_array_equal(dx[:n], dq)
        ddq = pin.aba(model, data, q, dq, motors["KN"] * current)
        np.testing.assert_allclose(dx[n : 2 * n], ddq, rtol=1e-8, atol=1e-8 * max(1.0, np.abs(ddq).max()))
        dI = (u - motors["R"] * current - motors["Ke"] * dq) / motors["L"]
        np.testing.assert_allclose(dx[2 * n : 3 * n], dI, rtol=1e-9, atol=1e-9 * np.abs(dI).max())
        np.testing.assert_allclose(dx[3 * n :], dxc, rtol=1e-12, atol=1e-12)

        s = col(loop.switching(t, x))
        np.testing.assert_array_equal(s, evaluate(law.switching, q, dq, current, qd, dqd, ddqd, dddqd, xc)[0])
        np.testing.assert_allclose(col(loop.rhs_switched(t, x, s)), dx, rtol=1e-14, atol=1e-9)
        y = col(loop.outputs(t, x))
        np.testing.assert_allclose(y, np.concatenate([u, Id, Itilde, dId, qd, dqd]), rtol=1e-12, atol=1e-12)
        xp = x[: 3 * n]
        np.testing.assert_allclose(col(loop.plant(t, xp, u)), dx[: 3 * n], rtol=1e-12, atol=1e-9)
        uc, dxcc = evaluate(loop.controller, t, xp, xc)
        np.testing.assert_allclose(uc, u, rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(dxcc, dxc, rtol=1e-14, atol=1e-12)


# --- larger robots --------------------------------------------------------------------------------


@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
@pytest.mark.parametrize("law_name", ["full", "simplified", "torque_level"])
def test_laws_build_for_arms_and_are_finite(derived_robot, robot_name, law_name):
    robot, dyn = derived_robot(robot_name)
    n, m = dyn.n, dyn.regressor.m
    law = controllers.build_law(law_name, dyn, Gains.default(n))
    assert (law.n, law.m) == (n, m)
    assert law.nxc == n + n * m + (0 if law_name == "torque_level" else 3)
    rng = np.random.default_rng(9)
    lower, upper = robot.position_limits()
    for _ in range(3):
        x = random_inputs(rng, law, lower, upper)
        outputs = evaluate(law.step, *args_of(x))
        for name, value, size in zip(OUT, outputs, (n, law.nxc, n, n, n), strict=False):
            assert value.shape == (size,), name
            assert np.all(np.isfinite(value)), name
        s = evaluate(law.switching, *args_of(x))[0]
        for a, b in zip(outputs, evaluate(law.step_switched, *args_of(x), s), strict=False):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-12)


# --- validation -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"kappa": -8.0}, "kappa"),
        ({"kappa": 0.0}, "kappa"),
        ({"sigma": float("nan")}, "sigma"),
        ({"gamma": float("inf")}, "gamma"),
        ({"eta": [1e-11, 1e-6]}, "eta"),
        ({"eta": [1e-11, -1e-6, 1e-6]}, "eta"),
        ({"delta_hat0": [1.0, -1.0, 1.0]}, "delta_hat0"),
        ({"Gamma": [15.0, 0.0]}, "Gamma"),
        ({"epsilon": 0.0}, "epsilon"),
        ({"epsilon": -1e-3}, "epsilon"),
        ({"epsilon": float("nan")}, "epsilon"),
    ],
)
def test_invalid_gains_raise_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=rf"Gains\.{field}\b"):
        Gains.paper().replace(**changes)


@pytest.mark.parametrize(
    "changes, field",
    [({"Gamma": np.full(3, 15.0)}, "Gamma"), ({"alpha_hat0": ALPHA_HAT0[:11]}, "alpha_hat0")],
)
@pytest.mark.parametrize("law_name", ["full", "simplified", "torque_level"])
def test_wrong_size_gains_rejected_by_law_build(two_link, changes, field, law_name):
    gains = Gains.paper().replace(**changes)  # sizes are only known with the robot
    with pytest.raises(ValueError, match=rf"Gains\.{field}"):
        controllers.build_law(law_name, two_link, gains)


def test_unknown_law_and_voltage_names(two_link):
    with pytest.raises(ValueError, match=r"unknown law 'pid'.*full"):
        controllers.build_law("pid", two_link, Gains.paper())
    with pytest.raises(ValueError, match=r"voltage.*'current'"):
        controllers.torque_level(two_link, Gains.paper(), voltage="current")
    with pytest.raises(ValueError, match="unknown law"):
        controllers.build_law("torque_level_current", two_link, Gains.paper())
