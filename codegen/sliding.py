"""A chattering-free hold for switching terms: the step-ahead (implicit) sign.

A robust term ``-rho * sgn(sigma(x))`` held over an explicit step makes a discrete sliding
mode: once on the surface the sign flips every step and ``sigma`` chatters with an amplitude
of order ``rho * dt`` (for the paper's current loop, tens of amperes at dt = 1e-5 s), so the
solution converges only at first order and slowly. The implicit discretisation of the sign
(Acary and Brogliato) replaces ``sgn`` by the value ``s`` in [-1, 1] that brings the surface to
zero at the end of the step when that is reachable, and by +-1 otherwise: on the surface ``s``
is the discrete equivalent control (Filippov's solution), off it the reaching phase of the
sgn law is unchanged. Here the end-of-step surface is predicted by one classical RK4 step with
``s`` held, linearised in ``s`` (it enters the right-hand side affinely; the residual
coupling is through the integration of one step), and each component is solved on its own
diagonal term: ``s_i = clip(-sigma_i(0) / (d sigma_i / d s_i), -1, 1)``.
"""

from __future__ import annotations

from enum import StrEnum

import casadi as ca
import numpy as np

from .schemes import check_decay, exponential_rk4_step


class Switching(StrEnum):
    """How a law's sgn term is held over a step of the simulator."""

    IMPLICIT = "implicit"
    """The step-ahead sign of this module (Filippov's sliding solution; the default)."""
    HELD = "held"
    """Plain sgn at the step start, held over the step (chatters: a reference for comparisons)."""


SWITCHINGS: tuple[str, ...] = tuple(Switching)
"""The switching names, in :class:`Switching`'s order."""


def _check_surface(rhs: ca.Function, surface: ca.Function) -> tuple[int, int]:
    """(nx, ns) of ``rhs(t, x, s)``, after checking that ``surface`` maps x to a sigma like s."""
    nx, ns = rhs.size1_in(1), rhs.size1_in(2)
    if surface.size1_out(0) != ns or surface.size1_in(1) != nx:
        raise ValueError(
            f"surface {surface.name()} maps x[{surface.size1_in(1)}] to sigma[{surface.size1_out(0)}]; "
            f"rhs {rhs.name()} needs x[{nx}] and s[{ns}]"
        )
    return nx, ns


def _rates(decay: np.ndarray | ca.Function, nx: int, p: list[ca.SX]) -> ca.SX | ca.DM:
    """The linear part's rates: numbers (folded in), or ``decay(p) -> lambda`` for rates of the
    run-time parameters ``p`` (``controllers.parametric``)."""
    if isinstance(decay, ca.Function):
        if not p or decay.n_in() != 1 or decay.numel_in(0) != p[0].numel() or decay.numel_out(0) != nx:
            raise ValueError(
                f"decay function {decay.name()} must map the run-time parameters p to lambda[{nx}] "
                "(give the functions' p with parameters=np)"
            )
        return decay(p[0])
    return ca.DM(check_decay(decay, nx))


def _parameters(parameters: int) -> list[ca.SX]:
    """The run-time parameter input of a loop's functions (``controllers.parametric``): [p], or
    nothing for a constant-folded loop (``parameters`` 0)."""
    if isinstance(parameters, bool) or not isinstance(parameters, (int, np.integer)) or parameters < 0:
        raise ValueError(f"parameters={parameters!r} must be the size of p, a whole number >= 0")
    return [ca.SX.sym("p", int(parameters))] if parameters else []


def _phi1(z: ca.SX) -> ca.SX:
    """phi1(z) = expm1(z)/z, 1 at z = 0 (a rate of exactly zero: plain Euler on that row)."""
    nonzero = ca.fabs(z) > 0
    return ca.if_else(nonzero, ca.expm1(z) / ca.if_else(nonzero, z, 1.0), 1.0)


