"""robot_models against independent oracles.

Oracles: Pinocchio's numeric algorithms (crba, computeCoriolisMatrix, computeGeneralizedGravity,
rnea, aba, computeJointTorqueRegressor) on a model copy whose armature is set here from the
motor data; the paper's closed-form regressor (27) and its alpha (26) computed by hand from the
Section IV table; central finite differences along analytic test trajectories.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from conftest import CATALOGUE_ROBOTS
from scipy.linalg import block_diag

from rled import robot_models
from rled.robot_models import (
    Actuators,
    UnsupportedJointError,
    check_skew_symmetry,
    derive,
    from_urdf,
    list_robots,
    load_robot,
    spatial,
)
from rled.robot_models.dynamics import coriolis_from_velocity_product
from rled.robot_models.spatial import model_standard_parameters

TOL = 1e-9
G0 = 9.81
PIN_PARAMETER_ORDER = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


# ----------------------------------------------------------------------------------------------
# helpers


def rel_err(value, reference) -> float:
    value, reference = np.asarray(value, dtype=float), np.asarray(reference, dtype=float)
    return float(np.linalg.norm(value - reference) / max(np.linalg.norm(reference), 1e-300))


def num(x) -> np.ndarray:
    """A CasADi DM as a numpy array (vectors flattened)."""
    array = np.array(x, dtype=float)
    return array.reshape(-1) if array.ndim == 2 and 1 in array.shape and array.shape[1] == 1 else array


def random_state(rng: np.random.Generator, n: int):
    return rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n), rng.uniform(-5.0, 5.0, n)


class PinOracle:
    """Pinocchio's numeric algorithms on copies of the robot's tree, armature set from actuators.J."""

    def __init__(self, model: pin.Model, rotor_inertia: np.ndarray):
        self.model = pin.Model(model)
        self.model.armature = np.array(rotor_inertia, dtype=float)
        self.data = self.model.createData()
        self.link_model = pin.Model(model)
        self.link_model.armature = np.zeros(model.nv)
        self.link_data = self.link_model.createData()
        self.J = np.array(rotor_inertia, dtype=float)

    @staticmethod
    def _sym(upper: np.ndarray) -> np.ndarray:
        return np.triu(upper) + np.triu(upper, 1).T

    def M(self, q):
        return self._sym(np.array(pin.crba(self.model, self.data, q)))

    def D(self, q):
        return self._sym(np.array(pin.crba(self.link_model, self.link_data, q)))

    def C(self, q, v):
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, q, v))

    def G(self, q):
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def rnea(self, q, v, a):
        return np.array(pin.rnea(self.model, self.data, q, v, a))

    def aba(self, q, v, tau):
        return np.array(pin.aba(self.model, self.data, q, v, tau))

    def standard_parameters(self) -> np.ndarray:
        bodies = [np.array(self.model.inertias[i].toDynamicParameters()) for i in range(1, self.model.njoints)]
        return np.concatenate(bodies + [self.J])

    def regressor(self, q, v, a) -> np.ndarray:
        """Pinocchio's joint torque regressor (10 per body) with one armature column per joint."""
        Y = np.array(pin.computeJointTorqueRegressor(self.link_model, self.link_data, q, v, a))
        return np.hstack([Y, np.diag(a)])


def oracle_for(robot) -> PinOracle:
    return PinOracle(robot.model, robot.actuators.J)


def column_rank(rows: np.ndarray, rtol: float = 1e-8) -> int:
    """Numerical column rank of stacked samples, columns normalised, zero columns dropped."""
    norms = np.linalg.norm(rows, axis=0)
    keep = norms > 1e-12 * norms.max()
    scaled = rows[:, keep] / norms[keep]
    s = np.linalg.svd(scaled, compute_uv=False)
    return int(np.sum(s > rtol * s[0]))


class SineTrajectory:
    """x(t) = sum_k A_k sin(w_k t + p_k) per joint, with exact derivatives of any order."""

    def __init__(self, rng: np.random.Generator, n: int, terms: int = 3, amplitude: float = 1.0):
        self.A = rng.uniform(-amplitude, amplitude, (terms, n))
        self.w = rng.uniform(0.3, 2.0, (terms, n))
        self.p = rng.uniform(-np.pi, np.pi, (terms, n))

    def __call__(self, t: float, order: int = 0) -> np.ndarray:
        return np.sum(self.A * self.w**order * np.sin(self.w * t + self.p + order * np.pi / 2), axis=0)


# ----------------------------------------------------------------------------------------------
# catalogue


def test_list_robots_names_the_catalogue():
    assert set(CATALOGUE_ROBOTS) <= set(list_robots())


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_armature_is_the_rotor_inertia(name, derived_robot):
    robot, dyn = derived_robot(name)
    assert dyn.n == robot.n == robot.model.nv == robot.actuators.n
    np.testing.assert_array_equal(np.asarray(robot.model.armature), robot.actuators.J)
    assert len(robot.joint_names) == robot.n


