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
from collections.abc import Callable, Sequence
from enum import StrEnum
from typing import Any, Protocol, TypeVar

import numpy as np


class Scheme(StrEnum):
    """The integration schemes of the compiled simulator (values are the CLI's and the files' names)."""

    EXPONENTIAL = "exponential"
    """ETDRK4 with the motors' current rows integrated exactly (the default for sgn laws)."""
    RK4 = "rk4"
    """Classical RK4 (the reference of the order studies)."""
    ADAPTIVE = "adaptive"
    """The Rosenbrock-W method ROS34PW2 with error control (smooth laws, continuous mode;
    ``templates/sim_driver.c``), the currents' Jacobian rows exact in its W matrix."""


SCHEMES: tuple[str, ...] = tuple(Scheme)
"""The scheme names, in :class:`Scheme`'s order (the CLI's choices)."""

COEFFICIENT_ROWS: tuple[str, ...] = ("E", "E2", "A", "F1", "F2", "F3")
"""The per-component coefficients of one step, in the order the C driver reads them."""

_TAYLOR_BELOW = 1.0  # |z| under which phi_k is summed as its series (no cancellation)
_TAYLOR_TERMS = 30


class _Arithmetic(Protocol):
    """What the scheme asks of its operands: NumPy arrays and CasADi expressions alike."""

    def __add__(self, other: Any, /) -> Any: ...
    def __radd__(self, other: Any, /) -> Any: ...
    def __mul__(self, other: Any, /) -> Any: ...
    def __rmul__(self, other: Any, /) -> Any: ...


V = TypeVar("V", bound=_Arithmetic)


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
            math.exp(z),
            math.exp(0.5 * z),
            0.5 * dt * _phi(1, 0.5 * z),
            dt * (p1 - 3.0 * p2 + 4.0 * p3),
            2.0 * dt * (p2 - 2.0 * p3),
            dt * (4.0 * p3 - p2),
        )
        if rate == 0.0:  # exactly RK4, whatever the series' last bit
            out[:, i] = (1.0, 1.0, 0.5 * dt, dt / 6.0, dt / 3.0, dt / 6.0)
    return out