def _step_ahead_sign(
    name: str,
    t: ca.SX,
    x: ca.SX,
    dt: ca.SX,
    p: list[ca.SX],
    sigma_now: ca.SX,
    sigma0: ca.SX,
    sensitivity: ca.SX,
) -> ca.Function:
    """``hold(t, x, dt[, p])``: clip(-sigma0/sensitivity, -1, 1), sgn(sigma) where it is unreachable."""
    tiny = 1e-300
    reachable = ca.fabs(sensitivity) > tiny
    s_eq = -sigma0 / ca.if_else(reachable, sensitivity, 1.0)
    held = ca.if_else(reachable, ca.fmin(ca.fmax(s_eq, -1.0), 1.0), ca.sign(sigma_now))
    return ca.Function(name, [t, x, dt, *p], [held], ["t", "x", "dt", *(["p"] * len(p))], ["s"])


def rk4_step(rhs: ca.Function, t: ca.SX, x: ca.SX, s: ca.SX, dt: ca.SX, p: list[ca.SX] | None = None) -> ca.SX:
    """One classical RK4 step of dx = rhs(t, x, s[, p]) with s held, as an expression."""
    zero = ca.DM.zeros(x.shape[0], 1)
    coef = (1.0, 1.0, 0.5 * dt, dt / 6.0, dt / 3.0, dt / 6.0)  # schemes.coefficients at decay 0
    extra = p or []
    return exponential_rk4_step(lambda tt, xx, ss: rhs(tt, xx, ss, *extra), t, x, s, dt, coef, zero)


def implicit_switching_hold(
    rhs: ca.Function, surface: ca.Function, name: str = "implicit_hold", parameters: int = 0
) -> ca.Function:
    """``hold(t, x, dt) -> s``: the step-ahead sign of ``surface`` for ``rhs(t, x, s)``.

    ``rhs(t, x, s) -> dx`` must be affine in ``s`` with the switching term entering as
    ``-rho * s`` (s = sgn(sigma) pushes sigma towards zero); ``surface(t, x) -> sigma`` has the
    size of ``s``. Where the predicted sensitivity vanishes (rho = 0: the term is off), ``s`` is
    sgn(sigma(t, x)), which then has no effect. ``parameters`` > 0: every function (and the
    hold) takes the run-time parameters p[parameters] as its last input.
    """
    nx, ns = _check_surface(rhs, surface)
    t, dt = ca.SX.sym("t"), ca.SX.sym("dt")
    x, s = ca.SX.sym("x", nx), ca.SX.sym("s", ns)
    p = _parameters(parameters)
    sigma_next = surface(t + dt, rk4_step(rhs, t, x, s, dt, p), *p)
    zero = ca.DM.zeros(ns, 1)
    sigma0 = ca.substitute(sigma_next, s, zero)
    sensitivity = ca.substitute(ca.diag(ca.jacobian(sigma_next, s)), s, zero)
    sigma_now = surface(t, x, *p)
    return _step_ahead_sign(name, t, x, dt, p, sigma_now, sigma0, sensitivity)


def _surface_rates(
    rhs: ca.Function, surface: ca.Function, t: ca.SX, x: ca.SX, weight: ca.SX | ca.DM, p: list[ca.SX]
) -> tuple[ca.SX, ca.SX]:
    """sigma(t, x) and its rates along ``rhs`` (affine in s): column 0 at s = 0, column 1 per unit
    s (all components at once: the structure of :func:`exponential_switching_hold`), the state
    direction weighted row by row by ``weight`` (phi1 for an exponential Euler step, 1 for d/dt);
    ``p``: the run-time parameters every function takes last ([] without them)."""
    ns = rhs.size1_in(2)
    sv = ca.SX.sym("s", ns)
    dx_of_s = rhs(t, x, sv, *p)
    zero = ca.DM.zeros(ns, 1)
    dx0 = ca.substitute(dx_of_s, sv, zero)
    b = ca.substitute(ca.jtimes(dx_of_s, sv, ca.DM.ones(ns, 1)), sv, zero)  # exact: affine in s
    sigma = surface(t, x, *p)
    # one forward sweep in (t, x) along [(1, w*dx0), (0, w*b)]: d sigma/dt at s = 0 and its change
    # per unit s (the time and state directions in one seed give a graph that CSE shrinks by a
    # third against separate t and x derivatives, panda)
    seeds = ca.horzcat(ca.vertcat(1.0, weight * dx0), ca.vertcat(0.0, weight * b))
    return sigma, ca.jtimes(sigma, ca.vertcat(t, x), seeds)


