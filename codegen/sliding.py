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

import casadi as ca


def rk4_step(rhs: ca.Function, t: ca.SX, x: ca.SX, s: ca.SX, dt: ca.SX) -> ca.SX:
    """One classical RK4 step of dx = rhs(t, x, s) with s held, as an expression."""
    half = 0.5 * dt
    k1 = rhs(t, x, s)
    k2 = rhs(t + half, x + half * k1, s)
    k3 = rhs(t + half, x + half * k2, s)
    k4 = rhs(t + dt, x + dt * k3, s)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def implicit_switching_hold(rhs: ca.Function, surface: ca.Function, name: str = "implicit_hold") -> ca.Function:
    """``hold(t, x, dt) -> s``: the step-ahead sign of ``surface`` for ``rhs(t, x, s)``.

    ``rhs(t, x, s) -> dx`` must be affine in ``s`` with the switching term entering as
    ``-rho * s`` (s = sgn(sigma) pushes sigma towards zero); ``surface(t, x) -> sigma`` has the
    size of ``s``. Where the predicted sensitivity vanishes (rho = 0: the term is off), ``s`` is
    sgn(sigma(t, x)), which then has no effect.
    """
    nx, ns = rhs.size1_in(1), rhs.size1_in(2)
    if surface.size1_out(0) != ns or surface.size1_in(1) != nx:
        raise ValueError(
            f"surface {surface.name()} maps x[{surface.size1_in(1)}] to sigma[{surface.size1_out(0)}]; "
            f"rhs {rhs.name()} needs x[{nx}] and s[{ns}]"
        )
    t, dt = ca.SX.sym("t"), ca.SX.sym("dt")
    x, s = ca.SX.sym("x", nx), ca.SX.sym("s", ns)
    sigma_next = surface(t + dt, rk4_step(rhs, t, x, s, dt))
    zero = ca.DM.zeros(ns, 1)
    sigma0 = ca.substitute(sigma_next, s, zero)
    sensitivity = ca.substitute(ca.diag(ca.jacobian(sigma_next, s)), s, zero)
    sigma_now = surface(t, x)
    tiny = 1e-300
    reachable = ca.fabs(sensitivity) > tiny
    s_eq = -sigma0 / ca.if_else(reachable, sensitivity, 1.0)
    held = ca.if_else(reachable, ca.fmin(ca.fmax(s_eq, -1.0), 1.0), ca.sign(sigma_now))
    return ca.Function(name, [t, x, dt], [held], ["t", "x", "dt"], ["s"])
