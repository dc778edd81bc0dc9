"""Case 2: the control step alone as generated C (double and float), with Pinocchio anchors.

Each law's ``step`` is emitted with ``codegen.emit`` and compiled (the library's strict flags,
-O2) to an object; a generated C harness (``common.harness_source``, -O2) calls it on fixed
inputs in a tight loop timed with clock_gettime and prints its outputs, which are checked
against CasADi's own evaluation. Pinocchio's numeric ``rnea``, ``computeCoriolisMatrix`` and
``aba`` on the same robot are timed from Python with ``timeit`` (so they include the Python to
C++ call overhead, a few hundred ns; ``pin.neutral`` is timed as a near-empty call to show it).
"""

from __future__ import annotations

import timeit

import numpy as np

from .common import Context, casadi_nonzeros, fmt, fmt_range, max_rel_error, run_harness, summary, table

LAWS = ("full", "simplified")
REALS = ("double", "float")


def step_inputs(ctx: Context, robot: str, law_name: str) -> list[np.ndarray]:
    """Fixed, plausible inputs of ``law.step``: a state near the middle of the reference."""
    return law_step_inputs(ctx.law(robot, law_name))


def law_step_inputs(law) -> list[np.ndarray]:
    """The inputs of ``step_inputs`` for a given law object."""
    from rled import controllers

    n = law.n
    rng = np.random.default_rng(1234 + n)
    qd, dqd, ddqd, dddqd = controllers.paper_reference(n)(0.7)
    q = qd + rng.uniform(-0.05, 0.05, n)
    dq = dqd + rng.uniform(-0.1, 0.1, n)
    current = rng.uniform(-2.0, 2.0, n)
    xc = law.initial_state(q, qd)
    xc[:n] += rng.uniform(-0.1, 0.1, n)
    return [q, dq, current, qd, dqd, ddqd, dddqd, xc]


def _pinocchio(robot_model, calls: int, reps: int) -> dict:
    import pinocchio as pin

    model = robot_model
    data = model.createData()
    rng = np.random.default_rng(7)
    q = (
        pin.randomConfiguration(model)
        if np.all(np.isfinite(model.upperPositionLimit))
        else rng.uniform(-1, 1, model.nq)
    )
    v, a, tau = (rng.uniform(-1.0, 1.0, model.nv) for _ in range(3))
    env = {"pin": pin, "m": model, "d": data, "q": q, "v": v, "a": a, "tau": tau}
    out = {}
    for key, stmt in (
        ("rnea", "pin.rnea(m, d, q, v, a)"),
        ("coriolis", "pin.computeCoriolisMatrix(m, d, q, v)"),
        ("aba", "pin.aba(m, d, q, v, tau)"),
        ("neutral", "pin.neutral(m)"),
    ):
        timer = timeit.Timer(stmt, globals=env)
        timer.timeit(max(1, calls // 10))
        out[key] = summary([timer.timeit(calls) / calls * 1e9 for _ in range(reps)])
    return out


def run(ctx: Context, done: dict) -> dict:
    st = ctx.settings
    out: dict = {
        "robots": {},
        "harness_flags": "-O2 -std=c99",
        "unit_flags": "strict + -O2 -fPIC",
        "target_s_per_rep": st.c_target_s,
        "reps": st.reps,
    }
    for robot in st.robots:
        dyn = ctx.dynamics(robot)
        rec: dict = {"n": dyn.n, "m": dyn.regressor.m, "laws": {}}
        for law_name in LAWS:
            law = ctx.law(robot, law_name)
            args = step_inputs(ctx, robot, law_name)
            want = casadi_nonzeros(law.step, args)
            lrec: dict = {"instructions": law.step.n_instructions(), "nodes": law.step.n_nodes(), "nxc": law.nxc}
            for real in REALS:
                unit = ctx.unit(robot, law_name, real, {"step": law.step})
                obj, compile_s = ctx.object(unit)
                h = run_harness(unit, obj, {"step": args}, st.work_dir / "harness", st.c_target_s, st.reps)
                sym = unit.function("step").name
                lrec[real] = {
                    "ns_per_call": h.ns[sym],
                    "calls_per_rep": h.calls[sym],
                    "max_rel_error_vs_casadi": max_rel_error(h.outputs[sym], want),
                    "object_compile_s": compile_s,
                }
            rec["laws"][law_name] = lrec
        rec["pinocchio_python_ns"] = _pinocchio(ctx.dynamics(robot).robot.model, st.pin_calls, st.reps)
        out["robots"][robot] = rec
    return out


def report(res: dict) -> str:
    rows = []
    for robot, rec in res["robots"].items():
        for law, lr in rec["laws"].items():
            d, f = lr["double"], lr["float"]
            rows.append(
                [
                    robot,
                    rec["n"],
                    law,
                    f"{lr['instructions']:,}",
                    fmt_range(d["ns_per_call"]),
                    fmt_range(f["ns_per_call"]),
                    fmt(f["ns_per_call"]["median"] / d["ns_per_call"]["median"], 2),
                    fmt(d["ns_per_call"]["median"] / lr["instructions"], 2),
                    f"{d['max_rel_error_vs_casadi']:.1e} / {f['max_rel_error_vs_casadi']:.1e}",
                ]
            )
    t1 = table(
        [
            "robot",
            "n",
            "law",
            "instructions",
            "C double ns/call",
            "C float ns/call",
            "float/double",
            "ns/instr. (double)",
            "max rel. err. vs CasADi (double / float)",
        ],
        rows,
    )
    rows = []
    for robot, rec in res["robots"].items():
        p = rec["pinocchio_python_ns"]
        full_ns = rec["laws"]["full"]["double"]["ns_per_call"]["median"]
        rows.append(
            [
                robot,
                rec["n"],
                fmt_range(p["rnea"]),
                fmt_range(p["coriolis"]),
                fmt_range(p["aba"]),
                fmt_range(p["neutral"]),
                fmt(full_ns / p["aba"]["median"], 2),
            ]
        )
    t2 = table(
        [
            "robot",
            "n",
            "pin.rnea ns",
            "pin.computeCoriolisMatrix ns",
            "pin.aba ns",
            "pin.neutral ns (≈ call overhead)",
            "full law C / pin.aba",
        ],
        rows,
    )
    head = (
        f"Generated `step` of each law called in a tight C loop (harness {res['harness_flags']}, unit "
        f"{res['unit_flags']}), {res['reps']} repetitions of ~{res['target_s_per_rep']:g} s, median (min–max)."
    )
    foot = (
        "Pinocchio anchors: numeric algorithms on the same model, timed from Python with `timeit`; "
        "each figure includes the Python→C++ call overhead (see the `pin.neutral` column)."
    )
    return "\n\n".join([head, t1, foot, t2])