def _exponential_prediction(
    rhs: ca.Function, surface: ca.Function, decay: np.ndarray | ca.Function, parameters: int
) -> tuple[ca.SX, ca.SX, ca.SX, list[ca.SX], ca.SX, ca.SX, ca.SX]:
    """(t, x, dt, p, sigma(t, x), sigma(dt; s = 0), d sigma(dt)/d s): the prediction of
    :func:`exponential_switching_hold` (the exponential Euler step, first order in dt)."""
    nx, _ = _check_surface(rhs, surface)
    t, dt = ca.SX.sym("t"), ca.SX.sym("dt")
    x = ca.SX.sym("x", nx)
    p = _parameters(parameters)
    sigma_now, rate = _surface_rates(rhs, surface, t, x, _phi1(-_rates(decay, nx, p) * dt), p)
    return t, x, dt, p, sigma_now, sigma_now + dt * rate[:, 0], dt * rate[:, 1]


def exponential_switching_hold(
    rhs: ca.Function,
    surface: ca.Function,
    decay: np.ndarray | ca.Function,
    name: str = "exponential_hold",
    parameters: int = 0,
) -> ca.Function:
    """``hold(t, x, dt) -> s``: the step-ahead sign for the exponential scheme of :mod:`codegen.schemes`.

    The surface at the end of the step is predicted by the exponential Euler step
    ``x(dt) ~ x + dt*phi1(-lambda*dt)*rhs(t, x, s)`` (exact on the linear current dynamics)
    and the first-order change of ``sigma`` along it: ``sigma(dt) ~ sigma + dt*d_t sigma
    + J_sigma (x(dt) - x)``. Since ``rhs`` is affine in ``s`` (the switching term enters the
    voltage linearly and the current equation is linear in the voltage), ``sigma(dt)`` is
    affine in ``s``; its sensitivity is taken from the structure, one directional derivative
    along ``rhs(t, x, 1) - rhs(t, x, 0)``, which is the diagonal of ``d sigma(dt)/d s`` when
    ``s_i`` moves only ``sigma_i`` within one step (it does for (15)/(21): ``s_i`` enters
    ``u_i``, which drives ``I_i`` alone, and ``I~ = I - I_d`` with ``I_d`` independent of I).
    Each component is then ``clip(-sigma_i(dt; s=0) / sensitivity_i, -1, 1)``, or
    ``sgn(sigma_i)`` where the sensitivity vanishes (the term is off). The cost is two
    evaluations of ``rhs`` and two directional derivatives of ``surface``: it does not grow
    with the number of switching components. ``parameters`` > 0: every function takes the
    run-time parameters p last, and ``decay`` may be ``decay(p) -> lambda``.
    """
    t, x, dt, p, sigma_now, sigma0, sensitivity = _exponential_prediction(rhs, surface, decay, parameters)
    return _step_ahead_sign(name, t, x, dt, p, sigma_now, sigma0, sensitivity)


