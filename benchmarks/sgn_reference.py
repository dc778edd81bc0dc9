"""The exact references of the five laws: a three-mode, event-driven Filippov solution for sgn(I~).

Issue 21 asks that the sgn laws be measured like the smooth ones, against a reference that does
not share the simulator's discretisation of the switching term. This module writes that
reference from the physics, not from ``codegen.sliding``:

* A closed loop ``dx = f(t, x, s)`` whose switching vector ``s`` stands for sgn(sigma) of the
  surface ``sigma(t, x)`` (for (15) and (21): sigma = I~ = I - I_d, s entering the voltage as
  ``-rho * s``). Each component is in one of three modes: sign +1 (sigma > 0, s_i = +1), sign -1
  (sigma < 0, s_i = -1) or sliding (sigma_i = 0, s_i the equivalent value of Filippov's
  solution: the one that keeps d sigma_i/dt = 0).
* Since f is affine in s, d sigma/dt = c(t, x) + B(t, x) s exactly (c and B by automatic
  differentiation of sigma along f); the sliding components solve
  ``B_SS s_S = -(c_S + B_SO s_O)`` with the other components at their signs.
* Within a mode combination the right-hand side is smooth: SciPy's Radau (rtol 1e-11, the exact
  Jacobian) integrates it, and the mode changes are its events: sigma_i crossing zero in a sign
  mode (then sliding if the equivalent s_i lies in [-1, 1], the opposite sign otherwise), the
  equivalent s_i leaving [-1, 1] in the sliding mode (then the sign of s_i). On entering the
  sliding mode the component is put on the surface exactly (the event is located to round-off).

The smooth laws (the torque-level readings, a boundary layer) have no mode: their reference is
Radau at the same tolerance on the loop's own ``rhs`` (:func:`smooth_reference`).

    python -m benchmarks.sgn_accuracy            # the issue-21 table (benchmarks/README.md)
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

log = logging.getLogger(__name__)

SLIDING = 0
"""The mode of a component on its surface (the others are +1 and -1, the sign of s)."""

REFERENCE_RTOL = 1e-11
"""Radau's tolerance for every reference (relative, and absolute on every state row)."""


@dataclass
class ReferenceRun:
    """A reference trajectory at the requested times, with the mode changes it went through."""

    t: np.ndarray
    x: np.ndarray
    events: list[tuple[float, int, int, int]] = field(default_factory=list)  # (t, component, old, new)
    nfev: int = 0
    seconds: float = 0.0

    def modes_at(self, t: float, initial: tuple[int, ...]) -> tuple[int, ...]:
        """The mode of every component at time ``t`` (after the events up to it)."""
        modes = list(initial)
        for te, i, _, new in self.events:
            if te <= t:
                modes[i] = new
        return tuple(modes)


@dataclass
class _Mode:
    """The smooth right-hand side, its Jacobian and the event functions of one mode combination."""

    rhs: ca.Function  # (t, x) -> dx
    jac: ca.Function  # (t, x) -> d dx / dx
    watch: ca.Function  # (t, x) -> [sigma; s_eq] (s_eq: the equivalent s of every component)


