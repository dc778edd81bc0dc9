"""Case 1: one closed-loop simulation step of the two-link benchmark, three ways.

(a) the toolkit's compiled C loop (``rled.codegen.simulator``, via ``rled.studies.simulate.law_simulator.problem_of``);
(b) the same scheme through CasADi's virtual machine from a Python loop -- as the brief asks,
    the hold and the rhs Functions called per stage with the RK4 combination in NumPy; and, to
    separate Python's call overhead from the VM, the whole step (hold + RK4) as ONE SX Function
    called once per step, normally and through ``Function.buffer()`` (the cheapest call path);
(c) the hand-written NumPy loop of :mod:`benchmarks.numpy_two_link`.

Before timing, (b) and (c) are run over a short horizon from the same initial state and
compared with the compiled trajectory, so the timed code is shown to compute the same scheme.

The variants are the paper's three laws with the simulator's default rule for sgn(I~) (the
step-ahead implicit sign; the torque-level law is smooth and has none), and, for context, the
two sgn laws with the plain held sign (``problem_of(loop, "held")``), on all three sides too.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from rled.codegen.sliding import Switching

from .common import Context, fmt, fmt_range, ratio, summary, table
from .numpy_two_link import TwoLinkNumpy

ROBOT = "two_link_benchmark"
VARIANTS = (  # (law, switching rule of rled.studies.simulate.law_simulator.problem_of)
    ("full", "implicit"),
    ("simplified", "implicit"),
    ("torque_level", "implicit"),  # smooth: no hold at all, the rule does not apply
    ("full", "held"),
    ("simplified", "held"),
)


def _with_dt(hold, nx):
    """hold(t, x) as hold(t, x, dt) (dt unused), so both rules have one calling convention."""
    t, x, dt = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("dt")
    return ca.Function(f"{hold.name()}_dt", [t, x, dt], [hold(t, x)], ["t", "x", "dt"], ["s"])


class VMLoop:
    """The simulator's continuous scheme through CasADi's VM, called from Python."""

    def __init__(self, problem):
        self.problem = problem
        self.rhs = problem.rhs
        hold = problem.hold
        # the plain held sgn is hold(t, x); give both rules the calling convention hold(t, x, dt)
        self.hold = _with_dt(hold, problem.nx) if hold is not None and hold.n_in() == 2 else hold
        t, x, dt = ca.SX.sym("t"), ca.SX.sym("x", problem.nx), ca.SX.sym("dt")
        from rled.codegen.sliding import rk4_step

        if self.hold is not None:
            step = rk4_step(self.rhs, t, x, self.hold(t, x, dt), dt)
        else:
            half = 0.5 * dt
            f = self.rhs
            k1 = f(t, x)
            k2 = f(t + half, x + half * k1)
            k3 = f(t + half, x + half * k2)
            k4 = f(t + dt, x + dt * k3)
            step = x + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self.step_fn = ca.Function("vm_step", [t, x, dt], [step], ["t", "x", "dt"], ["x_next"])

    def run_stages(self, x0, steps, dt):
        """hold + 4 rhs calls per step, RK4 combination in NumPy (the brief's variant)."""
        x = np.array(x0, float)
        half, sixth = 0.5 * dt, dt / 6.0
        hold, rhs = self.hold, self.rhs
        if hold is None:
            for k in range(steps):
                t = k * dt
                k1 = rhs(t, x).full().ravel()
                k2 = rhs(t + half, x + half * k1).full().ravel()
                k3 = rhs(t + half, x + half * k2).full().ravel()
                k4 = rhs(t + dt, x + dt * k3).full().ravel()
                x = x + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            return x
        for k in range(steps):
            t = k * dt
            s = hold(t, x, dt).full().ravel()
            k1 = rhs(t, x, s).full().ravel()
            k2 = rhs(t + half, x + half * k1, s).full().ravel()
            k3 = rhs(t + half, x + half * k2, s).full().ravel()
            k4 = rhs(t + dt, x + dt * k3, s).full().ravel()
            x = x + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def run_step_calls(self, x0, steps, dt):
        """One Function call per step."""
        x = np.array(x0, float)
        f = self.step_fn
        for k in range(steps):
            x = f(k * dt, x, dt).full().ravel()
        return x

    def run_buffer(self, x0, steps, dt):
        """One call per step through Function.buffer(): no argument conversion."""
        buf, evaluate = self.step_fn.buffer()
        tin, dtin = np.zeros(1), np.array([dt])
        xin, xout = np.array(x0, float), np.zeros(len(x0))
        buf.set_arg(0, memoryview(tin))
        buf.set_arg(1, memoryview(xin))
        buf.set_arg(2, memoryview(dtin))
        buf.set_res(0, memoryview(xout))
        for k in range(steps):
            tin[0] = k * dt
            evaluate()
            xin[:] = xout
        return xin.copy()


def _rel_err(traj, ref):
    """max_k |traj_k - ref_k|_inf / |ref_k|_inf, and the worst component relative to its own scale."""
    diff = np.abs(traj - ref)
    normwise = float(np.max(np.max(diff, axis=1) / np.max(np.abs(ref), axis=1)))
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-12 * np.max(np.abs(ref)))
    componentwise = float(np.max(np.max(diff, axis=0) / scale))
    return normwise, componentwise


