"""The two-link closed loop written out by hand in plain NumPy: the baseline of case 1.

Nothing here comes from the toolkit: the dynamics are the closed form (27) of the paper's
Section IV arm, the law is (6)-(9) with (15)-(18) (full), (20)-(24) (simplified) or the
torque-level baseline u = R0 I_d + Ke0 q' (PAPER_NOTES), the feedforward derivative of the full
law uses a hand-derived closed form of Phi_dot, and the time step is the simulator's scheme:

* sgn laws: the step-ahead (implicit) sign of ``rled.codegen.sliding``,
  ``s_i = clip(-sigma_i(0) / (d sigma_i / d s_i), -1, 1)`` with ``sigma(s)`` the surface
  I~ = I - I_d at the end of one RK4 step with ``s`` held. The derivative is taken by the
  complex-step method (one complex RK4 step per joint; exact to round-off because every
  operation on the path is analytic, the norms included: ``sqrt(v @ v)``, never ``abs``),
  so the rule is the same as the compiled one, not an approximation of it;
* then one classical RK4 step with ``s`` held (torque-level: plain RK4, no switching).

``switching="held"`` gives the other scheme of ``rled.studies.simulate.law_simulator.problem_of``: plain sgn(I~) at the
start of the step, held over it (one RK4 step per step; chatters on the surface).

The per-step cost is therefore three RK4 steps (12 right-hand sides) for the sgn laws, as in
the compiled hold (one RK4 for sigma(0) plus its forward sensitivity in two directions,
then the step) -- the same arithmetic, written the way a NumPy user would.
"""

from __future__ import annotations

import math

import numpy as np

from rled.codegen.sliding import Switching
from rled.controllers import law_spec

G = 9.81
DEG = math.pi / 180.0

# Section IV (PAPER_NOTES.md): inertias about the joint axes; true load 40 kg.
L1, M1, LC1, I1 = 0.45, 100.0, 0.15, 6.25
M2, LC2, I2 = 25.0, 0.10, 0.61
ML, LCL, IL = 40.0, 0.20, 7.68
J = (4.77, 3.58)

# Motors: true and nominal.
L_TRUE, R_TRUE = np.array([8e-5, 8e-5]), np.array([1.5, 1.5])
KE_TRUE = np.array([25.05, 21.07])
KN_TRUE = KE_TRUE.copy()
L0, R0, KE0 = np.array([5e-5, 5e-5]), np.array([1.0, 1.0]), np.array([16.53, 14.54])

# Gains of Section IV.
KAPPA, GAMMA, SIGMA = 8.0, math.sqrt(10.0), 0.2
GAMMA2 = GAMMA**2
GAMMA_DIAG = np.array([15.0, 15.0])
ETA = np.array([1e-11, 1e-6, 1e-6])
DELTA_HAT0 = np.array([8e-5, 1.0, 10.0])
ALPHA_HAT0 = np.array([1.0657, 0.3575, 0.1888, 0.1051, 2.1869, 2.2911, 1.2297, 0.4125, 0.2179, 0.1213, 2.5234, 2.6434])

# Reference q_id = -90 deg + 52.5 deg (1 - cos 1.26 t).
REF_A, REF_W = 52.5 * DEG, 1.26

LAWS = ("full", "simplified", "torque_level")
COMPLEX_STEP = 1e-30


def true_alpha(ml: float = ML) -> np.ndarray:
    """alpha_1..alpha_6 of (26) from the physical parameters (link 2 carries the load)."""
    return np.array(
        [
            I1 + I2 + IL + L1**2 * (M2 + ml) + J[0],
            I2 + IL + J[1],
            I2 + IL,
            L1 * (M2 * LC2 + ml * LCL),
            M1 * LC1 + L1 * (M2 + ml),
            M2 * LC2 + ml * LCL,
        ]
    )


ALPHA = true_alpha()


def reference(t):
    """q_d and its first three derivatives (both joints follow the same curve)."""
    c, s = np.cos(REF_W * t), np.sin(REF_W * t)
    one = np.ones(2)
    qd = (-90.0 * DEG + REF_A * (1.0 - c)) * one
    dqd = (REF_A * REF_W * s) * one
    ddqd = (REF_A * REF_W**2 * c) * one
    dddqd = (-REF_A * REF_W**3 * s) * one
    return qd, dqd, ddqd, dddqd


