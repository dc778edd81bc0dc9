"""Design of gains for the paper's conditions (13), (19), (25): the largest certified admissible region.

The search: kappa, gamma, Gamma (one entry per joint) and sigma, with the assumption of (30), (35),
(42) gamma >= max{1, kappa} built into the parametrisation (gamma = max{1, kappa} e^t, t >= 0), all
in log scale within ``GainBox``, by SciPy's differential evolution. Its objective is the worst
(over the three conditions) of log(level / V(0)): the admissible level of
``controllers.certified.admissible_level`` over the scenario's own L_a(0) or V(0). The ratio, not the
level alone, because the level is measured in units of the Lyapunov function, which itself changes
with the gains (P's block kappa gamma^2 K_N Gamma weighs the initial position error); ratio > 1
means the scenario's initial state is inside the certified region. During the search lambda_p and
lambda_q come from NumPy eigenvalues over sampled configurations (a surrogate: fast, not a
proof); the gains it returns are then certified by branch-and-bound
(``controllers.certified.certify``), and only that certificate is reported as the result. The
suprema along the reference do not depend on the gains and are certified once.

What it does not do in general: prove that no gains in the box work when the search finds none (a
global optimiser's failure is not a proof of emptiness). ``emptiness`` gives the one certified
argument it has: a necessary condition that fails over the whole gain box (see there); the result
says "proved" only when that argument holds, and otherwise "none found by the search".
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from flint import arb

from ..robot_models import Dynamics
from . import certified as C
from . import lyapunov as ly
from .gains import Gains
from .intervals import lower, upper
from .reference import Reference

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GainBox:
    """Search ranges (inclusive) of kappa, gamma, each Gamma entry and sigma."""

    kappa: tuple[float, float] = (1e-2, 1e2)
    gamma_max: float = 1e4
    Gamma: tuple[float, float] = (1e-2, 1e5)
    sigma: tuple[float, float] = (1e-3, 1e4)

    def __post_init__(self) -> None:
        for name in ("kappa", "Gamma", "sigma"):
            lo, hi = getattr(self, name)
            if not (0 < lo < hi and math.isfinite(hi)):
                raise ValueError(f"GainBox.{name} must be 0 < low < high, got {(lo, hi)}")
        if not (self.gamma_max > max(1.0, self.kappa[0])):
            raise ValueError(f"GainBox.gamma_max={self.gamma_max} leaves no gamma >= max(1, kappa)")


@dataclass(frozen=True)
class InitialData:
    """What L_a(0), V(0) of (28), (33), (40) need besides the gains, at the scenario's t = 0.

    ``q_err0`` = q(0) - q_d(0) (with q'(0) - qd'(0) = 0 and w(0) = 0 the state is x0 = [0, 0, q_err0]),
    ``M0`` = M(q(0)), ``phi_alpha0`` = Phi_a alpha_hat_ak(0) (so I_d(0) = phi_alpha0 - gamma^2 kappa Gamma q_err0
    and I~(0) = -I_d(0) with I(0) = 0), ``alpha_tilde0``, ``L`` (diagonal of the inductances),
    ``delta`` of (14), ``delta_hat0``, ``eta``, ``zeta2`` (for (40)), ``dq_err0`` = q'(0) - qd'(0).
    """

    q_err0: np.ndarray
    dq_err0: np.ndarray
    M0: np.ndarray
    phi_alpha0: np.ndarray
    alpha_tilde0: np.ndarray
    L: np.ndarray
    delta: np.ndarray
    delta_hat0: np.ndarray
    eta: np.ndarray
    zeta2: float

    def values(self, KN: np.ndarray, Gamma: np.ndarray, gamma: float, kappa: float, sigma: float) -> dict[str, float]:
        """L_a(0), V(0) and V(0) of (40) for the gains: {"13": ..., "19": ..., "25": ...}."""
        n = self.q_err0.size
        x0 = np.concatenate([self.dq_err0, np.zeros(n), self.q_err0])
        P0 = ly.matrix_P(self.M0, KN, Gamma, gamma, kappa)
        L_a = 0.5 * float(x0 @ P0 @ x0) + float(self.alpha_tilde0 @ self.alpha_tilde0) / (2 * sigma)
        Id0 = self.phi_alpha0 - gamma**2 * kappa * np.asarray(Gamma) * self.q_err0
        current = 0.5 * float(Id0 @ (self.L * Id0))
        V = L_a + current + 0.5 * float(np.sum((self.delta - self.delta_hat0) ** 2 / self.eta))
        bar = self.delta + np.array([0.0, 0.0, self.zeta2])
        V_bar = L_a + current + 0.5 * float(np.sum((bar - self.delta_hat0) ** 2 / self.eta))
        return {"13": L_a, "19": V, "25": V_bar}


@dataclass(frozen=True)
class Emptiness:
    """Whether the necessary condition of (13), (19), (25) fails for every gain set of the box.

    Each condition needs margin > 0 for some initial state, so at least
    gamma lambda_q > 3 sup||B_d|| + 2 vartheta sup||qd'|| ((19), (25) add mu >= 0 on the right).
    ``lhs_upper`` bounds gamma lambda_q = inf_q lambda_min(Q(q)) from above over the whole gain box,
    ``rhs_lower`` the right side from below; ``proved`` = lhs_upper <= rhs_lower.
    """

    proved: bool
    lhs_upper: float
    rhs_lower: float

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {"proved_none_exist": self.proved, "lhs_upper": self.lhs_upper, "rhs_lower": self.rhs_lower}


def emptiness(box: GainBox, bounds: C.CertifiedBounds, KN: np.ndarray, lambda_min_M_upper: float) -> Emptiness:
    """The certified argument that no gains in ``box`` satisfy (13), (19) or (25) for any initial state.

    gamma lambda_q = inf_q lambda_min(Q(q)) with the recomputed Q of (11)-(12),
    Q = [[(gamma - kappa/gamma) M, -M, 0], [-M, gamma K, 0], [0, 0, kappa^2 gamma K]], K = K_N Gamma, is at
    most any Rayleigh quotient: of (u, 0, 0) with u the eigenvector of lambda_min(M(q0)),
    (gamma - kappa/gamma) lambda_min(M(q0)); of (0, e_j, 0), gamma K_j; of (0, 0, e_j), kappa^2 gamma K_j.
    Over the box (gamma <= gamma_max, kappa and Gamma within their ranges) each is at most its value at
    the box's extreme corner, so gamma lambda_q <= min of the three maxima; ``lambda_min_M_upper`` is
    a certified upper bound of lambda_min(M(q0)) at some q0 (the inner end of its enclosure). The right
    side is bounded below by the attained (inner) ends of the certified suprema. Ball arithmetic.
    """
    a = lambda x: arb(float(x))
    k_min = a(float(np.min(np.asarray(KN, float)))) * a(box.Gamma[1])
    g = a(box.gamma_max)
    lhs = min(
        (g - a(box.kappa[0]) / g) * a(lambda_min_M_upper),
        g * k_min,
        a(box.kappa[1]) ** 2 * g * k_min,
        key=lambda v: upper(v),
    )
    rhs = 3 * a(bounds.sup_norm_B_d.lower) + 2 * a(bounds.vartheta.lower) * a(bounds.sup_norm_dqd.lower)
    lu, rl = upper(lhs), lower(rhs)
    return Emptiness(bool(lu <= rl), lu, rl)


@dataclass(frozen=True)
class DesignResult:
    """The gains found, their certificate and the search's surrogate score.

    ``found``: every condition's certified margin is positive (the admissible region is non-empty
    for all three); ``certificate.levels`` carry the region (V(0) below the level) and the
    scenario's own values. ``empty``: the certified argument of ``emptiness`` over the gain box
    (``empty.proved`` True only when it proves that no gains in the box work).
    """

    gains: Gains
    certificate: C.Certificate
    surrogate_score: float
    evaluations: int
    found: bool
    gain_box: GainBox
    empty: Emptiness

    @property
    def verdict(self) -> str:
        """ "found", "proved none exist within the gain box" or "none found by the search"."""
        if self.found:
            return "found"
        return "proved none exist within the gain box" if self.empty.proved else "none found by the search"

    def as_dict(self) -> dict[str, object]:
        """Plain values for JSON."""
        return {
            "gains": self.gains.as_dict(),
            "found": self.found,
            "verdict": self.verdict,
            "emptiness": self.empty.as_dict(),
            "surrogate_score_log_level_over_V0": self.surrogate_score,
            "evaluations": self.evaluations,
            "gain_box": {
                "kappa": list(self.gain_box.kappa),
                "gamma_max": self.gain_box.gamma_max,
                "Gamma": list(self.gain_box.Gamma),
                "sigma": list(self.gain_box.sigma),
            },
            "certificate": self.certificate.as_dict(),
        }


def _decode(theta: np.ndarray, n: int) -> tuple[float, float, np.ndarray, float]:
    kappa = math.exp(theta[0])
    gamma = max(1.0, kappa) * math.exp(theta[1])
    Gamma = np.exp(theta[2 : 2 + n])
    sigma = math.exp(theta[2 + n])
    return kappa, gamma, Gamma, sigma


def design(
    dynamics: Dynamics,
    bounds: C.CertifiedBounds,
    data: InitialData,
    base: Gains,
    KN: np.ndarray,
    R: np.ndarray,
    Ke: np.ndarray,
    L: np.ndarray,
    norm_alpha_hat0: float,
    reference: Reference,
    horizon: float,
    box: GainBox | None = None,
    samples: int = 721,
    seed: int = 0,
    maxiter: int = 60,
    gap: float = 0.01,
    budget: int = 2000,
    progress: Callable[[int], None] | None = None,
) -> DesignResult:
    """Search the gains (module doc) and certify the best."""
    from scipy.optimize import differential_evolution

    from .sampling import mass_matrices, sample_workspace

    box = box or GainBox()
    n = dynamics.n
    ws = sample_workspace(dynamics, dynamics.M, samples, seed)
    Ms = mass_matrices(dynamics, ws)
    b = bounds
    mu, _ = C.actuator_mu(R, Ke, L, 1.0, b.rho.upper, b.varrho.upper, norm_alpha_hat0)  # mu does not depend on sigma
    head0 = 3 * b.sup_norm_B_d.upper + 2 * b.vartheta.upper * b.sup_norm_dqd.upper
    theta_max = b.vartheta.upper
    evaluations = 0

    def score(theta: np.ndarray) -> float:
        nonlocal evaluations
        evaluations += 1
        kappa, gamma, Gamma, sigma = _decode(theta, n)
        if gamma > box.gamma_max:
            return 1e6 + gamma
        lp = float(np.linalg.eigvalsh(ly.matrix_P(Ms, KN, Gamma, gamma, kappa))[:, 0].min())
        lq = float(np.linalg.eigvalsh(ly.matrix_Q(Ms, KN, Gamma, gamma, kappa))[:, 0].min()) / gamma
        _, mu1_s = C.actuator_mu(R, Ke, L, sigma, b.rho.upper, b.varrho.upper, norm_alpha_hat0)
        values = data.values(KN, Gamma, gamma, kappa, sigma)
        worst = math.inf
        for eq, m_ in (("13", 0.0), ("19", mu), ("25", mu1_s)):
            margin = gamma * lq - head0 - m_
            if margin <= 0 or lp <= 0:
                return 1e3 - margin / max(1.0, head0 + m_)  # infeasible: push towards a positive margin
            level = lp * margin**2 / (8 * theta_max**2) if theta_max > 0 else math.inf
            worst = min(worst, math.log(level / values[eq]) if values[eq] > 0 else math.inf)
        return -worst

    lb = [math.log(box.kappa[0]), 0.0] + [math.log(box.Gamma[0])] * n + [math.log(box.sigma[0])]
    ub = [math.log(box.kappa[1]), math.log(box.gamma_max)] + [math.log(box.Gamma[1])] * n + [math.log(box.sigma[1])]
    res = differential_evolution(
        score, list(zip(lb, ub)), seed=seed, maxiter=maxiter, popsize=15, tol=1e-8, polish=True
    )
    kappa, gamma, Gamma, sigma = _decode(res.x, n)
    gains = base.replace(kappa=kappa, gamma=gamma, Gamma=Gamma, sigma=sigma)
    log.info("design: surrogate score %.4g after %d evaluations: %s", -res.fun, evaluations, gains.as_dict())
    values = data.values(KN, Gamma, gamma, kappa, sigma)
    cert = C.certify(
        dynamics,
        KN,
        Gamma,
        gamma,
        kappa,
        sigma,
        reference,
        horizon,
        R,
        Ke,
        L,
        norm_alpha_hat0,
        values,
        gap=gap,
        budget=budget,
        progress=progress,
        bounds=bounds,
    )
    found = all(lv.margin > 0 for lv in cert.levels) and bool(
        cert.positivity.P_definite.holds and cert.positivity.Q_definite.holds
    )
    empty = emptiness(box, bounds, KN, cert.positivity.M_range.lambda_min.upper)
    return DesignResult(gains, cert, float(-res.fun), evaluations, found, box, empty)


__all__ = ["DesignResult", "Emptiness", "GainBox", "InitialData", "design", "emptiness"]