def run(ctx: Context) -> dict:
    from rled import controllers
    from rled.codegen.simulator import compile_simulator
    from rled.studies.simulate.law_simulator import problem_of

    st = ctx.settings
    dyn = ctx.dynamics(ROBOT)
    reference = controllers.paper_reference()
    q0 = np.deg2rad([-30.0, -70.0])
    dt = st.sim_dt
    out: dict = {
        "robot": ROBOT,
        "dt": dt,
        "compiled_horizon_s": st.sim_horizon,
        "compiled_steps": int(round(st.sim_horizon / dt)),
        "python_steps": st.python_steps,
        "reps": st.reps,
        "laws": {},
    }
    for law_name, rule in VARIANTS:
        key = law_name if rule == Switching.IMPLICIT else f"{law_name} (held sgn)"
        law = ctx.law(ROBOT, law_name)
        loop = controllers.closed_loop(dyn, law, reference)
        problem = problem_of(loop, rule, "rk4")  # this case compares the RK4 scheme on three sides
        t0 = time.perf_counter()
        suffix = "" if rule == Switching.IMPLICIT else "_held"
        sim = compile_simulator(problem, name=f"bench_{ROBOT}_{law_name}{suffix}_sim")
        compile_s = time.perf_counter() - t0
        x0 = loop.initial_state(q0)
        numpy_loop = TwoLinkNumpy(law_name, rule)
        vm = VMLoop(problem)
        if problem.hold is None:
            label = "none (smooth law)"
        elif rule == Switching.IMPLICIT:
            label = "implicit step-ahead sign"
        else:
            label = "sgn(I~) at step start, held"
        record: dict = {
            "law": law_name,
            "switching_rule": rule,
            "switching": label,
            "simulator_compile_s": compile_s,
            "simulator_cached": sim.cached,
            "step_instructions": vm.step_fn.n_instructions(),
            "hold_instructions": problem.hold.n_instructions() if problem.hold else 0,
            "rhs_instructions": problem.rhs.n_instructions(),
        }

        # -- same scheme? short horizon from x0, every step logged
        nv = st.verify_steps
        ref = sim.run(x0, horizon=nv * dt, dt=dt, log_dt=dt, mode="continuous", progress=False).x
        np_traj = numpy_loop.simulate(numpy_loop.initial_state(q0), nv, dt)
        x_vm = vm.run_stages(x0, nv, dt)
        x_vm1 = vm.run_buffer(x0, nv, dt)
        held = vm.hold(0.5 * nv * dt, ref[nv // 2], dt).full().ravel() if vm.hold is not None else None
        record["agreement"] = {
            "steps": nv,
            "horizon_s": nv * dt,
            "numpy_vs_compiled_normwise": _rel_err(np_traj, ref)[0],
            "numpy_vs_compiled_componentwise": _rel_err(np_traj, ref)[1],
            "numpy_initial_state_diff": float(np.max(np.abs(numpy_loop.initial_state(q0) - x0))),
            "vm_stages_vs_compiled_final": float(np.max(np.abs(x_vm - ref[-1])) / np.max(np.abs(ref[-1]))),
            "vm_step_vs_compiled_final": float(np.max(np.abs(x_vm1 - ref[-1])) / np.max(np.abs(ref[-1]))),
            "held_s_mid_window": None if held is None else held.tolist(),
        }

        # -- timing, interleaved repetitions in this process
        samples: dict[str, list[float]] = {k: [] for k in ("compiled", "numpy", "vm_stages", "vm_step", "vm_buffer")}
        n_py = st.python_steps
        for _ in range(st.reps):
            res = sim.run(x0, horizon=st.sim_horizon, dt=dt, log_dt=1e-3, mode="continuous", progress=False)
            samples["compiled"].append(res.ns_per_step)
            for side, fn in (
                ("numpy", lambda: numpy_loop.simulate(x0, n_py, dt)),  # noqa: B023 - timed in this iteration
                ("vm_stages", lambda: vm.run_stages(x0, n_py, dt)),  # noqa: B023 - timed in this iteration
                ("vm_step", lambda: vm.run_step_calls(x0, n_py, dt)),  # noqa: B023 - timed in this iteration
                ("vm_buffer", lambda: vm.run_buffer(x0, n_py, dt)),  # noqa: B023 - timed in this iteration
            ):
                t0 = time.perf_counter()
                fn()
                samples[side].append((time.perf_counter() - t0) / n_py * 1e9)
        ns = {k: summary(v) for k, v in samples.items()}
        record["ns_per_step"] = ns
        record["speedup_vs_compiled"] = {k: ratio(ns[k], ns["compiled"]) for k in ns if k != "compiled"}
        out["laws"][key] = record
    return out


def report(res: dict) -> str:
    laws = res["laws"]
    rows = []
    for name, r in laws.items():
        ns = r["ns_per_step"]
        rows.append(
            [
                name,
                r["step_instructions"],
                fmt_range(ns["compiled"], 1e-3),
                fmt_range(ns["numpy"], 1e-3),
                fmt_range(ns["vm_stages"], 1e-3),
                fmt_range(ns["vm_step"], 1e-3),
                fmt_range(ns["vm_buffer"], 1e-3),
            ]
        )
    t1 = table(
        [
            "variant",
            "VM instr./step",
            "compiled C µs/step",
            "NumPy µs/step",
            "VM per stage µs/step",
            "VM 1 call/step µs",
            "VM buffer µs/step",
        ],
        rows,
    )
    rows = []
    for name, r in laws.items():
        sp = r["speedup_vs_compiled"]
        rows.append(
            [name]
            + [
                f"{fmt(sp[k]['median'])}× ({fmt(sp[k]['min'])}–{fmt(sp[k]['max'])})"
                for k in ("numpy", "vm_stages", "vm_step", "vm_buffer")
            ]
        )
    t2 = table(
        ["variant", "NumPy / compiled", "VM per stage / compiled", "VM 1 call / compiled", "VM buffer / compiled"], rows
    )
    rows = []
    for name, r in laws.items():
        a = r["agreement"]
        rows.append(
            [
                name,
                r["switching"],
                f"{a['horizon_s']:g} s ({a['steps']} steps)",
                fmt(a["numpy_vs_compiled_normwise"], 2),
                fmt(a["numpy_vs_compiled_componentwise"], 2),
                fmt(a["vm_stages_vs_compiled_final"], 2),
                "–" if a["held_s_mid_window"] is None else ", ".join(f"{v:.3f}" for v in a["held_s_mid_window"]),
                fmt(r["simulator_compile_s"], 2),
            ]
        )
    t3 = table(
        [
            "variant",
            "switching rule (all three sides)",
            "check horizon",
            "NumPy vs C (norm-wise rel.)",
            "NumPy vs C (worst component)",
            "VM vs C (final state)",
            "held s mid-window",
            "simulator compile s (cold)",
        ],
        rows,
    )
    head = (
        f"Two-link benchmark, dt = {res['dt']:g} s. Compiled: {res['compiled_steps']:,} steps "
        f"({res['compiled_horizon_s']:g} s simulated, log every 1 ms); NumPy and VM loops: "
        f"{res['python_steps']:,} steps from the same x(0); {res['reps']} interleaved repetitions, "
        "median (min–max)."
    )
    return "\n\n".join([head, t1, t2, "Same scheme (trajectories compared over a short horizon):", t3])