# ----------------------------------------------------------------------------------------------
# dynamics vs Pinocchio


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_dynamics_match_pinocchio(name, derived_robot):
    robot, dyn = derived_robot(name)
    oracle = oracle_for(robot)
    rng = np.random.default_rng(11)
    for _ in range(8):
        q, v, a = random_state(rng, robot.n)
        tau = rng.uniform(-50.0, 50.0, robot.n)
        D_ref, M_ref, C_ref = oracle.D(q), oracle.M(q), oracle.C(q, v)
        assert rel_err(num(dyn.D(q)), D_ref) <= TOL
        assert rel_err(num(dyn.M(q)), M_ref) <= TOL
        np.testing.assert_allclose(M_ref - D_ref, np.diag(robot.actuators.J), atol=1e-12)
        assert rel_err(num(dyn.B(q, v)), C_ref) <= TOL
        assert rel_err(num(dyn.G(q)), oracle.G(q)) <= TOL
        assert rel_err(num(dyn.inverse_dynamics(q, v, a)), oracle.rnea(q, v, a)) <= TOL
        assert rel_err(num(dyn.forward_dynamics(q, v, tau)), oracle.aba(q, v, tau)) <= TOL
        # D_dot = C + C^T for the Christoffel-consistent C (J is constant, so also M_dot).
        assert rel_err(num(dyn.D_dot(q, v)), C_ref + C_ref.T) <= TOL


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_coriolis_matrix_equals_half_the_velocity_product_jacobian(name, derived_robot):
    """Second method: B = 1/2 dh/dv with h the RNEA at zero acceleration and no gravity."""
    robot, dyn = derived_robot(name)
    q, v = ca.SX.sym("q", robot.n), ca.SX.sym("v", robot.n)
    B_h = ca.Function("B_h", [q, v], [coriolis_from_velocity_product(robot, q, v)])
    rng = np.random.default_rng(17)
    for _ in range(8):
        qs, vs, _ = random_state(rng, robot.n)
        assert rel_err(num(dyn.B(qs, vs)), num(B_h(qs, vs))) <= 1e-12