def phi(q, v, a):
    """The closed-form regressor (27): Phi(q, v, a) alpha = M(q) a + B(q, v) v + G(q)."""
    q1, q2 = q[0], q[1]
    v1, v2 = v[0], v[1]
    a1, a2 = a[0], a[1]
    c2, s2 = np.cos(q2), np.sin(q2)
    g12 = G * np.cos(q1 + q2)
    return np.array(
        [
            [a1, 0.0 * a1, a2, c2 * (2.0 * a1 + a2) - s2 * (v2 * v2 + 2.0 * v1 * v2), G * np.cos(q1), g12],
            [0.0 * a1, a2, a1, c2 * a1 + s2 * v1 * v1, 0.0 * a1, g12],
        ]
    )


def phi_dot(q, dq, v, a, j):
    """Total time derivative of Phi(q, q_d', q_d'') along the motion, by hand from (27).

    d/dt with q' = dq (measured), v' = a, a' = j (the reference's third derivative).
    """
    q1, q2 = q[0], q[1]
    dq1, dq2 = dq[0], dq[1]
    v1, v2 = v[0], v[1]
    a1, a2 = a[0], a[1]
    j1, j2 = j[0], j[1]
    c2, s2 = np.cos(q2), np.sin(q2)
    s1, s12 = np.sin(q1), np.sin(q1 + q2)
    d12 = -G * s12 * (dq1 + dq2)
    r14 = (
        -s2 * dq2 * (2.0 * a1 + a2)
        + c2 * (2.0 * j1 + j2)
        - c2 * dq2 * (v2 * v2 + 2.0 * v1 * v2)
        - s2 * (2.0 * v2 * a2 + 2.0 * a1 * v2 + 2.0 * v1 * a2)
    )
    r24 = -s2 * dq2 * a1 + c2 * j1 + c2 * dq2 * v1 * v1 + 2.0 * s2 * v1 * a1
    z = 0.0 * j1
    return np.array(
        [
            [j1, z, j2, r14, -G * s1 * dq1, d12],
            [z, j2, j1, r24, z, d12],
        ]
    )


def augment(P):
    """Phi_a = blockdiag(phi_1^T, phi_2^T) of (5)."""
    out = np.zeros((2, 12), dtype=P.dtype)
    out[0, :6] = P[0]
    out[1, 6:] = P[1]
    return out


