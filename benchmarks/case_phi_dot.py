"""Case 3: the price of the exact regressor derivative Phi_dot, against Phi itself.

CasADi instructions of ``regressor.Phi`` and ``regressor.Phi_dot`` and their compiled cost
(one unit per robot with both functions, double, timed by the C harness), and what the exact
derivative costs inside the law: the full law (with Phi_a_dot) against the simplified law
(without), in instructions and, when case 2 ran, in ns per call.
"""

from __future__ import annotations

import numpy as np

from .common import Context, casadi_nonzeros, fmt, fmt_range, max_rel_error, ratio, run_harness, table


def run(ctx: Context, done: dict) -> dict:
    st = ctx.settings
    out: dict = {"robots": {}}
    for robot in st.robots:
        dyn = ctx.dynamics(robot)
        reg = dyn.regressor
        n = dyn.n
        rng = np.random.default_rng(99 + n)
        q, dq, v, a, j = (rng.uniform(-1.0, 1.0, n) for _ in range(5))
        inputs = {"Phi": [q, v, a], "Phi_dot": [q, dq, v, a, j]}
        unit = ctx.unit(robot, "regressor", "double", {"Phi": reg.Phi, "Phi_dot": reg.Phi_dot})
        obj, _ = ctx.object(unit)
        h = run_harness(unit, obj, inputs, st.work_dir / "harness", st.c_target_s, st.reps)
        rec: dict = {"n": n, "m": reg.m}
        for name, f in (("Phi", reg.Phi), ("Phi_dot", reg.Phi_dot)):
            sym = unit.function(name).name
            rec[name] = {
                "instructions": f.n_instructions(),
                "nodes": f.n_nodes(),
                "ns_per_call": h.ns[sym],
                "max_rel_error_vs_casadi": max_rel_error(h.outputs[sym], casadi_nonzeros(f, inputs[name])),
            }
        rec["instruction_ratio"] = rec["Phi_dot"]["instructions"] / rec["Phi"]["instructions"]
        rec["ns_ratio"] = ratio(rec["Phi_dot"]["ns_per_call"], rec["Phi"]["ns_per_call"])
        full, simple = ctx.law(robot, "full"), ctx.law(robot, "simplified")
        rec["law_instruction_ratio_full_vs_simplified"] = full.step.n_instructions() / simple.step.n_instructions()
        step = done.get("control_step", {}).get("robots", {}).get(robot)
        if step:
            rec["law_ns_ratio_full_vs_simplified"] = ratio(
                step["laws"]["full"]["double"]["ns_per_call"], step["laws"]["simplified"]["double"]["ns_per_call"]
            )
        out["robots"][robot] = rec
    return out


def report(res: dict) -> str:
    rows = []
    for robot, r in res["robots"].items():
        law_ns = r.get("law_ns_ratio_full_vs_simplified")
        rows.append(
            [
                robot,
                r["n"],
                r["m"],
                f"{r['Phi']['instructions']:,}",
                f"{r['Phi_dot']['instructions']:,}",
                fmt(r["instruction_ratio"], 3),
                fmt_range(r["Phi"]["ns_per_call"]),
                fmt_range(r["Phi_dot"]["ns_per_call"]),
                fmt(r["ns_ratio"]["median"], 3),
                fmt(r["law_instruction_ratio_full_vs_simplified"], 3),
                "–" if law_ns is None else fmt(law_ns["median"], 3),
            ]
        )
    return table(
        [
            "robot",
            "n",
            "m (base params)",
            "Φ instr.",
            "Φ̇ instr.",
            "Φ̇/Φ instr.",
            "Φ C ns/call",
            "Φ̇ C ns/call",
            "Φ̇/Φ ns",
            "full/simplified law instr.",
            "full/simplified law ns",
        ],
        rows,
    )