def test_clean_placement_snaps_round_off_only():
    c = math.cos(math.pi / 2)  # 6.1e-17
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -1.0 + 2.2e-16], [0.0, 1.0, c]])
    R_clean, p_clean = spatial.clean_placement(R, np.array([2.2e-16, 0.316, -1.0 - 1e-13]))
    np.testing.assert_array_equal(R_clean, [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(p_clean, [0.0, 0.316, -1.0])
    # URDFs that write pi/2 to 12 digits (ur5: cos(1.570796326790) = 4.9e-12) are cleaned as well.
    angle = 1.570796326790
    Ry = np.array([[math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0], [-math.sin(angle), 0.0, math.cos(angle)]])
    np.testing.assert_array_equal(spatial.clean_placement(Ry, np.zeros(3))[0], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    # Beyond the tolerance nothing changes, and a rotation that would stop being orthonormal is kept.
    small = np.array([[1.0, 1e-8, 0.0], [-1e-8, 1.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(spatial.clean_placement(small, np.array([1e-8, 0, 0]))[0], small)
    theta = 1e-5  # cos = 1 - 5e-11 would snap to 1, and 1 with sin = 1e-5 is no longer a rotation
    Rz = np.array([[math.cos(theta), -math.sin(theta), 0.0], [math.sin(theta), math.cos(theta), 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(spatial.clean_placement(Rz, np.zeros(3))[0], Rz)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_cleaned_placements_stay_within_the_tolerance(name):
    model = load_robot(name).model
    joints = spatial.joint_infos(model)
    changed = 0
    for jt in joints:
        placement = model.jointPlacements[jt.index]
        assert np.abs(jt.rotation - placement.rotation).max() <= spatial.PLACEMENT_TOLERANCE
        assert np.abs(jt.translation - placement.translation).max() <= spatial.PLACEMENT_TOLERANCE
        np.testing.assert_allclose(jt.rotation.T @ jt.rotation, np.eye(3), atol=1e-15)
        assert set(np.unique(np.abs(jt.rotation))) <= {0.0, 1.0}  # both arms: signed permutations
        changed += int(np.any(jt.rotation != placement.rotation))
    assert changed > 0  # both URDFs carry rpy = +-pi/2 round-off


def test_inertia_to_parent_is_the_congruence_by_the_motion_transform():
    rng = np.random.default_rng(18)
    for _ in range(3):
        A = rng.standard_normal((6, 6))
        inertia = A @ A.T
        R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        p = rng.standard_normal(3)
        X = np.array(ca.evalf(spatial.motion_transform_matrix(ca.SX(ca.DM(R)), ca.SX(ca.DM(p)))))
        got = np.array(ca.evalf(spatial.inertia_to_parent(ca.SX(ca.DM(inertia)), ca.SX(ca.DM(R)), ca.SX(ca.DM(p)))))
        np.testing.assert_allclose(got, X.T @ inertia @ X, rtol=0, atol=1e-12 * np.abs(inertia).max())


# The instructions of Pinocchio's own algorithms on casadi::SX for the same models with placements
# cleaned as spatial.clean_placement does (benchmarks/case_pinocchio_sx.py, README case 6):
# M_local (CRBA), Cmat (computeCoriolisMatrix), G, aba_local, regressor (computeJointTorqueRegressor).
PINOCCHIO_SX_CLEANED = {
    "ur5": {"M": 405, "B": 3_418, "G": 150, "forward_dynamics": 1_469, "Phi": 2_126},
    "panda": {"M": 888, "B": 4_603, "G": 259, "forward_dynamics": 2_391, "Phi": 2_667},
}


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_instruction_counts_at_most_pinocchio_on_casadi_symbols(name, derived_robot):
    _, dyn = derived_robot(name)
    ours = {"M": dyn.M, "B": dyn.B, "G": dyn.G, "forward_dynamics": dyn.forward_dynamics, "Phi": dyn.regressor.Phi}
    for quantity, reference in PINOCCHIO_SX_CLEANED[name].items():
        assert ours[quantity].n_instructions() <= reference, quantity
    assert dyn.regressor.Phi_dot.n_instructions() <= 2.5 * dyn.regressor.Phi.n_instructions()


# ----------------------------------------------------------------------------------------------
# regressor


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_regressor_reproduces_rnea_and_mixed_identity(name, derived_robot):
    robot, dyn = derived_robot(name)
    reg, oracle = dyn.regressor, oracle_for(robot)
    rng = np.random.default_rng(12)
    assert num(reg.Phi(*random_state(rng, robot.n))).shape == (robot.n, reg.m) == (robot.n, len(reg.alpha))
    for _ in range(8):
        q, v, a = random_state(rng, robot.n)
        assert rel_err(num(reg.Phi(q, v, a)) @ reg.alpha, oracle.rnea(q, v, a)) <= TOL
        # (4): actual position, desired velocity and acceleration.
        _, vd, ad = random_state(rng, robot.n)
        lhs = num(reg.Phi(q, vd, ad)) @ reg.alpha
        rhs = oracle.M(q) @ ad + oracle.C(q, vd) @ vd + oracle.G(q)
        assert rel_err(lhs, rhs) <= TOL
        assert rel_err(lhs, oracle.rnea(q, vd, ad)) <= TOL


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_regressor_has_full_column_rank(name, derived_robot):
    robot, dyn = derived_robot(name)
    reg, oracle = dyn.regressor, oracle_for(robot)
    rng = np.random.default_rng(13)
    samples = [random_state(rng, robot.n) for _ in range(math.ceil(3 * reg.m / robot.n) + 2)]
    Phi_rows = np.vstack([num(reg.Phi(q, v, a)) for q, v, a in samples])
    assert column_rank(Phi_rows) == reg.m
    if robot.parameter_definition is None:
        # The base parameters are minimal: as many as Pinocchio's regressor has independent columns.
        Y_rows = np.vstack([oracle.regressor(q, v, a) for q, v, a in samples])
        assert column_rank(Y_rows) == reg.m


def _free_standard_parameters(robot, reg, rng) -> np.ndarray:
    """A random standard-parameter vector, zero where the robot's parameter definition assumes so."""
    pi = rng.uniform(-2.0, 2.0, len(reg.standard_names))
    if robot.parameter_definition is not None:
        for name in robot.parameter_definition.assumed_zero:
            pi[reg.standard_names.index(name)] = 0.0
    return pi


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_regressor_consistent_with_pinocchio_torque_regressor(name, derived_robot):
    robot, dyn = derived_robot(name)
    reg, oracle = dyn.regressor, oracle_for(robot)
    expected_names = tuple(f"{j}.{p}" for j in robot.joint_names for p in PIN_PARAMETER_ORDER) + tuple(
        f"{j}.J" for j in robot.joint_names
    )
    assert reg.standard_names == expected_names
    assert reg.base_map.shape == (reg.m, len(expected_names))
    pi_true = oracle.standard_parameters()
    assert rel_err(reg.base_map @ pi_true, reg.alpha) <= TOL
    rng = np.random.default_rng(14)
    if robot.parameter_definition is not None:
        for zero in robot.parameter_definition.assumed_zero:
            assert pi_true[reg.standard_names.index(zero)] == pytest.approx(0.0, abs=1e-12)
    for _ in range(6):
        q, v, a = random_state(rng, robot.n)
        Y = oracle.regressor(q, v, a)
        Phi = num(reg.Phi(q, v, a))
        assert rel_err(Phi @ reg.alpha, Y @ pi_true) <= TOL
        for _ in range(3):
            pi = _free_standard_parameters(robot, reg, rng)
            scale = np.linalg.norm(np.abs(Y) @ np.abs(pi))
            assert np.linalg.norm(Phi @ (reg.base_map @ pi) - Y @ pi) <= TOL * scale
            assert rel_err(reg.parameters_of(pi), reg.base_map @ pi) <= 1e-15


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_phi_a_and_alpha_ak(name, derived_robot):
    robot, dyn = derived_robot(name)
    reg = dyn.regressor
    KN = robot.actuators.KN
    a_ak = reg.alpha_ak(KN)
    np.testing.assert_allclose(a_ak, np.concatenate([reg.alpha / k for k in KN]), rtol=1e-15)
    rng = np.random.default_rng(15)
    for _ in range(4):
        q, v, a = random_state(rng, robot.n)
        Phi, Phi_a = num(reg.Phi(q, v, a)), num(reg.Phi_a(q, v, a))
        np.testing.assert_array_equal(Phi_a, block_diag(*[Phi[i : i + 1, :] for i in range(robot.n)]))
        # (5): K_N^-1 Phi alpha = Phi_a alpha_ak.
        assert rel_err(Phi_a @ a_ak, (Phi @ reg.alpha) / KN) <= 1e-12


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_phi_dot_matches_central_differences(name, derived_robot):
    robot, dyn = derived_robot(name)
    reg = dyn.regressor
    rng = np.random.default_rng(16)
    h = 1e-5
    for _ in range(3):
        q_of, qd_of = SineTrajectory(rng, robot.n), SineTrajectory(rng, robot.n, amplitude=1.5)
        t = rng.uniform(0.0, 5.0)

        def args(s):
            return q_of(s), qd_of(s, 1), qd_of(s, 2)  # noqa: B023 - called within this iteration

        exact = (q_of(t), q_of(t, 1), qd_of(t, 1), qd_of(t, 2), qd_of(t, 3))
        for value, derivative in ((reg.Phi, reg.Phi_dot), (reg.Phi_a, reg.Phi_a_dot)):
            fd = (num(value(*args(t + h))) - num(value(*args(t - h)))) / (2 * h)
            analytic = num(derivative(*exact))
            assert analytic.shape == fd.shape
            assert rel_err(analytic, fd) <= 1e-6


# ----------------------------------------------------------------------------------------------
# the paper's benchmark: closed form (27) and alpha (26)

BENCH = dict(l1=0.45, m1=100.0, lc1=0.15, I1=6.25, l2=0.20, m2=25.0, lc2=0.10, I2=0.61, lcl=0.20, Il=7.68)
BENCH_J = (4.77, 3.58)


def paper_alpha(ml: float) -> np.ndarray:
    p = BENCH
    J1, J2 = BENCH_J
    return np.array(
        [
            p["I1"] + p["I2"] + p["Il"] + (p["m2"] + ml) * p["l1"] ** 2 + J1,
            p["I2"] + p["Il"] + J2,
            p["I2"] + p["Il"],
            p["l1"] * (p["m2"] * p["lc2"] + ml * p["lcl"]),
            p["m1"] * p["lc1"] + (p["m2"] + ml) * p["l1"],
            p["m2"] * p["lc2"] + ml * p["lcl"],
        ]
    )


def paper_phi(q, v, a) -> np.ndarray:
    """The closed-form regressor (27) of the two-link benchmark."""
    (q1, q2), (v1, v2), (a1, a2) = q, v, a
    c2, s2 = math.cos(q2), math.sin(q2)
    return np.array(
        [
            [a1, 0.0, a2, c2 * (2 * a1 + a2) - s2 * (v2**2 + 2 * v1 * v2), G0 * math.cos(q1), G0 * math.cos(q1 + q2)],
            [0.0, a2, a1, c2 * a1 + s2 * v1**2, 0.0, G0 * math.cos(q1 + q2)],
        ]
    )


def test_benchmark_phi_is_the_closed_form_27(derived_robot):
    _, dyn = derived_robot("two_link_benchmark")
    reg = dyn.regressor
    assert reg.names == ("alpha1", "alpha2", "alpha3", "alpha4", "alpha5", "alpha6")
    rng = np.random.default_rng(21)
    for _ in range(10):
        q, v, a = random_state(rng, 2)
        np.testing.assert_allclose(num(reg.Phi(q, v, a)), paper_phi(q, v, a), rtol=1e-12, atol=1e-12)


def test_benchmark_alpha_from_physical_parameters(derived_robot):
    robot, dyn = derived_robot("two_link_benchmark")
    reg = dyn.regressor
    np.testing.assert_allclose(reg.alpha, paper_alpha(40.0), rtol=1e-12)
    # The nominal model (20 kg load) through parameters_of on its own standard parameters.
    nominal = robot.nominal_model
    pi_nominal = np.concatenate(
        [np.array(nominal.inertias[i].toDynamicParameters()) for i in range(1, nominal.njoints)]
        + [robot.nominal_actuators.J]
    )
    np.testing.assert_allclose(reg.parameters_of(pi_nominal), paper_alpha(20.0), rtol=1e-12)
    # ... and by loading the arm with a 20 kg load.
    light = derive(load_robot("two_link_benchmark", load_mass=20.0))
    np.testing.assert_allclose(light.regressor.alpha, paper_alpha(20.0), rtol=1e-12)
    # alpha_ak of (5) with the true torque constants K_N = K_e = (25.05, 21.07).
    KN = np.array([25.05, 21.07])
    np.testing.assert_allclose(robot.actuators.KN, KN)
    expected = np.concatenate([paper_alpha(40.0) / KN[0], paper_alpha(40.0) / KN[1]])
    np.testing.assert_allclose(reg.alpha_ak(KN), expected, rtol=1e-12)
    rng = np.random.default_rng(22)
    for _ in range(5):
        q, v, a = random_state(rng, 2)
        lhs = np.linalg.solve(np.diag(KN), paper_phi(q, v, a) @ paper_alpha(40.0))
        assert rel_err(num(reg.Phi_a(q, v, a)) @ reg.alpha_ak(KN), lhs) <= 1e-12


def test_benchmark_dynamics_by_hand():
    """The textbook two-link equations with the paper's table, independent of any model code."""
    robot = load_robot("two_link_benchmark", load_mass=40.0)
    dyn = derive(robot)
    al = paper_alpha(40.0)
    rng = np.random.default_rng(23)
    for _ in range(5):
        q, v, a = random_state(rng, 2)
        assert rel_err(num(dyn.inverse_dynamics(q, v, a)), paper_phi(q, v, a) @ al) <= TOL


# ----------------------------------------------------------------------------------------------
# structural properties


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_skew_symmetry_and_positive_definiteness(name, derived_robot):
    _, dyn = derived_robot(name)
    report = check_skew_symmetry(dyn, samples=40, seed=3)
    assert report.samples == 40
    assert report.relative_residual <= 1e-10
    assert report.skew_symmetric
    assert report.positive_definite and report.min_eigenvalue_M > 0.0


@pytest.mark.parametrize("name", CATALOGUE_ROBOTS)
def test_skew_symmetry_check_detects_a_wrong_coriolis_matrix(name, derived_robot):
    _, dyn = derived_robot(name)
    q, v = ca.SX.sym("q", dyn.n), ca.SX.sym("v", dyn.n)
    wrong = dataclasses.replace(dyn, B=ca.Function("B", [q, v], [2 * dyn.B(q, v)], ["q", "v"], ["B"]))
    report = check_skew_symmetry(wrong, samples=10, seed=4)
    assert not report.skew_symmetric
    assert report.relative_residual > 1e-3


def test_skew_symmetry_rejects_bad_sample_count(derived_robot):
    _, dyn = derived_robot("two_link_benchmark")
    with pytest.raises(ValueError, match="samples"):
        check_skew_symmetry(dyn, samples=0)


# ----------------------------------------------------------------------------------------------
# bad input

GOOD_MOTORS = dict(L=[1e-4, 1e-4], R=[1.0, 1.0], Ke=[2.0, 2.0], KN=[2.0, 2.0], J=[0.1, 0.1])


@pytest.mark.parametrize("field", ["R", "Ke", "KN", "J"])  # L comes first and sets the joint count
def test_actuators_reject_wrong_length(field):
    with pytest.raises(ValueError, match=rf"Actuators\.{field} has 3 values"):
        Actuators(**{**GOOD_MOTORS, field: [1.0, 1.0, 1.0]})


@pytest.mark.parametrize("field", ["L", "R", "Ke", "KN", "J"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_actuators_reject_non_finite(field, bad):
    with pytest.raises(ValueError, match=rf"Actuators\.{field}\b.*finite"):
        Actuators(**{**GOOD_MOTORS, field: [1.0, bad]})


@pytest.mark.parametrize("field", ["L", "R", "Ke", "KN", "J"])
@pytest.mark.parametrize("bad", [0.0, -1.5])
def test_actuators_reject_non_positive(field, bad):
    with pytest.raises(ValueError, match=rf"Actuators\.{field}\b.*positive"):
        Actuators(**{**GOOD_MOTORS, field: [1.0, bad]})


def test_actuators_reject_empty_and_non_numeric():
    with pytest.raises(ValueError, match=r"Actuators\.L"):
        Actuators(**{**GOOD_MOTORS, "L": []})
    with pytest.raises(ValueError, match=r"Actuators\.R"):
        Actuators(**{**GOOD_MOTORS, "R": ["a", "b"]})


def test_actuators_are_validated_copies():
    source = [1.0, 2.0]
    motors = Actuators(**{**GOOD_MOTORS, "R": source})
    source[0] = -1.0
    assert motors.R.tolist() == [1.0, 2.0] and motors.n == 2
    with pytest.raises(ValueError):
        motors.R[0] = 5.0  # read-only
    with pytest.raises(ValueError, match=r"Actuators\.R"):
        motors.replace(R=[1.0, 0.0])
    with pytest.raises(ValueError, match="unknown actuator field"):
        motors.replace(X=[1.0, 1.0])
    np.testing.assert_allclose(motors.scaled(R=0.5).R, [0.5, 1.0])


def test_unknown_robot_lists_valid_names():
    with pytest.raises(ValueError, match="unknown robot") as info:
        load_robot("ur10")
    for name in list_robots():
        assert name in str(info.value)


def test_invalid_override_for_catalogue_robot():
    with pytest.raises(ValueError, match="invalid override") as info:
        load_robot("ur5", load_mass=3.0)
    assert "actuators" in str(info.value)
    with pytest.raises(ValueError, match="invalid override"):
        load_robot("two_link_benchmark", payload=3.0)


@pytest.mark.parametrize("override", ["load_mass", "nominal_load_mass"])
@pytest.mark.parametrize("mass", [-1.0, float("nan")])
def test_benchmark_rejects_bad_load_mass(override, mass):
    with pytest.raises(ValueError, match=override):
        load_robot("two_link_benchmark", **{override: mass})


def test_benchmark_rejects_load_beyond_its_inertia():
    # I_l = 7.68 kg m^2 about joint 2 cannot hold a mass with m l_cl^2 above it.
    with pytest.raises(ValueError, match="load_mass"):
        load_robot("two_link_benchmark", load_mass=200.0)


def test_catalogue_robot_rejects_motors_of_wrong_count():
    with pytest.raises(ValueError, match="joint"):
        load_robot("two_link_benchmark", actuators=Actuators(**{k: [1.0] * 3 for k in GOOD_MOTORS}))


# ----------------------------------------------------------------------------------------------
# URDF files

_INERTIAL = """<inertial><origin xyz="{c}" rpy="{r}"/><mass value="{m}"/>
      <inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial>"""


def _link(name: str, m: float, c: str, r: str = "0 0 0", diag=(0.05, 0.04, 0.03), off=(0.002, -0.001, 0.003)) -> str:
    inertial = _INERTIAL.format(
        c=c, r=r, m=m, ixx=diag[0], iyy=diag[1], izz=diag[2], ixy=off[0], ixz=off[1], iyz=off[2]
    )
    return f'<link name="{name}">{inertial}</link>'


def _joint(name, kind, parent, child, xyz="0 0 0", rpy="0 0 0", axis="0 0 1", limits=True) -> str:
    limit = '<limit lower="-1.5" upper="1.5" effort="100" velocity="3"/>' if limits else ""
    axis_tag = f'<axis xyz="{axis}"/>' if axis else ""
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/>{axis_tag}{limit}</joint>'
    )


def _urdf(tmp_path: Path, body: str, name: str = "test_arm") -> Path:
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<?xml version="1.0"?>\n<robot name="{name}">\n<link name="base_link"/>\n{body}\n</robot>\n')
    return path


def _motors(n: int) -> Actuators:
    return Actuators(L=[2e-4] * n, R=[0.8] * n, Ke=[3.0] * n, KN=[3.0] * n, J=np.linspace(0.05, 0.2, n))


@pytest.fixture()
def small_arm_urdf(tmp_path) -> Path:
    body = "\n".join(
        [
            _link("l1", 2.0, "0.1 0.02 0.15", "0.1 0.2 0.3"),
            _joint("j1", "revolute", "base_link", "l1", "0 0 0.3", "0 0 0", "0 0 1"),
            _link(
                "l2", 1.5, "0.05 -0.03 0.2", "-0.2 0.1 0.4", (0.03, 0.04, 0.02)
            ),  # a physical body (triangle inequality)
            _joint("j2", "revolute", "l1", "l2", "0.05 0 0.3", "0.3 -0.2 0.1", "0 0.6 0.8"),
            _link("l3", 1.0, "0.02 0.04 -0.05", "0 0.3 0", (0.01, 0.02, 0.015), (0.001, 0.0, -0.002)),
            _joint("j3", "prismatic", "l2", "l3", "0.2 0.1 0", "0.1 0 -0.3", "1 0 0"),
            _link("l4", 0.7, "0.0 0.03 0.02", "0.2 0 0.1", (0.008, 0.006, 0.01), (0.0005, 0.0002, -0.0003)),
            _joint("j4", "prismatic", "l3", "l4", "0 0.05 0.1", "0 0.2 0", "0.6 0 -0.8"),
            _link("tool", 0.3, "0.01 0 0.05"),
            _joint("tool_mount", "fixed", "l4", "tool", "0 0 0.08", "0 0.5 0", axis=None, limits=False),
        ]
    )
    return _urdf(tmp_path, body)


def test_urdf_arm_matches_pinocchio(small_arm_urdf):
    motors = _motors(4)
    robot = load_robot(small_arm_urdf, actuators=motors)
    assert robot.n == 4 and robot.joint_names == ("j1", "j2", "j3", "j4")
    assert robot.nominal_actuators is motors
    reference = pin.buildModelFromUrdf(str(small_arm_urdf))
    kinds = [reference.joints[i].shortname() for i in range(1, reference.njoints)]
    assert "JointModelRevoluteUnaligned" in kinds and "JointModelPrismaticUnaligned" in kinds
    assert any(k in ("JointModelPX", "JointModelPY", "JointModelPZ") for k in kinds)
    dyn = derive(robot)
    oracle = PinOracle(reference, motors.J)
    reg = dyn.regressor
    rng = np.random.default_rng(31)
    samples = []
    for _ in range(max(8, math.ceil(3 * reg.m / robot.n))):
        q, v, a = random_state(rng, robot.n)
        samples.append((q, v, a))
    for q, v, a in samples[:8]:
        tau = rng.uniform(-20.0, 20.0, robot.n)
        assert rel_err(num(dyn.M(q)), oracle.M(q)) <= TOL
        assert rel_err(num(dyn.D(q)), oracle.D(q)) <= TOL
        assert rel_err(num(dyn.B(q, v)), oracle.C(q, v)) <= TOL
        assert rel_err(num(dyn.G(q)), oracle.G(q)) <= TOL
        assert rel_err(num(dyn.inverse_dynamics(q, v, a)), oracle.rnea(q, v, a)) <= TOL
        assert rel_err(num(dyn.forward_dynamics(q, v, tau)), oracle.aba(q, v, tau)) <= TOL
        assert rel_err(num(reg.Phi(q, v, a)) @ reg.alpha, oracle.rnea(q, v, a)) <= TOL
        Y = oracle.regressor(q, v, a)
        pi = rng.uniform(-2.0, 2.0, Y.shape[1])
        assert np.linalg.norm(num(reg.Phi(q, v, a)) @ (reg.base_map @ pi) - Y @ pi) <= TOL * np.linalg.norm(
            np.abs(Y) @ np.abs(pi)
        )
    Phi_rows = np.vstack([num(reg.Phi(*s)) for s in samples])
    Y_rows = np.vstack([oracle.regressor(*s) for s in samples])
    assert column_rank(Phi_rows) == reg.m == column_rank(Y_rows)
    report = check_skew_symmetry(dyn, samples=20, seed=5)
    assert report.skew_symmetric and report.positive_definite


@pytest.mark.parametrize(
    "kind, pinocchio_type",
    [("floating", "JointModelFreeFlyer"), ("planar", "JointModelPlanar"), ("continuous", "JointModelRUB")],
)
def test_urdf_with_unsupported_joint(tmp_path, kind, pinocchio_type):
    body = "\n".join(
        [
            _link("l1", 1.0, "0 0 0.1"),
            _joint("j_ok", "revolute", "base_link", "l1", "0 0 0.1"),
            _link("l2", 1.0, "0 0 0.1"),
            _joint("the_odd_joint", kind, "l1", "l2", "0 0 0.2", limits=(kind != "continuous")),
        ]
    )
    path = _urdf(tmp_path, body, name=f"bad_{kind}")
    with pytest.raises(UnsupportedJointError, match=rf"'the_odd_joint'.*{pinocchio_type}"):
        load_robot(path, actuators=_motors(2))


def test_urdf_path_errors(tmp_path, small_arm_urdf):
    with pytest.raises(FileNotFoundError, match="missing.urdf"):
        load_robot(tmp_path / "missing.urdf", actuators=_motors(4))
    with pytest.raises(FileNotFoundError):
        from_urdf(tmp_path / "missing.urdf", _motors(4))
    with pytest.raises(ValueError, match="actuators"):
        load_robot(small_arm_urdf)
    with pytest.raises(TypeError, match="actuators"):
        from_urdf(small_arm_urdf, None)
    with pytest.raises(ValueError, match="4 joints"):
        load_robot(small_arm_urdf, actuators=_motors(3))
    with pytest.raises(ValueError, match="nv=4"):
        load_robot(small_arm_urdf, actuators=_motors(4), nominal_actuators=_motors(5))
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(ValueError, match="could not parse"):
        load_robot(broken, actuators=_motors(1))


def test_a_urdf_never_takes_a_catalogue_robots_name(tmp_path, small_arm_urdf):
    """A file called two_link_benchmark.urdf is not the benchmark: its default scenario, payload and
    structure (looked up by name) must be its own, so it is named urdf_two_link_benchmark."""
    from rled.controllers.parametric import structural_zeros
    from rled.studies.scenario.model import default_scenario

    twin = tmp_path / "two_link_benchmark.urdf"
    twin.write_bytes(small_arm_urdf.read_bytes())
    robot = load_robot(twin, actuators=_motors(4))
    assert robot.name == "urdf_two_link_benchmark" and robot_models.robot_load(robot.name) is None
    assert len(default_scenario(robot).q0) == 4  # before: the paper's two-joint q(0), refused by its own scenario
    structural_zeros(robot_models.derive(robot))  # before: the catalogue arm's 20 parameters against this arm's 40
    with pytest.raises(ValueError, match=r"name='ur5' is a catalogue robot's name.*choose another name"):
        from_urdf(small_arm_urdf, _motors(4), name="ur5")
    assert from_urdf(small_arm_urdf, _motors(4), name="my_arm").name == "my_arm"


def test_parameter_definition_with_dependent_parameters_is_rejected(derived_robot):
    robot, _ = derived_robot("two_link_benchmark")
    base = robot.parameter_definition

    def with_duplicate(kinetic, potential):  # alpha_7 = 2 alpha_6: Phi would not be determined
        alphas = base.expressions(kinetic, potential)
        return [*alphas, 2 * alphas[5]]

    dup = dataclasses.replace(base, names=base.names + ("alpha7",), expressions=with_duplicate)
    with pytest.raises(ValueError, match="linearly dependent"):
        derive(dataclasses.replace(robot, parameter_definition=dup))


def test_parameter_definition_must_determine_the_dynamics(derived_robot):
    robot, _ = derived_robot("two_link_benchmark")
    base = robot.parameter_definition

    def without_alpha5(kinetic, potential):  # drops the gravity parameter of link 1
        alphas = base.expressions(kinetic, potential)
        return alphas[:4] + alphas[5:]

    missing = dataclasses.replace(base, names=base.names[:4] + base.names[5:], expressions=without_alpha5)
    with pytest.raises(ValueError, match="do not determine the dynamics"):
        derive(dataclasses.replace(robot, parameter_definition=missing))

    no_zeros = dataclasses.replace(base, assumed_zero=())  # joint*.my enter gravity: must be declared zero
    with pytest.raises(ValueError, match="do not determine the dynamics"):
        derive(dataclasses.replace(robot, parameter_definition=no_zeros))


@pytest.mark.parametrize("mass", [0.0, 0.5, 30.0, 40.0, 191.0])
def test_benchmark_load_is_the_body_pinocchio_adds_to_link_2(mass):
    """LoadDefinition.standard (float and CasADi) against the load built directly as a Pinocchio
    inertia (mass at l_cl on the link's x axis, inertia I_l about the joint) and against the
    model's body 2 with and without the load."""
    from rled.robot_models.catalogue import BENCHMARK

    load = robot_models.robot_load("two_link_benchmark")
    assert load is not None and robot_models.robot_load("ur5") is None
    lcl, il = BENCHMARK["lcl"], BENCHMARK["Il"]
    izz = il - mass * lcl**2
    direct = pin.Inertia(mass, np.array([lcl, 0.0, 0.0]), np.diag([1e-3 * izz, izz, izz])).toDynamicParameters()
    expected = direct if mass > 0 else np.zeros(10)
    np.testing.assert_allclose(load.standard(mass), expected, rtol=1e-15, atol=1e-15)
    m = ca.SX.sym("m")
    symbolic = ca.Function("load", [m], [ca.vertcat(*load.standard(m))])
    np.testing.assert_allclose(np.array(symbolic(mass)).ravel(), expected, rtol=1e-15, atol=1e-15)
    with_load = model_standard_parameters(robot_models.load_robot("two_link_benchmark", load_mass=mass).model)
    without = model_standard_parameters(robot_models.load_robot("two_link_benchmark", load_mass=0.0).model)
    np.testing.assert_allclose(with_load[10:] - without[10:], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(with_load[:10], without[:10])


@pytest.mark.parametrize("mass", [192.0, 500.0, float("nan")])
def test_benchmark_load_mass_out_of_range_is_refused(mass):
    with pytest.raises(ValueError, match="load mass >= 0 and < 192|finite non-negative"):
        robot_models.load_robot("two_link_benchmark", load_mass=mass)