def plant_acceleration(q, dq, tau, alpha=ALPHA):
    """(1) with the true parameters: M(q) q'' = tau - B(q, q') q' - G(q), M = D + J from (27)."""
    a1, a2, a3, a4, a5, a6 = alpha
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    m11 = a1 + 2.0 * a4 * c2
    m12 = a3 + a4 * c2
    m22 = a2
    h = a4 * s2
    bq1 = -h * (2.0 * dq[0] * dq[1] + dq[1] * dq[1])
    bq2 = h * dq[0] * dq[0]
    g12 = a6 * G * np.cos(q[0] + q[1])
    r1 = tau[0] - bq1 - (a5 * G * np.cos(q[0]) + g12)
    r2 = tau[1] - bq2 - g12
    det = m11 * m22 - m12 * m12
    return np.array([(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det])


def _norm(v):
    """Euclidean norm that stays analytic for complex-step differentiation."""
    return np.sqrt(v @ v)


class TwoLinkNumpy:
    """The closed loop of one law over x = [q, dq, I, nu, alpha_hat(12), delta_hat(3)]."""

    def __init__(self, law: str, switching: str = "implicit"):
        if law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {law!r}")
        if switching not in (Switching.IMPLICIT, Switching.HELD):
            raise ValueError(f"switching must be 'implicit' or 'held', got {switching!r}")
        self.law = law
        self.rule = switching
        self.spec = law_spec(law)
        self.switching = self.spec.switches
        self.nx = 23 if self.switching else 20

    def initial_state(self, q0) -> np.ndarray:
        """x(0) for q(0) = q0, q'(0) = 0, I(0) = 0, w(0) = 0."""
        q0 = np.asarray(q0, float)
        qd0 = reference(0.0)[0]
        parts = [q0, np.zeros(2), np.zeros(2), -GAMMA2 * (q0 - qd0), ALPHA_HAT0]
        if self.switching:
            parts.append(DELTA_HAT0)
        return np.concatenate(parts)

    def _manipulator(self, t, x):
        q, dq = x[0:2], x[2:4]
        nu, ah = x[6:8], x[8:20]
        qd, dqd, ddqd, dddqd = reference(t)
        e, de = q - qd, dq - dqd
        w = nu + GAMMA2 * e
        Pa = augment(phi(q, dqd, ddqd))
        Id = Pa @ ah - GAMMA2 * GAMMA_DIAG * (w + KAPPA * e)  # (6)
        return q, dq, qd, dqd, ddqd, dddqd, e, de, w, Pa, ah, nu, Id

    def surface(self, t, x):
        """I~ = I - I_d."""
        return x[4:6] - self._manipulator(t, x)[-1]

    def rhs(self, t, x, s):
        """dx for the held switching vector s (ignored by the torque-level law)."""
        q, dq, qd, dqd, ddqd, dddqd, e, de, w, Pa, ah, nu, Id = self._manipulator(t, x)
        current = x[4:6]
        dnu = -2.0 * GAMMA * (nu + GAMMA2 * e)  # (7) through nu = w - gamma^2 q~
        z = de - w / GAMMA + (KAPPA / GAMMA) * e  # (9)
        dah = -SIGMA * (Pa.T @ z)  # (8)
        if not self.spec.switches:
            u = R0 * Id + KE0 * dq
            dxc = (dnu, dah)
        else:
            dw = -2.0 * GAMMA * w + GAMMA2 * de
            dI_m = -GAMMA2 * GAMMA_DIAG * (dw + KAPPA * de)  # (20)
            if self.spec.exact_dId:
                Pa_dot = augment(phi_dot(q, dq, dqd, ddqd, dddqd))
                dId = dI_m + Pa_dot @ ah + Pa @ dah
            else:
                dId = dI_m
            dh = x[20:23]
            norms = np.array([_norm(dId), _norm(Id), _norm(dqd)])
            u = L0 * dId + R0 * Id + KE0 * dqd - (dh @ norms) * s  # (15) / (21)
            ddh = ETA * norms * _norm(current - Id)  # (16)-(18) / (22)-(24)
            dxc = (dnu, dah, ddh)
        ddq = plant_acceleration(q, dq, KN_TRUE * current)
        dI = (u - R_TRUE * current - KE_TRUE * dq) / L_TRUE  # (2), true motors
        return np.concatenate((dq, ddq, dI, *dxc))

    def rk4(self, t, x, s, dt):
        """One classical RK4 step with s held."""
        half = 0.5 * dt
        k1 = self.rhs(t, x, s)
        k2 = self.rhs(t + half, x + half * k1, s)
        k3 = self.rhs(t + half, x + half * k2, s)
        k4 = self.rhs(t + dt, x + dt * k3, s)
        return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def hold(self, t, x, dt):
        """The step-ahead sign: s_i = clip(-sigma_i(0) / sigma_i'(0), -1, 1), sgn if unreachable."""
        sigma0 = np.empty(2)
        sens = np.empty(2)
        for i in range(2):
            s = np.zeros(2, dtype=complex)
            s[i] = 1j * COMPLEX_STEP
            sigma = self.surface(t + dt, self.rk4(t, x, s, dt))
            sigma0[i] = sigma[i].real
            sens[i] = sigma[i].imag / COMPLEX_STEP
        reachable = np.abs(sens) > 1e-300
        s_eq = -sigma0 / np.where(reachable, sens, 1.0)
        return np.where(reachable, np.clip(s_eq, -1.0, 1.0), np.sign(self.surface(t, x)))

    def step(self, t, x, dt):
        """One step of the simulator's scheme."""
        if not self.switching:
            return self.rk4(t, x, None, dt)
        if self.rule == Switching.HELD:  # plain sgn(I~) at the step start (problem_of(..., "held"))
            return self.rk4(t, x, np.sign(self.surface(t, x)), dt)
        return self.rk4(t, x, self.hold(t, x, dt), dt)

    def simulate(self, x0, steps: int, dt: float, t0: float = 0.0) -> np.ndarray:
        """States x_0 .. x_steps (t_k = t0 + k dt, no accumulated round-off)."""
        out = np.empty((steps + 1, x0.size))
        x = np.array(x0, float)
        out[0] = x
        for k in range(steps):
            x = self.step(t0 + k * dt, x, dt)
            out[k + 1] = x
        return out
