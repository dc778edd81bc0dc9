"""The simulator's one-step scheme, written once: exponential RK4 with a diagonal linear part.

The state obeys ``dx = f(t, x, p) = -lambda * x + N(t, x, p)`` with a constant diagonal
``lambda >= 0`` (``decay``, one rate per component; for the motors' currents of (2),
``L dI/dt = u - R I - K_e dq``, it is ``R/L`` on the current rows and 0 elsewhere). The linear
part is integrated exactly and the rest by the four-stage exponential time differencing scheme
of Cox and Matthews (ETDRK4, J. Comput. Phys. 176, 2002), with ``z = -lambda*dt``:

    Nu = f(t, u) + lambda*u
    a  = E2*u + A*Nu                       E2 = exp(z/2), A = dt/2 * phi1(z/2)
    b  = E2*u + A*Na                       Na = f(t + dt/2, a) + lambda*a
    c  = E2*a + A*(2*Nb - Nu)              Nb = f(t + dt/2, b) + lambda*b
    u+ = E*u + F1*Nu + F2*(Na + Nb) + F3*Nc,   Nc = f(t + dt, c) + lambda*c,  E = exp(z)

    F1 = dt*(phi1 - 3 phi2 + 4 phi3),  F2 = 2 dt*(phi2 - 2 phi3),  F3 = dt*(4 phi3 - phi2)

with ``phi_k`` the usual phi functions at ``z``. For ``lambda = 0`` the coefficients are
exactly ``E = E2 = 1, A = dt/2, F1 = F3 = dt/6, F2 = dt/3`` and the step is the classical RK4
step, which is how the toolkit's RK4 scheme is computed: one code path, here (symbolic and
numeric) and in ``templates/sim_driver.c`` (the same combination, coefficients from
:func:`coefficients`). A constant voltage on a pure R-L circuit is integrated exactly for any
step (N is constant), and the linear part never limits the step's stability.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence, TypeVar

import numpy as np

SCHEMES: tuple[str, ...] = ("exponential", "rk4")
"""``exponential``: ETDRK4 on the motors' current rows (the default); ``rk4``: classical RK4."""

COEFFICIENT_ROWS: tuple[str, ...] = ("E", "E2", "A", "F1", "F2", "F3")
"""The per-component coefficients of one step, in the order the C driver reads them."""

_TAYLOR_BELOW = 1.0  # |z| under which phi_k is summed as its series (no cancellation)
_TAYLOR_TERMS = 30

V = TypeVar("V")


def _phi(k: int, z: float) -> float:
    """phi_k(z) = sum_j z^j / (j + k)!, accurate for every z <= 0."""
    if abs(z) < _TAYLOR_BELOW:
        term, total = 1.0 / math.factorial(k), 0.0
        for j in range(_TAYLOR_TERMS):
            total += term
            term *= z / (j + k + 1)
        return total
    # phi_k(z) = (phi_{k-1}(z) - 1/(k-1)!) / z, phi_0 = exp(z); mild cancellation for |z| >= 1
    value = math.exp(z)
    for j in range(1, k + 1):
        value = (value - 1.0 / math.factorial(j - 1)) / z
    return value


def coefficients(decay: Sequence[float] | np.ndarray, dt: float) -> np.ndarray:
    """The step coefficients, shape (6, n) in the order of :data:`COEFFICIENT_ROWS`."""
    lam = np.asarray(decay, dtype=float).ravel()
    if np.any(~np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"decay={lam.tolist()} must be finite and >= 0 (rates of the linear part)")
    out = np.empty((6, lam.size))
    for i, rate in enumerate(lam):
        z = -rate * dt
        p1, p2, p3 = _phi(1, z), _phi(2, z), _phi(3, z)
        out[:, i] = (
            math.exp(z), math.exp(0.5 * z), 0.5 * dt * _phi(1, 0.5 * z),
            dt * (p1 - 3.0 * p2 + 4.0 * p3), 2.0 * dt * (p2 - 2.0 * p3), dt * (4.0 * p3 - p2),
        )
        if rate == 0.0:  # exactly RK4, whatever the series' last bit
            out[:, i] = (1.0, 1.0, 0.5 * dt, dt / 6.0, dt / 3.0, dt / 6.0)
    return out


def exponential_rk4_step(
    f: Callable[[object, V, object], V], t: object, x: V, p: object, dt: object,
    coef: Sequence[V], decay: V,
) -> V:
    """One step of the scheme above for ``dx = f(t, x, p)`` with ``p`` held over the step.

    Works on NumPy arrays and on CasADi expressions alike (``coef`` rows and ``decay`` of the
    same kind as ``x``); the operation order is the C driver's.
    """
    E, E2, A, F1, F2, F3 = coef
    half = 0.5 * dt
    nu = f(t, x, p) + decay * x
    a = E2 * x + A * nu
    na = f(t + half, a, p) + decay * a
    b = E2 * x + A * na
    nb = f(t + half, b, p) + decay * b
    c = E2 * a + A * (2.0 * nb - nu)
    nc = f(t + dt, c, p) + decay * c
    return E * x + F1 * nu + F2 * (na + nb) + F3 * nc


def check_decay(decay: Sequence[float] | np.ndarray | None, nx: int) -> np.ndarray:
    """``decay`` as a read-only float array of size nx (zeros when None), or ValueError."""
    lam = np.zeros(nx) if decay is None else np.array(decay, dtype=float).ravel()
    if lam.shape != (nx,):
        raise ValueError(f"decay has {lam.size} entries, expected one rate per state (nx = {nx})")
    if np.any(~np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"decay={lam.tolist()} must be finite and >= 0; it is the diagonal rate "
                         "lambda of dx = -lambda*x + N(t, x) (R/L on a motor current, 0 elsewhere)")
    lam.setflags(write=False)
    return lam
