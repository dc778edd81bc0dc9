"""Certification of the paper's conditions for given gains: bounds along the reference,
the Lyapunov functions at t = 0 and the conditions (13), (19), (25)."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..robot_models import Actuators, Dynamics
from .gains import Gains
from .reference import DEFAULT_HORIZON, Reference
from .sampling import WORKSPACE_SAMPLES, evaluate_batch, evaluate_batch_outputs, sample_workspace

TIME_SAMPLES = 201
"""Default number of reference times of the sampled trajectory bounds (:func:`trajectory_bounds`)."""

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# Bounds along the reference: ||B_d||, theta, rho, varrho, sup ||qd'||
# ---------------------------------------------------------------------------------------------


def coriolis_difference(dynamics: Dynamics) -> ca.Function:
    """B_d(q, dqd) of (10): B_d q~' = B(q, q')qd' - B(q, qd')qd', column k = B(q, e_k) qd'."""
    n = dynamics.n
    q, v, dqd = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("dqd", n)
    Bd = ca.jacobian(dynamics.B(q, v) @ dqd, v)  # B is linear in its velocity argument
    return ca.Function("B_d", [q, dqd], [Bd], ["q", "dqd"], ["B_d"])


def regressor_rates(dynamics: Dynamics) -> ca.Function:
    """(q, v, a) -> stacked d(phi_i)/dq (n blocks of m x n): Phi_dot's part proportional to q'."""
    n = dynamics.n
    q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
    Phi = dynamics.regressor.Phi(q, v, a)
    blocks = [ca.jacobian(Phi[i, :].T, q) for i in range(n)]
    return ca.Function("Phi_rates", [q, v, a], [ca.vertcat(*blocks)], ["q", "v", "a"], ["dphi_dq"])


@dataclass(frozen=True)
class TrajectoryBounds:
    """Sampled suprema used by (13), (19), (25) over the workspace and the reference on [0, horizon].

    ``vartheta``: sup ||D_dot(q, v) - B(q, v)|| / ||v|| over sampled directions v;
    ``rho``: sup ||Phi_a(q, qd', qd'')||; ``varrho``: sup of ||Phi_a_dot|| / ||q'|| for the part of
    Phi_a_dot proportional to q' (d(Phi_a)/dq q'); the rest of Phi_a_dot does not vanish at
    q' = 0 (its sup is ``sup_norm_Phi_a_dot_at_rest``), so the paper's ||Phi_a_dot|| <= varrho ||q'||
    cannot hold as stated and ``varrho`` is an optimistic reading. Norms are spectral norms;
    ||Phi_a|| = max_i ||phi_i|| since Phi_a is block diagonal by rows.
    """

    horizon: float
    time_samples: int
    directions: int
    sup_norm_dqd: float
    sup_norm_B_d: float
    vartheta: float
    rho: float
    varrho: float
    sup_norm_Phi_a_dot_at_rest: float


def _directions(n: int, count: int, seed: int) -> np.ndarray:
    if n == 1:
        return np.ones((1, 1))
    if n == 2:
        t = np.linspace(0.0, np.pi, count, endpoint=False)
        return np.stack([np.cos(t), np.sin(t)], axis=1)
    rng = np.random.default_rng(seed)
    u = np.vstack([np.eye(n), rng.standard_normal((count, n))])
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _spectral(X: np.ndarray) -> np.ndarray:
    """Spectral norms of a stack of matrices, via the smaller Gram matrix."""
    Xt = np.swapaxes(X, -1, -2)
    G = X @ Xt if X.shape[-2] <= X.shape[-1] else Xt @ X
    return np.sqrt(np.maximum(np.linalg.eigvalsh(G)[..., -1], 0.0))


def _reference_rows(reference: Reference, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """(qd, dqd, ddqd, dddqd), each len(times) x n."""
    out = evaluate_batch_outputs(reference.function, times[:, None])
    return tuple(o[:, :, 0] for o in out)


def _batches(
    dynamics: Dynamics,
    expression: Callable[[ca.SX], ca.SX],
    reference: Reference,
    horizon: float,
    samples: int,
    time_samples: int,
    seed: int,
) -> Iterator[tuple[np.ndarray, ...]]:
    """Workspace x reference samples: the full product on grids, random (q, t) pairs otherwise.

    On a grid (the quantity depends on at most two joints) every configuration meets every one
    of ``time_samples`` instants. For random workspaces the product adds nothing over as many
    random pairs, so max(1, time_samples // 25) batches of ``samples`` fresh (q, t) pairs are drawn.
    """
    ws = sample_workspace(dynamics, expression, samples, seed)
    if len(ws.joints) <= 2:
        times = np.linspace(0.0, horizon, time_samples)
        rows = _reference_rows(reference, times)
        for k in range(times.size):
            yield (ws.q,) + tuple(np.repeat(r[k][None, :], ws.size, axis=0) for r in rows)
        return
    rng = np.random.default_rng(seed + 1)
    for b in range(max(1, time_samples // 25)):
        qs = ws.q if b == 0 else sample_workspace(dynamics, expression, samples, seed + 1000 + b).q
        times = rng.uniform(0.0, horizon, int(qs.shape[0]))
        yield (qs,) + _reference_rows(reference, times)


def trajectory_bounds(
    dynamics: Dynamics,
    reference: Reference,
    horizon: float = DEFAULT_HORIZON,
    samples: int = WORKSPACE_SAMPLES,
    time_samples: int = TIME_SAMPLES,
    directions: int = 64,
    seed: int = 0,
) -> TrajectoryBounds:
    """Sample the suprema of ||qd'||, ||B_d||, vartheta, rho and varrho (see ``TrajectoryBounds``)."""
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive number of seconds, got {horizon!r}")
    if time_samples < 2:
        raise ValueError(f"time_samples must be at least 2, got {time_samples!r}")
    n = dynamics.n
    dense = _reference_rows(reference, np.linspace(0.0, horizon, max(2001, time_samples)))
    sup_dqd = float(np.linalg.norm(dense[1], axis=1).max())

    v_sym = ca.SX.sym("v", n)
    coriolis = lambda q: dynamics.B(q, v_sym)
    Bd_fn = coriolis_difference(dynamics)
    sup_Bd = 0.0
    for qs, _, dqd, _, _ in _batches(dynamics, coriolis, reference, horizon, samples, time_samples, seed):
        sup_Bd = max(sup_Bd, float(_spectral(evaluate_batch(Bd_fn, qs, dqd)).max()))

    U = _directions(n, directions, seed)
    ws_B = sample_workspace(dynamics, coriolis, samples, seed)
    q_s = ca.SX.sym("q", n)
    diff = ca.Function("D_dot_minus_B", [q_s, v_sym], [dynamics.D_dot(q_s, v_sym) - dynamics.B(q_s, v_sym)])
    theta = 0.0
    for u in U:
        X = evaluate_batch(diff, ws_B.q, np.repeat(u[None, :], ws_B.size, axis=0))
        theta = max(theta, float(_spectral(X).max()))

    reg = dynamics.regressor
    rates = regressor_rates(dynamics)
    m = reg.m
    a_sym = ca.SX.sym("a", n)
    regressor = lambda q: reg.Phi(q, v_sym, a_sym)
    rho = varrho = rest = 0.0
    for qs, _, V, Acc, Jerk in _batches(dynamics, regressor, reference, horizon, samples, time_samples, seed):
        S = qs.shape[0]
        Phi = evaluate_batch(reg.Phi, qs, V, Acc)
        rho = max(rho, float(np.linalg.norm(Phi, axis=2).max()))  # ||Phi_a|| = max_i ||phi_i||
        R = evaluate_batch(rates, qs, V, Acc).reshape(S, n, m, n)
        varrho = max(varrho, float(_spectral(R).max()))
        Phi_dot0 = evaluate_batch(reg.Phi_dot, qs, np.zeros((S, n)), V, Acc, Jerk)
        rest = max(rest, float(np.linalg.norm(Phi_dot0, axis=2).max()))
    return TrajectoryBounds(
        horizon=float(horizon),
        time_samples=int(time_samples),
        directions=int(U.shape[0]),
        sup_norm_dqd=sup_dqd,
        sup_norm_B_d=sup_Bd,
        vartheta=theta,
        rho=rho,
        varrho=varrho,
        sup_norm_Phi_a_dot_at_rest=rest,
    )


# ---------------------------------------------------------------------------------------------
# Lyapunov functions at t = 0 and the conditions (13), (19), (25)
# ---------------------------------------------------------------------------------------------


def motor_mismatch(true: Actuators, nominal: Actuators) -> np.ndarray:
    """delta of (14): ||L - L0||, ||R - R0||, ||K_e - K_e0|| (spectral norms of the diagonal matrices)."""
    return np.array([np.max(np.abs(getattr(true, f) - getattr(nominal, f))) for f in ("L", "R", "Ke")])


def parameter_error(dynamics: Dynamics, alpha_hat: np.ndarray, true: Actuators) -> np.ndarray:
    """alpha~ = alpha_hat - alpha_ak: the estimate against the true parameters absorbed with the true K_N."""
    return np.asarray(alpha_hat, float) - dynamics.regressor.alpha_ak(true.KN)


@dataclass(frozen=True)
class InitialValues:
    """L_a(0) of (28), V(0) of (33) and V(0) of (40) for an initial state.

    ``L_a0_KN_weighted`` uses (1/2 sigma) alpha~^T K_Na alpha~, the weighting under which
    x^T P C Phi_a alpha~ = z^T K_N Phi_a alpha~ is cancelled by the adaptation law (8).
    """

    x0: np.ndarray
    alpha_tilde0: np.ndarray
    Itilde0: np.ndarray
    delta: np.ndarray  # (14): ||L - L0||, ||R - R0||, ||Ke - Ke0||
    delta_hat0: np.ndarray
    L_d0: float
    L_a0: float
    L_a0_KN_weighted: float
    V0: float
    V0_simplified: float  # (40) with delta_3 + zeta_2


def initial_values(
    P0: np.ndarray,
    x0: np.ndarray,
    alpha_tilde0: np.ndarray,
    Itilde0: np.ndarray,
    L: np.ndarray,
    delta: np.ndarray,
    delta_hat0: np.ndarray,
    eta: np.ndarray,
    sigma: float,
    kN: np.ndarray,
    zeta2: float,
) -> InitialValues:
    """Evaluate (28), (33) and (40) (diagonal L given by its entries)."""
    L_d = 0.5 * float(x0 @ P0 @ x0)
    L_a = L_d + float(alpha_tilde0 @ alpha_tilde0) / (2 * sigma)
    m = alpha_tilde0.size // kN.size
    L_aw = L_d + float(alpha_tilde0 @ (np.repeat(kN, m) * alpha_tilde0)) / (2 * sigma)
    current = 0.5 * float(Itilde0 @ (L * Itilde0))
    V = L_a + current + 0.5 * float(np.sum((delta - delta_hat0) ** 2 / eta))
    delta_bar = delta + np.array([0.0, 0.0, zeta2])
    V_bar = L_a + current + 0.5 * float(np.sum((delta_bar - delta_hat0) ** 2 / eta))
    return InitialValues(
        x0=x0,
        alpha_tilde0=alpha_tilde0,
        Itilde0=Itilde0,
        delta=delta,
        delta_hat0=delta_hat0,
        L_d0=L_d,
        L_a0=L_a,
        L_a0_KN_weighted=L_aw,
        V0=V,
        V0_simplified=V_bar,
    )


@dataclass(frozen=True)
class Condition:
    """One stability condition gamma lambda_q > rhs at t = 0, with the terms of its right side."""

    equation: str
    lhs: float
    rhs: float
    holds: bool
    terms: tuple[tuple[str, float], ...]


def stability_condition(
    equation: str,
    gamma: float,
    lambda_q: float,
    lambda_p: float,
    sup_B_d: float,
    vartheta: float,
    sup_dqd: float,
    lyapunov0: float,
    mu: float = 0.0,
) -> Condition:
    """gamma lambda_q > 3 ||B_d|| + mu + 2 vartheta (sup ||qd'|| + sqrt(2 V / lambda_p)) of (13), (19), (25).

    (13) takes mu = 0 and V = L_a; the right side is +inf when lambda_p <= 0.
    """
    lhs = gamma * lambda_q
    radius = math.sqrt(2.0 * lyapunov0 / lambda_p) if lambda_p > 0 else math.inf
    rhs = 3.0 * sup_B_d + mu + 2.0 * vartheta * (sup_dqd + radius)
    terms = (
        ("3 sup||B_d||", 3.0 * sup_B_d),
        ("mu", mu),
        ("2 vartheta sup||qd'||", 2.0 * vartheta * sup_dqd),
        ("2 vartheta sqrt(2 V(0)/lambda_p)", 2.0 * vartheta * radius),
    )
    return Condition(equation, lhs, rhs, bool(lhs > rhs), terms)


@dataclass(frozen=True)
class ActuatorConstants:
    """lambda_r, beta, mu of Theorem 1 and zeta_1, zeta_2, beta_1, mu_1 of Theorem 2 / (43)."""

    lambda_r: float
    alpha_k: float
    alpha_l: float
    beta: float
    mu: float
    zeta1: float
    zeta2: float
    beta1: float
    mu1: float


def actuator_constants(
    R: np.ndarray, Ke: np.ndarray, L: np.ndarray, sigma: float, rho: float, varrho: float, norm_alpha_hat: float
) -> ActuatorConstants:
    """(19): mu = beta^2 / (4 lambda_r), beta = 3 + ||K_e||; (43), (25): zeta_1, zeta_2, mu_1."""
    lam_r = float(np.min(R))
    a_k, a_l = float(np.max(np.abs(Ke))), float(np.max(np.abs(L)))
    beta = 3.0 + a_k
    zeta2 = a_l * varrho * norm_alpha_hat
    zeta1 = zeta2 + 3.0 * a_l * sigma * rho**2
    beta1 = 3.0 + zeta1 + a_k
    return ActuatorConstants(
        lambda_r=lam_r,
        alpha_k=a_k,
        alpha_l=a_l,
        beta=beta,
        mu=beta**2 / (4 * lam_r),
        zeta1=zeta1,
        zeta2=zeta2,
        beta1=beta1,
        mu1=beta1**2 / (4 * lam_r),
    )


def assumption_gamma(gains: Gains) -> tuple[bool, float, float]:
    """gamma >= max{1, kappa}, assumed in (30), (35), (42): (holds, gamma, max{1, kappa})."""
    bound = max(1.0, gains.kappa)
    return bool(gains.gamma >= bound), gains.gamma, bound


__all__ = [
    "ActuatorConstants",
    "Condition",
    "InitialValues",
    "TrajectoryBounds",
    "actuator_constants",
    "assumption_gamma",
    "coriolis_difference",
    "initial_values",
    "motor_mismatch",
    "parameter_error",
    "regressor_rates",
    "stability_condition",
    "trajectory_bounds",
]