def exponential_rk4_step(
    f: Callable[[Any, V, Any], V],
    t: float | _Arithmetic,
    x: V,
    p: object,
    dt: float | _Arithmetic,
    coef: Sequence[float | _Arithmetic],
    decay: _Arithmetic,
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
        raise ValueError(
            f"decay={lam.tolist()} must be finite and >= 0; it is the diagonal rate "
            "lambda of dx = -lambda*x + N(t, x) (R/L on a motor current, 0 elsewhere)"
        )
    lam.setflags(write=False)
    return lam


class RosenbrockW:
    """A Rosenbrock-W method's table: ``gamma``, ``a`` and ``g`` (strictly lower triangular, s x s),
    ``b`` and the embedded ``b_embedded``. For ``dx = f(t, x)`` and any matrix ``T`` (a W-method
    keeps its order whatever T is; T near the Jacobian's stiff part keeps it stable), stage i is

        (1 - h*gamma*T) K_i = h*f(t + c_i*h, x + sum_j a_ij K_j) + h*T sum_j g_ij K_j,   j < i,

    ``c_i = sum_j a_ij``, and the step is ``x + sum_i b_i K_i`` with the error estimate
    ``sum_i (b_i - b_embedded_i) K_i``. ``templates/sim_driver.c`` runs the adaptive scheme with
    this table (``codegen.simulator`` writes it into the driver's unit)."""

    def __init__(
        self,
        name: str,
        order: int,
        gamma: float,
        a: Sequence[Sequence[float]],
        g: Sequence[Sequence[float]],
        b: Sequence[float],
        b_embedded: Sequence[float],
    ) -> None:
        self.name, self.order, self.gamma = name, order, float(gamma)
        self.a, self.g = np.array(a, dtype=float), np.array(g, dtype=float)
        self.b, self.b_embedded = np.array(b, dtype=float), np.array(b_embedded, dtype=float)
        s = self.b.size
        if self.a.shape != (s, s) or self.g.shape != (s, s) or np.any(np.triu(self.a)) or np.any(np.triu(self.g)):
            raise ValueError(f"{name}: a and g must be strictly lower triangular {s} x {s} tables")
        self.c = self.a.sum(axis=1)
        self.e = self.b - self.b_embedded

    @property
    def stages(self) -> int:
        """The number of stages s of the method (the length of its weights b)."""
        return int(self.b.size)

    def step(
        self, f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray, h: float, T: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step from (t, x) over h with the matrix T (n x n): (x_next, error estimate). NumPy;
        the reference the tests hold the compiled driver to."""
        x = np.asarray(x, dtype=float)
        W = np.eye(x.size) - h * self.gamma * np.asarray(T, dtype=float)
        K = np.zeros((self.stages, x.size))
        for i in range(self.stages):
            y = x + self.a[i, :i] @ K[:i]
            r = h * np.asarray(f(t + self.c[i] * h, y), dtype=float) + h * (T @ (self.g[i, :i] @ K[:i]))
            K[i] = np.linalg.solve(W, r)
        return x + self.b @ K, self.e @ K


ROS34PW2 = RosenbrockW(
    # Rang and Angermann, BIT Numer. Math. 45 (2005) 761-787: order 3 as a W-method, embedded
    # order 2, L-stable and stiffly accurate (b is the last row of a + g).
    "ROS34PW2",
    3,
    0.435866521508459,
    a=[
        [0.0, 0.0, 0.0, 0.0],
        [0.87173304301691801, 0.0, 0.0, 0.0],
        [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ],
    g=[
        [0.0, 0.0, 0.0, 0.0],
        [-0.87173304301691801, 0.0, 0.0, 0.0],
        [-0.90338057013044082, 0.054180672388095326, 0.0, 0.0],
        [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, 0.0],
    ],
    b=[0.24212380706095346, -1.2232505839045147, 1.5452602553351020, 0.435866521508459],
    b_embedded=[0.37810903145819369, -0.096042292212423178, 0.5, 0.2179332607542295],
)
"""The adaptive scheme's method."""


def rosenbrock_c_table(method: RosenbrockW = ROS34PW2) -> str:
    """The method's table as the C declarations ``templates/sim_driver.c`` reads (exact doubles)."""
    s = method.stages

    def row(values: np.ndarray) -> str:
        return "{" + ", ".join(repr(float(v)) for v in values) + "}"

    return "\n".join(
        [
            f"/* {method.name}, from codegen.schemes (the Rosenbrock-W table of the adaptive scheme) */",
            f"#define RLED_ROS_STAGES {s}",
            f"static const casadi_real rled_ros_gamma = {float(method.gamma)!r};",
            f"static const casadi_real rled_ros_a[{s}][{s}] = {{{', '.join(row(r) for r in method.a)}}};",
            f"static const casadi_real rled_ros_g[{s}][{s}] = {{{', '.join(row(r) for r in method.g)}}};",
            f"static const casadi_real rled_ros_c[{s}] = {row(method.c)};",
            f"static const casadi_real rled_ros_b[{s}] = {row(method.b)};",
            f"static const casadi_real rled_ros_e[{s}] = {row(method.e)};",
            f"static const casadi_real rled_sim_w_reuse = {W_REUSE!r}; /* codegen.schemes.W_REUSE */",
        ]
    )


def error_norm(err: np.ndarray, x: np.ndarray, x_next: np.ndarray, rtol: float, atol: float, norm: str) -> float:
    """The size of an error estimate as the driver takes it: ``r_j = |err_j| / (atol + rtol*max(|x_j|,
    |x_next_j|))``, its maximum (``norm="max"``) or root mean square (``"rms"``, cvodes' weighted RMS
    norm); +Inf when not finite."""
    r = np.abs(err) / (atol + rtol * np.maximum(np.abs(x), np.abs(x_next)))
    if not np.all(np.isfinite(r)):
        return math.inf
    return float(np.sqrt(np.mean(r * r))) if norm == "rms" else float(r.max())


def hermite(
    tp: float, xp: np.ndarray, fp: np.ndarray, ta: float, xa: np.ndarray, fa: np.ndarray, t: float
) -> np.ndarray:
    """The cubic Hermite interpolant at ``t`` of a substep from (tp, xp) to (ta, xa) with the slopes
    fp, fa at its ends (Hairer, Norsett, Wanner I, II.6): the adaptive scheme's dense output, in the
    driver's operation order."""
    h, th = ta - tp, (t - tp) / (ta - tp)
    d = xa - xp
    return xp + th * d + th * (th - 1.0) * ((1.0 - 2.0 * th) * d + (th - 1.0) * h * fp + th * h * fa)


W_REUSE = 0.0
"""W's LU taken at a substep hf serves the substeps h with |h - hf| <= W_REUSE*hf: the W matrix
1 - h*gamma*T' with T' = (hf/h)*T (a W-method's order holds for any T'), until T is evaluated again.
0: a new LU whenever the substep changes. Measured on the boundary-layer law with 0.2: the stiff
currents' T' off by up to 20 % takes 4-10x more rejected substeps, more than the 2x2 LU saves."""


def adaptive_run(
    f: Callable[[float, np.ndarray], np.ndarray],
    t_matrix: Callable[[float, np.ndarray], np.ndarray],
    x0: np.ndarray,
    dt: float,
    steps: int,
    rtol: float,
    atol: float,
    h0: float,
    *,
    norm: str = "rms",
    controller: str = "pi",
    dense: bool = True,
    method: RosenbrockW | None = None,
    t_every: int = 4,
) -> tuple[np.ndarray, int, int]:
    """The compiled driver's adaptive loop in NumPy (``templates/sim_driver.c``,
    ``rled_sim_adaptive``), the reference the tests hold it to: from ``x0`` at t = 0 over ``steps``
    grid steps of ``dt`` with the first substep ``h0``, T from ``t_matrix(t, x)`` every ``t_every``
    accepted substeps and after a rejection, W's LU kept while the substep stays within
    :data:`W_REUSE` of the one it was taken at. Returns (states on the grid, accepted, rejected)."""
    method = ROS34PW2 if method is None else method
    safety, grow, shrink = 0.9, 5.0, 0.2
    x = np.asarray(x0, dtype=float).copy()
    out = [x.copy()]
    ta, xa, fa, h = 0.0, x.copy(), None, float(h0)
    # the previous accepted substep (t, x, f) for the dense output; None until the first one
    tp: Any = None
    xp: Any = None
    fp: Any = None
    age, err_prev, accepted, rejected_total = -1, 0.0, 0, 0
    T: Any = None  # the W matrix's T, evaluated at the first substep
    h_lu = 0.0
    for k in range(steps):
        t, tg = k * dt, k * dt + dt
        if not dense:
            ta, xa, fa = t, x.copy(), None
        rejected = False
        while ta < tg:
            rem = tg - ta
            if dense:
                last = abs(h - rem) <= 1e-9 * h
                hh = rem if last else h
            else:
                last = h >= rem * (1.0 - 1e-12)
                hh = rem if last else (0.5 * rem if h > 0.5 * rem else h)
            if rejected or not (0 <= age < t_every):
                T, age, h_lu = np.asarray(t_matrix(ta, xa), dtype=float), 0, 0.0
            if fa is None:
                fa = np.asarray(f(ta, xa), dtype=float)
            h_lu = h_lu if (h_lu > 0 and abs(hh - h_lu) <= W_REUSE * h_lu) else hh
            xn, e = method.step(f, ta, xa, hh, T * (h_lu / hh))
            err = error_norm(e, xa, xn, rtol, atol, norm)
            fac = safety * err ** (-1.0 / 3.0) if err > 0 else grow
            if err <= 1.0:
                if controller == "pi" and not rejected and err_prev > 0 and err > 0.1:
                    fac = safety * err ** (-0.7 / 3.0) * err_prev ** (0.4 / 3.0)
                fac = min(grow, max(shrink, fac))
                tp, xp, fp = ta, xa, fa
                xa, fa, err_prev = xn, None, max(err, 1e-4)
                ta = tg if last else ta + hh
                accepted += 1
                age += 1
                if rejected:
                    fac = min(fac, 1.0)
                h = max(h, hh * fac) if (hh < h and fac >= 1.0) else hh * fac
                rejected = False
            else:
                fac = min(grow, max(shrink, fac))
                rejected_total += 1
                h = hh * min(fac, 0.9)
                rejected = True
        if ta != tg:
            if fa is None:
                fa = np.asarray(f(ta, xa), dtype=float)
            x = hermite(tp, xp, fp, ta, xa, fa, tg)
            h_int, th = ta - tp, (tg - tp) / (ta - tp)
            quad = xp + th * (xa - xp) + th * (th - 1.0) * (h_int * fa - (xa - xp))
            if error_norm(x - quad, xp, xa, rtol, atol, norm) > 1.0:  # not to be trusted: land on tg
                ta, xa, fa = tp, xp, fp
                accepted, rejected_total = accepted - 1, rejected_total + 1
                rejected = False
                while ta < tg:  # the driver's landing substeps (rled_sim_advance with land)
                    rem = tg - ta
                    last = h >= rem * (1.0 - 1e-12)
                    hh = rem if last else (0.5 * rem if h > 0.5 * rem else h)
                    if rejected or not (0 <= age < t_every):
                        T, age, h_lu = np.asarray(t_matrix(ta, xa), dtype=float), 0, 0.0
                    h_lu = h_lu if (h_lu > 0 and abs(hh - h_lu) <= W_REUSE * h_lu) else hh
                    xn, e = method.step(f, ta, xa, hh, T * (h_lu / hh))
                    err = error_norm(e, xa, xn, rtol, atol, norm)
                    fac = safety * err ** (-1.0 / 3.0) if err > 0 else grow
                    if err <= 1.0:
                        if controller == "pi" and not rejected and err_prev > 0 and err > 0.1:
                            fac = safety * err ** (-0.7 / 3.0) * err_prev ** (0.4 / 3.0)
                        fac = min(grow, max(shrink, fac))
                        tp, xp, fp = ta, xa, fa
                        xa, fa, err_prev = xn, None, max(err, 1e-4)
                        ta = tg if last else ta + hh
                        accepted, age = accepted + 1, age + 1
                        if rejected:
                            fac = min(fac, 1.0)
                        h = max(h, hh * fac) if (hh < h and fac >= 1.0) else hh * fac
                        rejected = False
                    else:
                        fac = min(grow, max(shrink, fac))
                        rejected_total += 1
                        h = hh * min(fac, 0.9)
                        rejected = True
        if ta == tg:
            x = xa.copy()
        out.append(x.copy())
    return np.array(out), accepted, rejected_total