def switching_rates(
    rhs: ca.Function,
    switching: ca.Function,
    surface: ca.Function,
    decay: np.ndarray | ca.Function,
    rows: np.ndarray | list[int],
    name: str = "switching_rates",
    parameters: int = 0,
) -> ca.Function:
    """``linear(t, x, dt) -> lambda``: ``decay`` plus the stiffness of a smooth switching term.

    A boundary layer ``s = sat(sigma/epsilon)`` fed back through ``rhs(t, x, s)`` adds to row
    ``rows[i]`` (the state ``s_i`` drives, the current ``I_i``) the rate
    ``-(d rhs_rows[i] / d s_i) * (d s_i / d sigma_i)``: for the paper's law
    ``(rho / L_i) / epsilon`` inside the layer, 0 outside. Frozen over a step, it must already
    be on in a step that enters the layer (a step that jumps from outside into it would
    otherwise meet the whole layer's stiffness explicitly), so the surface at the end of the
    step is predicted by the exponential Euler step (as :func:`exponential_switching_hold`
    does) and where the segment from ``sigma(t)`` to the prediction touches the layer (a sign
    change, or a non-zero slope at either end) the slope is taken at the layer's middle,
    ``sigma = 0``. The structure is the hold's: ``rhs`` affine in ``s``, ``s_i`` and
    ``sigma_i`` depending on the rows through row ``i`` alone with ``d sigma_i/d x_rows[i]
    = 1`` (``I~ = I - I_d``). Negative products (a destabilising feedback) count as 0.
    ``parameters`` > 0: every function takes the run-time parameters p last (``linear`` too).
    """
    nx, ns = rhs.size1_in(1), rhs.size1_in(2)
    rows = [int(r) for r in rows]
    if len(rows) != ns or switching.size1_out(0) != ns or surface.size1_out(0) != ns:
        raise ValueError(
            f"rows has {len(rows)} entries, switching {switching.size1_out(0)} and "
            f"surface {surface.size1_out(0)} outputs; all must match the {ns} "
            f"switching inputs of {rhs.name()}"
        )
    t, x, dt = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("dt")
    p = _parameters(parameters)
    lam0 = _rates(decay, nx, p)
    sv = ca.SX.sym("s", ns)
    dx_of_s = rhs(t, x, sv, *p)
    b = ca.jtimes(dx_of_s, sv, ca.DM.ones(ns, 1))  # exact: rhs is affine in s
    seed = ca.DM.zeros(nx, 1)
    seed[rows] = 1.0

    tangent = ca.jtimes(switching(t, x, *p), x, seed)  # d s_i / d sigma_i at (t, x)

    def slope(at: ca.SX) -> ca.SX:
        return ca.substitute(tangent, x, at)

    sigma0 = surface(t, x, *p)
    phi1 = _phi1(-lam0 * dt)
    s_now = switching(t, x, *p)
    dx = ca.substitute(dx_of_s, sv, s_now)
    b = ca.substitute(b, sv, s_now)
    sigma1 = sigma0 + dt * ca.jtimes(sigma0, t, ca.DM.ones(1, 1)) + ca.jtimes(sigma0, x, dt * phi1 * dx)
    centre = ca.SX(x)
    centre[rows] = x[rows] - sigma0
    k0, kc = slope(x), slope(centre)
    # the segment touches the layer: inside at the start, a sign change, or inside at the end
    # (|sigma1| below the layer's half-width 1/kc for a saturation)
    touches = ca.logic_or(ca.logic_or(k0 > 0, sigma0 * sigma1 <= 0), kc * ca.fabs(sigma1) < 1.0)
    extra = ca.fmax(-b[rows] * ca.if_else(touches, ca.fmax(kc, k0), 0.0), 0.0)
    lam = ca.SX(lam0)
    lam[rows] = lam[rows] + extra
    return ca.Function(name, [t, x, dt, *p], [lam], ["t", "x", "dt", *(["p"] * len(p))], ["lam"])


SLIDING_MARGIN = 0.01
"""A component slides in a step (its switching value is Filippov's equivalent control at every
stage, :func:`equivalent_switched`) when its step-ahead value is interior and the surface is
within this fraction of one step's switching authority (|sigma| <= margin * |d sigma(dt)/d s|);
a component further off with an interior value is entering the surface in this step."""

SPLIT_STEPS = 8
"""Substeps the driver takes for a step in which a component enters its surface
(:func:`filippov_hold`'s last entry; ``ClosedLoopProblem.split``)."""


def filippov_size(ns: int) -> int:
    """Entries of :func:`filippov_hold`'s vector for ``ns`` switching components: [s; sliding; split]."""
    return 2 * ns + 1