class ThreeModeReference:
    """Filippov's solution of ``dx = rhs_switched(t, x, s)`` with ``s = sgn(surface(t, x))``.

    ``rows[i]`` is the state row that moves ``sigma_i`` with unit slope (the current I_i for
    sigma = I - I_d); it puts a component exactly on its surface when it starts sliding.
    The mode combinations' functions are built on first use (3^n of them at most).
    """

    def __init__(self, rhs_switched: ca.Function, surface: ca.Function, rows: list[int]) -> None:
        self.nx = rhs_switched.size1_in(1)
        self.ns = rhs_switched.size1_in(2)
        if surface.size1_out(0) != self.ns or len(rows) != self.ns:
            raise ValueError(
                f"surface gives {surface.size1_out(0)} values and rows has {len(rows)}; "
                f"{rhs_switched.name()} has {self.ns} switching inputs"
            )
        self.rows = list(rows)
        t, x, s = ca.SX.sym("t"), ca.SX.sym("x", self.nx), ca.SX.sym("s", self.ns)
        f = rhs_switched(t, x, s)
        sigma = surface(t, x)
        # d sigma/dt along f: exact, and affine in s because f is
        dsigma = ca.jtimes(sigma, t, ca.DM.ones(1, 1)) + ca.jtimes(sigma, x, f)
        zero = ca.DM.zeros(self.ns, 1)
        self._sym = (t, x, s, f, sigma, ca.substitute(dsigma, s, zero), ca.substitute(ca.jacobian(dsigma, s), s, zero))
        self._modes: dict[tuple[int, ...], _Mode] = {}
        self.sigma = ca.Function("sigma", [t, x], [sigma])

    def _mode(self, modes: tuple[int, ...]) -> _Mode:
        if modes in self._modes:
            return self._modes[modes]
        t, x, s, f, sigma, c, B = self._sym
        sliding = [i for i, m in enumerate(modes) if m == SLIDING]
        signed = [i for i, m in enumerate(modes) if m != SLIDING]
        s_val = ca.SX.zeros(self.ns, 1)
        for i in signed:
            s_val[i] = float(modes[i])
        # the equivalent s of every component for the signs held elsewhere (Filippov):
        # d sigma_i/dt = c_i + sum_j B_ij s_j = 0 for the sliding set, solved jointly
        s_eq = ca.SX.zeros(self.ns, 1)
        if sliding:
            rhs_known = c[sliding] + (B[sliding, signed] @ s_val[signed] if signed else 0)
            s_slide = ca.solve(B[sliding, sliding], -rhs_known)
            for k, i in enumerate(sliding):
                s_val[i] = s_slide[k]
        for i in range(self.ns):  # what a component alone would need to stay on its surface
            others = c[i] + sum(B[i, j] * s_val[j] for j in range(self.ns) if j != i)
            s_eq[i] = -others / B[i, i]
        dx = ca.substitute(f, s, s_val)
        label = "".join({1: "p", -1: "m", 0: "s"}[m] for m in modes)
        mode = _Mode(
            rhs=ca.Function(f"rhs_{label}", [t, x], [dx]),
            jac=ca.Function(f"jac_{label}", [t, x], [ca.jacobian(dx, x)]),
            watch=ca.Function(f"watch_{label}", [t, x], [ca.vertcat(sigma, s_eq)]),
        )
        self._modes[modes] = mode
        return mode

    def initial_modes(self, t0: float, x0: np.ndarray) -> tuple[int, ...]:
        """The sign of sigma(0), or sliding where sigma(0) = 0 and the equivalent s lies in [-1, 1]."""
        sigma = np.array(self.sigma(t0, x0)).ravel()
        modes = tuple(int(np.sign(v)) if v != 0 else SLIDING for v in sigma)
        return self._settle(t0, x0, modes)

    def _settle(self, t: float, x: np.ndarray, modes: tuple[int, ...]) -> tuple[int, ...]:
        """Fix the modes of the components on their surface: sliding while their equivalent s lies
        in [-1, 1], else the sign the equivalent s has (the component leaves on that side)."""
        for _ in range(3 * self.ns + 1):
            watch = np.array(self._mode(modes).watch(t, x)).ravel()
            s_eq = watch[self.ns :]
            changed = list(modes)
            for i, m in enumerate(modes):
                if m == SLIDING and abs(s_eq[i]) > 1.0:
                    changed[i] = int(np.sign(s_eq[i]))
            if tuple(changed) == modes:
                return modes
            modes = tuple(changed)
        return modes

    def run(
        self,
        x0: np.ndarray,
        t_eval: np.ndarray,
        rtol: float = REFERENCE_RTOL,
        atol: float | np.ndarray = REFERENCE_RTOL,
        max_events: int = 100_000,
    ) -> ReferenceRun:
        """The solution at ``t_eval`` (increasing, from x0 at ``t_eval[0]``)."""
        start = time.process_time()
        t_eval = np.asarray(t_eval, dtype=float)
        t, x = float(t_eval[0]), np.asarray(x0, dtype=float).copy()
        t_end = float(t_eval[-1])
        modes = self.initial_modes(t, x)
        out = np.full((t_eval.size, self.nx), np.nan)
        out[0] = x
        done = 1
        events: list[tuple[float, int, int, int]] = []
        nfev = 0
        while t < t_end:
            if len(events) > max_events:
                raise RuntimeError(f"more than {max_events} mode changes by t = {t:.6g} s (Zeno?)")
            mode = self._mode(modes)
            ev_funcs = self._events(mode, modes)
            sol = solve_ivp(
                lambda tt, xx, m=mode: np.array(m.rhs(tt, xx)).ravel(),
                (t, t_end),
                x,
                method="Radau",
                rtol=rtol,
                atol=atol,
                jac=lambda tt, xx, m=mode: np.nan_to_num(np.array(m.jac(tt, xx))),  # |I~| at 0: subgradient 0
                events=ev_funcs,
                dense_output=True,
            )
            nfev += sol.nfev + sol.njev
            if sol.status < 0:
                raise RuntimeError(f"Radau failed at t = {sol.t[-1]:.6g} s in modes {modes}: {sol.message}")
            t_stop = float(sol.t[-1])
            take = (t_eval[done:] <= t_stop) if sol.status == 1 else np.ones(t_eval.size - done, bool)
            k = int(np.count_nonzero(take))
            if k:
                out[done : done + k] = sol.sol(t_eval[done : done + k]).T
                done += k
            t, x = t_stop, np.asarray(sol.y[:, -1], dtype=float).copy()
            if sol.status != 1:
                break
            fired = [j for j, te in enumerate(sol.t_events) if te.size]
            new = list(modes)
            for j in fired:
                i, kind = divmod(j, 2)
                if modes[i] == SLIDING:
                    new[i] = 1 if kind == 0 else -1  # s_eq reached +1 (kind 0) or -1 (kind 1)
                else:
                    new[i] = SLIDING
                    x[self.rows[i]] -= float(np.array(self.sigma(t, x)).ravel()[i])  # exactly on sigma_i = 0
            settled = self._settle(t, x, tuple(new))
            for i, (old, m) in enumerate(zip(modes, settled, strict=True)):
                if old != m:
                    events.append((t, i, old, m))
            if settled == modes:
                raise RuntimeError(f"an event at t = {t:.9g} s changed no mode ({modes}); events {fired}")
            modes = settled
        if done < t_eval.size:
            out[done:] = x
        return ReferenceRun(t=t_eval, x=out, events=events, nfev=nfev, seconds=time.process_time() - start)

    def _events(self, mode: _Mode, modes: tuple[int, ...]) -> list:
        """Two event functions per component: sigma_i reaching 0 in a sign mode (the second never
        fires), s_eq_i reaching +1 and -1 in the sliding mode."""
        ns = self.ns

        def watch(t: float, x: np.ndarray) -> np.ndarray:
            return np.array(mode.watch(t, x)).ravel()

        funcs = []
        for i, m in enumerate(modes):
            if m == SLIDING:
                up = lambda t, x, i=i: watch(t, x)[ns + i] - 1.0
                down = lambda t, x, i=i: watch(t, x)[ns + i] + 1.0
                up.terminal, up.direction = True, 1.0  # type: ignore[attr-defined]
                down.terminal, down.direction = True, -1.0  # type: ignore[attr-defined]
                funcs += [up, down]
            else:
                cross = lambda t, x, i=i: watch(t, x)[i]
                cross.terminal, cross.direction = True, -float(m)  # type: ignore[attr-defined]
                never = lambda t, x: 1.0
                never.terminal = True  # type: ignore[attr-defined]
                funcs += [cross, never]
        return funcs


