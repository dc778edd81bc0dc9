"""The linear-in-parameters regressor (4), its base parameters, Phi_a of (5) and the exact Phi_dot."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .robot import ARMATURE_PARAMETER, STANDARD_PARAMETERS, ParameterDefinition

log = logging.getLogger(__name__)

_RANK_TOL = 1e-9  # relative to the largest diagonal entry of R in the pivoted QR
_CLEAN_TOL = 1e-10  # combination coefficients below this are exact zeros up to round-off


def standard_parameter_names(joint_names: tuple[str, ...]) -> tuple[str, ...]:
    """Names of the 10 standard parameters of every body, then the rotor inertia of every joint."""
    bodies = [f"{j}.{p}" for j in joint_names for p in STANDARD_PARAMETERS]
    return tuple(bodies + [f"{j}.{ARMATURE_PARAMETER}" for j in joint_names])


def augment(Phi: ca.SX) -> ca.SX:
    """Phi_a = blockdiag(phi_1^T, ..., phi_n^T) of (5), phi_i^T the i-th row of Phi."""
    return ca.diagcat(*[Phi[i, :] for i in range(Phi.shape[0])])


def alpha_ak(KN: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """alpha_ak = [alpha / k_N1; ...; alpha / k_Nn] of (5), so that K_N^-1 Phi alpha = Phi_a alpha_ak."""
    KN = np.asarray(KN, dtype=float).reshape(-1)
    alpha = np.asarray(alpha, dtype=float).reshape(-1)
    if not np.all(np.isfinite(KN)) or np.any(KN <= 0):
        raise ValueError(f"K_N must be positive and finite, got {KN.tolist()}")
    return np.concatenate([alpha / k for k in KN])


@dataclass(frozen=True, eq=False)
class Regressor:
    """Phi(q, v, a) alpha = M(q) a + B(q, v) v + G(q), with alpha a minimal (base) parameter set.

    ``base_map`` (m x p) maps the p standard parameters (``standard_names``: 10 per body,
    then one rotor inertia per joint) to alpha, so ``alpha = base_map @ pi``.
    """

    Phi: ca.Function  # (q, v, a) -> Phi
    Phi_dot: ca.Function  # (q, dq, v, a, jerk) -> Phi_dot, total time derivative
    Phi_a: ca.Function  # (q, v, a) -> Phi_a
    Phi_a_dot: ca.Function  # (q, dq, v, a, jerk) -> Phi_a_dot
    alpha: np.ndarray
    names: tuple[str, ...]
    standard_names: tuple[str, ...]
    base_map: np.ndarray
    description: tuple[str, ...]  # each base parameter as a combination of standard ones

    @property
    def m(self) -> int:
        """Number of base parameters (columns of Phi)."""
        return len(self.names)

    def alpha_ak(self, KN: np.ndarray, alpha: np.ndarray | None = None) -> np.ndarray:
        """alpha_ak of (5) for torque constants ``KN`` (true alpha unless given)."""
        return alpha_ak(KN, self.alpha if alpha is None else alpha)

    def parameters_of(self, standard_parameters: np.ndarray) -> np.ndarray:
        """alpha for another set of standard parameters of the same structure (e.g. a nominal model)."""
        pi = np.asarray(standard_parameters, dtype=float).reshape(-1)
        if pi.size != self.base_map.shape[1]:
            raise ValueError(f"expected {self.base_map.shape[1]} standard parameters, got {pi.size}")
        return self.base_map @ pi


def _describe(names: tuple[str, ...], row: np.ndarray) -> str:
    terms = []
    for coeff, name in zip(row, names, strict=False):
        if coeff == 0.0:
            continue
        terms.append(name if coeff == 1.0 else f"{coeff:.6g}*{name}")
    return " + ".join(terms) if terms else "0"


def _sample_regressor(Y_fn: ca.Function, n: int, rng: np.random.Generator, samples: int) -> np.ndarray:
    rows = []
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, n)
        v = rng.uniform(-2.0, 2.0, n)
        a = rng.uniform(-5.0, 5.0, n)
        rows.append(np.array(Y_fn(q, v, a)))
    return np.vstack(rows)


def base_parameters_by_qr(Y_samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Independent columns and the base map from a rank-revealing pivoted QR of stacked samples.

    Returns (independent column indices in increasing order, base_map) such that
    Y pi = Y[:, independent] @ (base_map @ pi) for every pi.
    """
    from scipy.linalg import qr  # scipy is a numpy companion; only this function needs it

    _, R, perm = qr(Y_samples, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > _RANK_TOL * diag[0]))
    independent, dependent = perm[:rank], perm[rank:]
    K = np.linalg.solve(R[:rank, :rank], R[:rank, rank:])
    K[np.abs(K) < _CLEAN_TOL] = 0.0
    p = Y_samples.shape[1]
    base_map = np.zeros((rank, p))
    base_map[np.arange(rank), independent] = 1.0
    base_map[:, dependent] = K
    order = np.argsort(independent)
    return independent[order], base_map[order]


