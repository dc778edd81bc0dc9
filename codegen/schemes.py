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
    """Rodas5P with the exact Jacobian, or the Rosenbrock-W method ROS34PW2 with the currents' Jacobian
    rows in its W matrix where the whole Jacobian is costly, with error control (smooth laws,
    continuous mode; ``templates/sim_driver.c``)."""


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


class Rosenbrock:
    """A classical Rosenbrock method in the transformed form of Hairer and Wanner (II, IV.7, (7.25)),
    which takes the exact Jacobian ``J = df/dx(t, x)`` and ``f_t = df/dt(t, x)`` at the step's start
    (its order holds only then, unlike a W-method's). Stage i of a step from (t, x) over h solves

        (1/(h*gamma) - J) U_i = f(t + c_i*h, x + sum_j a_ij U_j) + sum_j (C_ij/h) U_j + d_i*h*f_t,  j < i,

    the step is ``x + sum_i m_i U_i``, the error estimate ``sum_i e_i U_i`` and the dense output at
    ``t + theta*h`` the polynomial ``(1 - theta) x + theta (x+ + (1 - theta)(K_0 + theta (K_1 + theta
    K_2)))`` with ``K = H U`` (``dense``). ``templates/sim_driver.c`` runs the adaptive scheme with
    this table where the problem's ``stiff`` function is the whole Jacobian and f_t."""

    def __init__(
        self,
        name: str,
        order: int,
        embedded_order: int,
        gamma: float,
        a: Sequence[Sequence[float]] | np.ndarray,
        C: Sequence[Sequence[float]] | np.ndarray,
        c: Sequence[float],
        d: Sequence[float],
        m: Sequence[float],
        e: Sequence[float],
        H: Sequence[Sequence[float]],
    ) -> None:
        self.name, self.order, self.embedded_order, self.gamma = name, order, embedded_order, float(gamma)
        self.a, self.C, self.H = (np.array(v, dtype=float) for v in (a, C, H))
        self.c, self.d, self.m, self.e = (np.array(v, dtype=float) for v in (c, d, m, e))
        s = self.c.size
        if self.a.shape != (s, s) or self.C.shape != (s, s) or np.any(np.triu(self.a)) or np.any(np.triu(self.C)):
            raise ValueError(f"{name}: a and C must be strictly lower triangular {s} x {s} tables")
        if self.H.shape != (3, s) or not self.d.size == self.m.size == self.e.size == s:
            raise ValueError(f"{name}: d, m, e need {s} entries and H 3 rows of {s}")

    @property
    def stages(self) -> int:
        """The number of stages s of the method (the length of its nodes c)."""
        return int(self.c.size)

    def step(
        self,
        f: Callable[[float, np.ndarray], np.ndarray],
        t: float,
        x: np.ndarray,
        h: float,
        J: np.ndarray,
        f_t: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step from (t, x) over h with the Jacobian J and f_t at (t, x): (x_next, error estimate,
        the stages U, shape (stages, n)). NumPy; the reference the tests hold the compiled driver to."""
        x = np.asarray(x, dtype=float)
        W = np.eye(x.size) / (h * self.gamma) - np.asarray(J, dtype=float)
        U = np.zeros((self.stages, x.size))
        for i in range(self.stages):
            y = x + self.a[i, :i] @ U[:i]
            r = np.asarray(f(t + self.c[i] * h, y), dtype=float) + (self.C[i, :i] @ U[:i]) / h
            U[i] = np.linalg.solve(W, r + self.d[i] * h * np.asarray(f_t, dtype=float))
        return x + self.m @ U, self.e @ U, U

    def dense(self, x: np.ndarray, x_next: np.ndarray, U: np.ndarray, theta: float) -> np.ndarray:
        """The step's dense output at ``t + theta*h`` (0 <= theta <= 1) from its stages U."""
        K = self.H @ U
        return (1.0 - theta) * x + theta * (x_next + (1.0 - theta) * (K[0] + theta * (K[1] + theta * K[2])))


def _rodas5p() -> Rosenbrock:
    """Rodas5P (Steinebach, "Construction of Rosenbrock-Wanner method Rodas5P and numerical
    benchmarks within the Julia Differential Equations package", BIT Numer. Math. 63, 2023): order 5,
    embedded order 4, 8 stages, L-stable and stiffly accurate (the last stages at c = 1 and m the last
    row of a plus the last stage), dense output of order 4; the coefficients as OrdinaryDiffEq
    publishes them."""
    s = 8
    a, C = np.zeros((s, s)), np.zeros((s, s))
    a[1, :1] = [3.0]
    a[2, :2] = [2.849394379747939, 0.45842242204463923]
    a[3, :3] = [-6.954028509809101, 2.489845061869568, -10.358996098473584]
    a[4, :4] = [2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641]
    a[5, :5] = [-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256, 0.030198172008377946]
    a[6, :5], a[6, 5] = a[5, :5], 1.0
    a[7, :6], a[7, 6] = a[6, :6], 1.0
    C[1, :1] = [-14.155112264123755]
    C[2, :2] = [-17.97296035885952, -2.859693295451294]
    C[3, :3] = [147.12150275711716, -1.41221402718213, 71.68940251302358]
    C[4, :4] = [165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306]
    C[5, :5] = [24.854864614690072, -3.0009227002832186, 47.4931110020768, 5.5814197821558125, -0.6610691825249471]
    C[6, :6] = [
        30.91273214028599,
        -3.1208243349937974,
        77.79954646070892,
        34.28646028294783,
        -19.097331116725623,
        -28.087943162872662,
    ]
    C[7, :7] = [
        37.80277123390563,
        -3.2571969029072276,
        112.26918849496327,
        66.9347231244047,
        -40.06618937091002,
        -54.66780262877968,
        -9.48861652309627,
    ]
    gamma = 0.21193756319429014
    return Rosenbrock(
        "Rodas5P",
        5,
        4,
        gamma,
        a,
        C,
        c=[0.0, 0.6358126895828704, 0.4095798393397535, 0.9769306725060716, 0.4288403609558664, 1.0, 1.0, 1.0],
        d=[gamma, -0.42387512638858027, -0.3384627126235924, 1.8046452872882734, 2.325825639765069, 0.0, 0.0, 0.0],
        m=[*a[7, :7], 1.0],
        e=[0.0] * 7 + [1.0],
        H=[
            [
                25.948786856663858,
                -2.5579724845846235,
                10.433815404888879,
                -2.3679251022685204,
                0.524948541321073,
                1.1241088310450404,
                0.4272876194431874,
                -0.17202221070155493,
            ],
            [
                -9.91568850695171,
                -0.9689944594115154,
                3.0438037242978453,
                -24.495224566215796,
                20.176138334709044,
                15.98066361424651,
                -6.789040303419874,
                -6.710236069923372,
            ],
            [
                11.419903575922262,
                2.8879645146136994,
                72.92137995996029,
                80.12511834622643,
                -52.072871366152654,
                -59.78993625266729,
                -0.15582684282751913,
                4.883087185713722,
            ],
        ],
    )


RODAS5P = _rodas5p()
"""The adaptive scheme's method where the whole Jacobian is affordable (two-link arm)."""


def step_exponents(order_of_estimate: int) -> tuple[float, float, float]:
    """The step controller's exponents for an error estimate of local order q + 1 (q the embedded
    order): the elementary 1/(q+1) and Gustafsson's PI 0.7/(q+1), 0.4/(q+1) (Hairer, Wanner II, IV.8)."""
    q1 = float(order_of_estimate + 1)
    return 1.0 / q1, 0.7 / q1, 0.4 / q1


ADAPTIVE_METHODS: dict[str, RosenbrockW | Rosenbrock] = {"ros34pw2": ROS34PW2, "rodas5p": RODAS5P}
"""The adaptive scheme's methods by name (``ClosedLoopProblem.method``)."""


def _c_row(values: np.ndarray) -> str:
    return "{" + ", ".join(repr(float(v)) for v in values) + "}"


def _c_matrix(values: np.ndarray) -> str:
    return "{" + ", ".join(_c_row(r) for r in values) + "}"


def rosenbrock_c_table(method: RosenbrockW | Rosenbrock = ROS34PW2) -> str:
    """The method's table as the C declarations ``templates/sim_driver.c`` reads (exact doubles):
    ``rled_ros_*`` for a W-method, ``rled_rod_*`` for a classical Rosenbrock method, and the step
    controller's exponents (:func:`step_exponents`) for either."""
    s = method.stages
    real = "static const casadi_real"
    if isinstance(method, Rosenbrock):
        q = method.embedded_order
        lines = [
            f"/* {method.name}, from codegen.schemes (the Rosenbrock table of the adaptive scheme) */",
            f"{real} rled_rod_gamma = {method.gamma!r};",
            f"{real} rled_rod_a[{s}][{s}] = {_c_matrix(method.a)};",
            f"{real} rled_rod_C[{s}][{s}] = {_c_matrix(method.C)};",
            f"{real} rled_rod_c[{s}] = {_c_row(method.c)};",
            f"{real} rled_rod_d[{s}] = {_c_row(method.d)};",
            f"{real} rled_rod_m[{s}] = {_c_row(method.m)};",
            f"{real} rled_rod_e[{s}] = {_c_row(method.e)};",
            f"{real} rled_rod_H[3][{s}] = {_c_matrix(method.H)};",
        ]
    else:
        q = method.order - 1
        lines = [
            f"/* {method.name}, from codegen.schemes (the Rosenbrock-W table of the adaptive scheme) */",
            f"#define RLED_ROS_STAGES {s}",
            f"{real} rled_ros_gamma = {float(method.gamma)!r};",
            f"{real} rled_ros_a[{s}][{s}] = {_c_matrix(method.a)};",
            f"{real} rled_ros_g[{s}][{s}] = {_c_matrix(method.g)};",
            f"{real} rled_ros_c[{s}] = {_c_row(method.c)};",
            f"{real} rled_ros_b[{s}] = {_c_row(method.b)};",
            f"{real} rled_ros_e[{s}] = {_c_row(method.e)};",
            f"{real} rled_sim_w_reuse = {W_REUSE!r}; /* codegen.schemes.W_REUSE */",
        ]
    elementary, pi_err, pi_prev = step_exponents(q)
    return "\n".join(
        [
            *lines,
            f"{real} rled_step_exp = {elementary!r}; /* the step controller's exponents, schemes.step_exponents */",
            f"{real} rled_step_pi_err = {pi_err!r};",
            f"{real} rled_step_pi_prev = {pi_prev!r};",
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

    def advance(tg: float, land: bool) -> None:
        """Accepted substeps from (ta, xa) to ``tg``: the last one may pass it when the dense output
        serves (``dense`` and not ``land``), else they land on it (the driver's rled_sim_advance)."""
        nonlocal ta, xa, fa, h, tp, xp, fp, age, err_prev, accepted, rejected_total, T, h_lu
        rejected = False
        while ta < tg:
            rem = tg - ta
            if dense and not land:
                last = abs(h - rem) <= 1e-9 * h
                hh = rem if last else h
            else:
                last = h >= rem * (1.0 - 1e-12)
                hh = rem if last else (0.5 * rem if h > 0.5 * rem else h)
            if rejected or not (0 <= age < t_every):
                T, age, h_lu = np.asarray(t_matrix(ta, xa), dtype=float), 0, 0.0
            if fa is None and not land:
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

    for k in range(steps):
        t, tg = k * dt, k * dt + dt
        if not dense:
            ta, xa, fa = t, x.copy(), None
        advance(tg, land=False)
        if ta != tg:
            if fa is None:
                fa = np.asarray(f(ta, xa), dtype=float)
            x = hermite(tp, xp, fp, ta, xa, fa, tg)
            h_int, th = ta - tp, (tg - tp) / (ta - tp)
            quad = xp + th * (xa - xp) + th * (th - 1.0) * (h_int * fa - (xa - xp))
            if error_norm(x - quad, xp, xa, rtol, atol, norm) > 1.0:  # not to be trusted: land on tg
                ta, xa, fa = tp, xp, fp
                accepted, rejected_total = accepted - 1, rejected_total + 1
                advance(tg, land=True)
        if ta == tg:
            x = xa.copy()
        out.append(x.copy())
    return np.array(out), accepted, rejected_total