def smooth_reference(
    rhs: ca.Function, x0: np.ndarray, t_eval: np.ndarray, rtol: float = REFERENCE_RTOL, atol: float = REFERENCE_RTOL
) -> ReferenceRun:
    """Radau on a smooth closed loop ``rhs(t, x)`` (the torque-level laws, a boundary layer)."""
    start = time.process_time()
    t, x = ca.SX.sym("t"), ca.SX.sym("x", rhs.size1_in(1))
    jac = ca.Function("rhs_jacobian", [t, x], [ca.jacobian(rhs(t, x), x)])
    t_eval = np.asarray(t_eval, dtype=float)
    sol = solve_ivp(
        lambda tt, xx: np.array(rhs(tt, xx)).ravel(),
        (t_eval[0], t_eval[-1]),
        np.asarray(x0, dtype=float),
        method="Radau",
        rtol=rtol,
        atol=atol,
        jac=lambda tt, xx: np.nan_to_num(np.array(jac(tt, xx))),
        t_eval=t_eval,
    )
    if sol.status != 0:
        raise RuntimeError(f"Radau failed at t = {sol.t[-1]:.6g} s: {sol.message}")
    return ReferenceRun(t=t_eval, x=sol.y.T, nfev=sol.nfev + sol.njev, seconds=time.process_time() - start)


def loop_reference(loop, x0: np.ndarray, t_eval: np.ndarray, rtol: float = REFERENCE_RTOL) -> ReferenceRun:
    """The exact reference of a closed loop (``controllers.ClosedLoop``): three-mode for an sgn
    law (``law.discontinuous``), Radau on ``loop.rhs`` otherwise."""
    if not loop.law.discontinuous:
        return smooth_reference(loop.rhs, x0, t_eval, rtol, rtol)
    rows = list(range(2 * loop.n, 3 * loop.n))
    return ThreeModeReference(loop.rhs_switched, loop.surface, rows).run(x0, t_eval, rtol, rtol)


__all__ = ["SLIDING", "ReferenceRun", "ThreeModeReference", "loop_reference", "smooth_reference"]


if __name__ == "__main__":  # pragma: no cover - a quick look: the full law's modes over 1 s
    logging.basicConfig(level=logging.INFO)
    from rled import controllers, robot_models

    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    lp = controllers.closed_loop(dyn, controllers.full(dyn, controllers.Gains.paper()), controllers.paper_reference())
    x0 = lp.initial_state(np.deg2rad([-30.0, -70.0]))
    ref = loop_reference(lp, x0, np.linspace(0.0, 1.0, 1001))
    print(f"{len(ref.events)} mode changes, {ref.nfev} evaluations, {ref.seconds:.1f} s CPU")
    for ev in ref.events[:40]:
        print(ev)