def filippov_hold(
    rhs: ca.Function,
    surface: ca.Function,
    decay: np.ndarray | ca.Function,
    name: str = "filippov_hold",
    parameters: int = 0,
) -> ca.Function:
    """``hold(t, x, dt) -> r = [s; sliding; split]`` for :func:`equivalent_switched` (exponential scheme).

    ``s`` is :func:`exponential_switching_hold`'s step-ahead value. ``sliding_i`` is 1 where
    component i is on its surface (``SLIDING_MARGIN``): the step then takes Filippov's
    equivalent control at every stage instead of a value held over the step, which a constant
    cannot follow (the held value leaves I~ off zero by the voltage's drift over the step, of
    order dt^2: 0.1-0.9 A at 5e-5 s on the paper's arm, issue 21). ``split`` is 1 when a
    component with an interior step-ahead value is not yet on its surface: it reaches it within
    the step, whose held value then stands for two modes (sgn, then sliding); the driver takes
    such a step as ``SPLIT_STEPS`` substeps, each with its own hold. ``parameters`` > 0: every
    function (and the hold) takes the run-time parameters p last.
    """
    t, x, dt, p, sigma_now, sigma0, sensitivity = _exponential_prediction(rhs, surface, decay, parameters)
    s = _step_ahead_sign(name, t, x, dt, p, sigma_now, sigma0, sensitivity)(t, x, dt, *p)
    reachable = ca.fabs(sensitivity) > 1e-300
    free = -sigma0 / ca.if_else(reachable, sensitivity, 1.0)
    interior = ca.logic_and(reachable, ca.fabs(free) < 1.0)
    on_surface = ca.fabs(sigma_now) <= SLIDING_MARGIN * ca.fabs(sensitivity)
    sliding = ca.if_else(ca.logic_and(interior, on_surface), 1.0, 0.0)
    entering = ca.if_else(ca.logic_and(interior, ca.logic_not(on_surface)), 1.0, 0.0)
    split = ca.mmax(entering) if entering.numel() else ca.SX(0.0)
    return ca.Function(
        name, [t, x, dt, *p], [ca.vertcat(s, sliding, split)], ["t", "x", "dt", *(["p"] * len(p))], ["r"]
    )


def equivalent_switched(
    f: ca.Function,
    rhs: ca.Function,
    surface: ca.Function,
    decay: np.ndarray | ca.Function,
    rows: np.ndarray | list[int],
    name: str | None = None,
    parameters: int = 0,
) -> ca.Function:
    """``f(t, x, s)`` (the loop's ``rhs_switched`` or ``outputs_switched``) as ``f(t, x, r)`` with
    ``r`` of :func:`filippov_hold`: ``s_i`` is ``r``'s held value, or where ``r`` marks component i
    sliding, Filippov's equivalent control at (t, x).

    ``d sigma/dt = c + B s`` along ``rhs`` (affine in s; B's diagonal by the structure of
    :func:`exponential_switching_hold`); the equivalent control is the s that keeps sigma on zero,
    taken at the state moved onto the surface (rows ``rows[i]``, ``d sigma_i/d x_rows[i] = 1``),
    where c is larger by ``lambda_i * sigma_i`` (the current's own rate R/L, ``decay``; u and I_d
    do not depend on I), so ``d sigma_i/dt = -lambda_i sigma_i`` at any stage: the remainder of a
    step decays at the motor's rate, which the exponential scheme integrates exactly, and on the
    surface the stages follow the sliding motion itself. ``parameters`` > 0: ``f``, ``rhs`` and
    ``surface`` take the run-time parameters p last, and so does the result; ``decay`` may be
    ``decay(p) -> lambda``.
    """
    nx, ns = _check_surface(rhs, surface)
    rows = [int(r) for r in rows]
    if len(rows) != ns or f.size1_in(2) != ns:
        raise ValueError(f"rows has {len(rows)} entries and {f.name()} takes s[{f.size1_in(2)}]; {rhs.name()} has {ns}")
    t, x = ca.SX.sym("t"), ca.SX.sym("x", nx)
    r = ca.SX.sym("r", filippov_size(ns))
    p = _parameters(parameters)
    lam = _rates(decay, nx, p)
    sigma, rate = _surface_rates(rhs, surface, t, x, ca.DM.ones(nx, 1), p)
    gain = rate[:, 1]
    has_gain = ca.fabs(gain) > 1e-300
    s_eq = -(rate[:, 0] + lam[rows] * sigma) / ca.if_else(has_gain, gain, 1.0)
    s_eq = ca.fmin(ca.fmax(s_eq, -1.0), 1.0)
    s = ca.if_else(ca.logic_and(r[ns : 2 * ns] > 0.5, has_gain), s_eq, r[:ns])
    ins = [t, x, r] + (p or [ca.SX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(3, f.n_in())])
    outs = f.call([t, x, s, *ins[3:]])
    names = ["t", "x", "r"] + [f.name_in(k) for k in range(3, f.n_in())]
    return ca.Function(name or f"{f.name()}_filippov", ins, outs, names, [f.name_out(k) for k in range(f.n_out())])