def _definition_map(
    definition: ParameterDefinition, standard_names: tuple[str, ...], Y_samples: np.ndarray
) -> np.ndarray:
    """The matrix S (m x 2p) with alpha = S [pi_kinetic; pi_potential], checked to determine Y.

    ``Y_samples`` are stacked samples of [Y_kinetic, Y_potential]; Phi = Y S^+ is the unique
    regressor when S has full row rank and Y (I - S^+ S) = 0 on the parameters not assumed zero.
    """
    kinetic = {name: ca.SX.sym(name) for name in standard_names}
    potential = {name: ca.SX.sym(f"{name}@gravity") for name in standard_names}
    unknown = [name for name in definition.assumed_zero if name not in kinetic]
    if unknown:
        raise ValueError(f"parameter definition assumes unknown standard parameters {unknown} are zero")
    pi = ca.vertcat(*[kinetic[name] for name in standard_names], *[potential[name] for name in standard_names])
    expressions = ca.vertcat(*definition.expressions(kinetic, potential))
    if expressions.shape[0] != len(definition.names):
        raise ValueError(
            f"parameter definition gives {expressions.shape[0]} expressions for {len(definition.names)} names"
        )
    S_sym = ca.jacobian(expressions, pi)
    if ca.depends_on(S_sym, pi):
        raise ValueError("parameter definition is not linear in the standard parameters")
    S = np.array(ca.evalf(S_sym))
    rank = np.linalg.matrix_rank(S)
    if rank < S.shape[0]:
        raise ValueError(
            f"the parameters {definition.names} are linearly dependent (rank {rank} < {S.shape[0]}) even with "
            "kinetic and potential parameters kept apart; Phi would not be determined: remove the redundant ones"
        )
    keep = np.array([name not in definition.assumed_zero for name in standard_names] * 2)
    S_keep = S[:, keep]
    projector = np.eye(S_keep.shape[1]) - np.linalg.pinv(S_keep) @ S_keep
    misfit = np.abs(Y_samples[:, keep] @ projector)
    scale = max(1.0, np.abs(Y_samples).max())
    if misfit.max() > 1e-8 * scale:
        worst = int(np.argmax(misfit.max(axis=0)))
        labels = [f"{name} (kinetic)" for name in standard_names] + [f"{name} (gravity)" for name in standard_names]
        raise ValueError(
            f"the parameters {definition.names} do not determine the dynamics: the direction of "
            f"{np.array(labels)[keep][worst]!r} is missing (residual {misfit.max():.3g}); add it to the "
            "definition or to assumed_zero"
        )
    S[:, ~keep] = 0.0
    return S


def build_regressor(
    joint_names: tuple[str, ...],
    q: ca.SX,
    v: ca.SX,
    a: ca.SX,
    tau_of_parameters: ca.SX,
    parameters: ca.SX,
    true_parameters: np.ndarray,
    definition: ParameterDefinition | None,
    seed: int = 0,
) -> Regressor:
    """Build Phi, Phi_dot, Phi_a, Phi_a_dot and alpha from the symbolic torques tau(q, v, a, pi)."""
    n = q.shape[0]
    standard_names = standard_parameter_names(joint_names)
    Y = ca.jacobian(tau_of_parameters, parameters)  # exact: tau is linear in pi
    rng = np.random.default_rng(seed)
    samples = max(12, 4 * len(standard_names) // n)
    if definition is None:
        Y_fn = ca.Function("Y", [q, v, a], [Y], ["q", "v", "a"], ["Y"])
        independent, base_map = base_parameters_by_qr(_sample_regressor(Y_fn, n, rng, samples))
        Phi = Y[:, [int(i) for i in independent]]
        names = tuple(
            f"{standard_names[i]}*" if np.count_nonzero(base_map[k]) > 1 else standard_names[i]
            for k, i in enumerate(independent)
        )
    else:
        # Kinetic and gravity parts of the regressor, Y = Y(q, v, a) - Y(q, 0, 0) and Y(q, 0, 0).
        zero = ca.DM.zeros(n, 1)
        Y_gravity = ca.substitute(Y, ca.vertcat(v, a), ca.vertcat(zero, zero))
        Y_split = ca.horzcat(Y - Y_gravity, Y_gravity)
        Y_split_fn = ca.Function("Y_split", [q, v, a], [Y_split], ["q", "v", "a"], ["Y"])
        S = _definition_map(definition, standard_names, _sample_regressor(Y_split_fn, n, rng, samples))
        p = len(standard_names)
        base_map = S[:, :p] + S[:, p:]  # both copies are the same physical parameters
        # Phi = Y S^+ (unique: S has full row rank); pinv entries below round-off are exact zeros.
        pinv = np.linalg.pinv(S)
        pinv[np.abs(pinv) < _CLEAN_TOL] = 0.0
        pinv = np.vectorize(lambda x: float(f"{x:.15g}"))(pinv)  # drop LAPACK's last-bit noise
        Phi = ca.mtimes(Y_split, ca.DM(pinv))
        names = definition.names
    Phi = ca.cse(Phi)  # same operations, shared once (also inside Phi_dot and the laws)
    m = len(names)
    alpha = base_map @ true_parameters
    log.debug("regressor: %d standard parameters reduced to %d base parameters", len(standard_names), m)
    dq, jerk = ca.SX.sym("dq", n), ca.SX.sym("jerk", n)
    Phi_dot = ca.cse(ca.jtimes(Phi, ca.vertcat(q, v, a), ca.vertcat(dq, a, jerk)))
    Phi_a, Phi_a_dot = augment(Phi), augment(Phi_dot)
    args, names_in = [q, v, a], ["q", "v", "a"]
    dargs, dnames_in = [q, dq, v, a, jerk], ["q", "dq", "v", "a", "jerk"]
    description = tuple(_describe(standard_names, row) for row in base_map)
    return Regressor(
        Phi=ca.Function("Phi", args, [Phi], names_in, ["Phi"]),
        Phi_dot=ca.Function("Phi_dot", dargs, [Phi_dot], dnames_in, ["Phi_dot"]),
        Phi_a=ca.Function("Phi_a", args, [Phi_a], names_in, ["Phi_a"]),
        Phi_a_dot=ca.Function("Phi_a_dot", dargs, [Phi_a_dot], dnames_in, ["Phi_a_dot"]),
        alpha=alpha,
        names=names,
        standard_names=standard_names,
        base_map=base_map,
        description=description,
    )
