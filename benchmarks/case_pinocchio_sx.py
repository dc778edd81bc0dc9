"""Case 6: the symbolic dynamics against Pinocchio's own algorithms instantiated on casadi::SX.

The reference is built outside the repository with the anchor ``pinocchio_sx`` (``pin_casadi``:
Pinocchio's templated CRBA, computeCoriolisMatrix, computeGeneralizedGravity, ABA and joint
torque regressor on ``casadi::SX``, saved as serialized ``casadi.Function``). Point
``RLED_PINSX_DIR`` at a directory holding the ``pin_casadi`` binary and run

    python -m benchmarks.case_pinocchio_sx "$RLED_PINSX_DIR"

once: it writes each robot's model as given (``<robot>/``) and with its placements cleaned as
``rled.robot_models.spatial.clean_placement`` does (``<robot>-cleaned/``) and runs ``pin_casadi`` on
both. Without that directory the case is skipped and says why.

For each robot the case tabulates the instructions of the SX functions (also after CasADi's
common-subexpression elimination, which the toolkit applies to its own), checks that both sides
compute the same quantities at a random state, and times both as generated C (double, both sides
in one unit and one C harness of case 2, run ``ROUNDS`` times with the order alternating: the
median and range of the rounds' medians), with Pinocchio's numeric C++ per call (from Python, so
with the call overhead shown by ``pin.neutral``) as context.
"""

from __future__ import annotations

import os
import subprocess
import sys
import timeit
from pathlib import Path

import casadi as ca
import numpy as np

from .common import Context, casadi_nonzeros, fmt, fmt_range, max_rel_error, run_harness, summary, table

ROBOTS = ("ur5", "panda")
VARIANTS = ("as given", "cleaned")
ENV = "RLED_PINSX_DIR"
ROUNDS = 4  # harness runs per robot, alternating the order of the two sides
# toolkit quantity -> Pinocchio<SX> function written by pin_casadi
QUANTITIES = {"M": "M_local", "B": "Cmat", "G": "G", "forward_dynamics": "aba_local", "Phi": "regressor"}
ALGORITHMS = {
    "M": "crba (LOCAL)",
    "B": "computeCoriolisMatrix",
    "G": "computeGeneralizedGravity",
    "forward_dynamics": "aba (LOCAL)",
    "Phi": "computeJointTorqueRegressor (10 standard / body)",
}


def _folder(root: Path, robot: str, variant: str) -> Path:
    return root / (robot if variant == "as given" else f"{robot}-cleaned")


def model_text(robot_name: str, cleaned: bool) -> str:
    """The robot in pin_casadi's text format (the anchor's dump_model.py), optionally cleaned."""
    from rled import robot_models
    from rled.robot_models import spatial

    model = robot_models.load_robot(robot_name).model
    joints = {jt.index: jt for jt in spatial.joint_infos(model)}
    lines = [f"{model.njoints - 1}"]
    for i in range(1, model.njoints):
        kind = model.joints[i].shortname()
        if kind not in ("JointModelRX", "JointModelRY", "JointModelRZ"):
            raise ValueError(f"joint {model.names[i]} is {kind}; pin_casadi reads axis-aligned revolute joints only")
        placement, inertia = model.jointPlacements[i], model.inertias[i]
        R, p = (joints[i].rotation, joints[i].translation) if cleaned else (placement.rotation, placement.translation)
        values = [
            model.parents[i],
            kind[-1],
            *np.ravel(R),
            *p,
            inertia.mass,
            *inertia.lever,
            *np.ravel(inertia.inertia),
        ]
        lines.append(" ".join(x if isinstance(x, str) else repr(float(x)) for x in values))
    lines.append("armature " + " ".join(repr(float(x)) for x in model.armature))
    lines.append("gravity " + " ".join(repr(float(x)) for x in model.gravity.linear))
    return "\n".join(lines) + "\n"


def prepare(root: Path) -> None:
    """Write the models and run ``root/pin_casadi`` on each robot, as given and cleaned."""
    binary = root / "pin_casadi"
    if not binary.exists():
        raise FileNotFoundError(f"{binary} is missing: build it with the anchor's build.sh into {root}")
    for robot in ROBOTS:
        for variant in VARIANTS:
            out = _folder(root, robot, variant)
            out.mkdir(parents=True, exist_ok=True)
            text = out / "model.txt"
            text.write_text(model_text(robot, variant == "cleaned"))
            proc = subprocess.run([str(binary), str(text), str(out)], capture_output=True, text=True, check=True)
            (out / "pin_casadi.log").write_text(proc.stdout)
            print(f"{robot} ({variant}):\n{proc.stdout}", flush=True)


def _skip_reason(root: Path | None) -> str | None:
    if root is None:
        return f"{ENV} is not set: build the anchor pinocchio_sx and run `python -m benchmarks.case_pinocchio_sx DIR`"
    missing = [
        str(_folder(root, r, v) / f"{f}.casadi")
        for r in ROBOTS
        for v in VARIANTS
        for f in QUANTITIES.values()
        if not (_folder(root, r, v) / f"{f}.casadi").exists()
    ]
    if missing:
        return (
            f"{len(missing)} Pinocchio<SX> functions missing under {root} (e.g. {missing[0]}): run "
            f"`python -m benchmarks.case_pinocchio_sx {root}`"
        )
    return None


def _pinocchio_numeric(model, calls: int, reps: int) -> dict:
    import pinocchio as pin

    data = model.createData()
    rng = np.random.default_rng(7)
    q, v, a, tau = (rng.uniform(-1.0, 1.0, model.nv) for _ in range(4))
    env = {"pin": pin, "m": model, "d": data, "q": q, "v": v, "a": a, "tau": tau}
    statements = {
        "M": "pin.crba(m, d, q)",
        "B": "pin.computeCoriolisMatrix(m, d, q, v)",
        "G": "pin.computeGeneralizedGravity(m, d, q)",
        "forward_dynamics": "pin.aba(m, d, q, v, tau)",
        "Phi": "pin.computeJointTorqueRegressor(m, d, q, v, a)",
        "neutral": "pin.neutral(m)",
    }
    out = {}
    for key, stmt in statements.items():
        timer = timeit.Timer(stmt, globals=env)
        timer.timeit(max(1, calls // 10))
        out[key] = summary([timer.timeit(calls) / calls * 1e9 for _ in range(reps)])
    return out


def _agreement(dyn, pin_fns: dict, rng: np.random.Generator) -> dict:
    """Largest relative difference between both sides at random states (same quantities?)."""
    n = dyn.n
    pi = np.concatenate(
        [np.array(dyn.robot.model.inertias[i].toDynamicParameters()) for i in range(1, dyn.robot.model.njoints)]
    )
    J = np.asarray(dyn.robot.model.armature, dtype=float)
    worst = dict.fromkeys(QUANTITIES, 0.0)
    for _ in range(3):
        q, v, x = (rng.uniform(-1.5, 1.5, n) for _ in range(3))
        pairs = {
            "M": (dyn.M(q), pin_fns["M"](q)),
            "B": (dyn.B(q, v), pin_fns["B"](q, v)),
            "G": (dyn.G(q), pin_fns["G"](q)),
            "forward_dynamics": (dyn.forward_dynamics(q, v, x), pin_fns["forward_dynamics"](q, v, x)),
            "Phi": (dyn.regressor.Phi(q, v, x) @ dyn.regressor.alpha, pin_fns["Phi"](q, v, x) @ pi + J * x),
        }
        for key, (ours, theirs) in pairs.items():
            ours, theirs = np.array(ours, dtype=float), np.array(theirs, dtype=float)
            worst[key] = max(worst[key], float(np.linalg.norm(ours - theirs) / np.linalg.norm(theirs)))
    return worst


def run(ctx: Context, done: dict) -> dict:
    from rled.robot_models.dynamics import coriolis_from_velocity_product

    root = Path(os.environ[ENV]) if os.environ.get(ENV) else None
    reason = _skip_reason(root)
    if reason:
        return {"skipped": reason}
    st = ctx.settings
    out: dict = {"source": str(root), "robots": {}}
    for robot in ROBOTS:
        dyn = ctx.dynamics(robot)
        n = dyn.n
        ours = {"M": dyn.M, "B": dyn.B, "G": dyn.G, "forward_dynamics": dyn.forward_dynamics, "Phi": dyn.regressor.Phi}
        rec: dict = {"n": n, "m": dyn.regressor.m, "toolkit": {}, "pinocchio": {}}
        for key, f in ours.items():
            rec["toolkit"][key] = {"instructions": f.n_instructions()}
        q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
        B_h = ca.Function("B_h", [q, v], [ca.cse(coriolis_from_velocity_product(dyn.robot, q, v))])
        rec["toolkit_B_half_dh_dv_instructions"] = B_h.n_instructions()
        rec["toolkit_Phi_dot_instructions"] = dyn.regressor.Phi_dot.n_instructions()
        pin_cleaned = {}
        for variant in VARIANTS:
            fns = {
                key: ca.Function.load(str(_folder(root, robot, variant) / f"{name}.casadi"))
                for key, name in QUANTITIES.items()
            }
            rec["pinocchio"][variant] = {
                key: {
                    "instructions": f.n_instructions(),
                    "instructions_after_cse": ca.Function("cse", f.sx_in(), ca.cse(f.call(f.sx_in()))).n_instructions(),
                }
                for key, f in fns.items()
            }
            if variant == "cleaned":
                pin_cleaned = fns
        rec["max_rel_difference_vs_pinocchio_sx"] = _agreement(dyn, pin_cleaned, np.random.default_rng(5 + n))
        # compiled: both sides in one unit and one harness, run ROUNDS times with the order alternating
        rng = np.random.default_rng(77 + n)
        q0, v0, x0 = (rng.uniform(-1.0, 1.0, n) for _ in range(3))
        args = {"M": [q0], "B": [q0, v0], "G": [q0], "forward_dynamics": [q0, v0, x0], "Phi": [q0, v0, x0]}
        sides = {"rled": (ours, rec["toolkit"]), "pin": (pin_cleaned, rec["pinocchio"]["cleaned"])}
        fns = {f"{side}_{key}": f for side, (group, _) in sides.items() for key, f in group.items()}
        unit = ctx.unit(robot, "dyn_vs_pinsx", "double", fns)
        obj, _ = ctx.object(unit)
        samples: dict[str, list[float]] = {name: [] for name in fns}
        errors = dict.fromkeys(fns, 0.0)
        for round_ in range(ROUNDS):
            order = list(fns) if round_ % 2 == 0 else list(fns)[::-1]
            h = run_harness(
                unit,
                obj,
                {name: args[name.split("_", 1)[1]] for name in order},
                st.work_dir / "harness",
                st.c_target_s,
                st.reps,
            )
            for name in order:
                sym = unit.function(name).name
                samples[name].append(h.ns[sym]["median"])
                errors[name] = max(
                    errors[name], max_rel_error(h.outputs[sym], casadi_nonzeros(fns[name], args[name.split("_", 1)[1]]))
                )
        for side, (group, target) in sides.items():
            for key in group:
                target[key].update(
                    ns_per_call=summary(samples[f"{side}_{key}"]), max_rel_error_c_vs_casadi=errors[f"{side}_{key}"]
                )
        rec["pinocchio_numeric_python_ns"] = _pinocchio_numeric(dyn.robot.model, st.pin_calls, st.reps)
        out["robots"][robot] = rec
    return out


def targets(res: dict) -> list[dict]:
    """The issue's targets: each quantity at most Pinocchio<SX> on the cleaned model; Phi_dot <= 2.5 Phi."""
    out = []
    for robot, rec in res.get("robots", {}).items():
        worst = max(
            rec["toolkit"][k]["instructions"] / rec["pinocchio"]["cleaned"][k]["instructions"] for k in QUANTITIES
        )
        detail = ", ".join(
            f"{k} {rec['toolkit'][k]['instructions']:,}/{rec['pinocchio']['cleaned'][k]['instructions']:,}"
            for k in QUANTITIES
        )
        out.append(
            {
                "target": f"{robot}: M, B, G, forward dynamics, Φ ≤ Pinocchio⟨SX⟩ (cleaned) in instructions",
                "goal": 1.0,
                "value": worst,
                "met": worst <= 1.0,
                "detail": detail,
            }
        )
        r = rec["toolkit_Phi_dot_instructions"] / rec["toolkit"]["Phi"]["instructions"]
        out.append(
            {
                "target": f"{robot}: Φ̇ ≤ 2.5× Φ in instructions",
                "goal": 2.5,
                "value": r,
                "met": r <= 2.5,
                "detail": f"{rec['toolkit_Phi_dot_instructions']:,} / {rec['toolkit']['Phi']['instructions']:,}",
            }
        )
    return out


def report(res: dict) -> str:
    if "skipped" in res:
        return f"skipped: {res['skipped']}"
    rows = []
    for robot, rec in res["robots"].items():
        for key in QUANTITIES:
            t, raw, cl = rec["toolkit"][key], rec["pinocchio"]["as given"][key], rec["pinocchio"]["cleaned"][key]
            rows.append(
                [
                    robot,
                    key,
                    ALGORITHMS[key],
                    f"{t['instructions']:,}",
                    f"{raw['instructions']:,}",
                    f"{cl['instructions']:,}",
                    f"{cl['instructions_after_cse']:,}",
                    fmt(t["instructions"] / cl["instructions"], 3),
                    fmt_range(t["ns_per_call"]),
                    fmt_range(cl["ns_per_call"]),
                    fmt(t["ns_per_call"]["median"] / cl["ns_per_call"]["median"], 3),
                    fmt_range(rec["pinocchio_numeric_python_ns"][key]),
                    f"{rec['max_rel_difference_vs_pinocchio_sx'][key]:.1e}",
                ]
            )
    t1 = table(
        [
            "robot",
            "quantity",
            "Pinocchio algorithm",
            "rled instr.",
            "pin⟨SX⟩ instr. (as given)",
            "pin⟨SX⟩ instr. (cleaned)",
            "pin⟨SX⟩ cleaned + cse",
            "rled / pin⟨SX⟩ cleaned",
            "rled C ns",
            "pin⟨SX⟩ cleaned C ns",
            "rled / pin⟨SX⟩ ns",
            "pin numeric ns (Python call)",
            "max rel. diff. rled vs pin⟨SX⟩",
        ],
        rows,
    )
    rows = [
        [
            robot,
            f"{rec['toolkit']['B']['instructions']:,}",
            f"{rec['toolkit_B_half_dh_dv_instructions']:,}",
            f"{rec['toolkit']['Phi']['instructions']:,}",
            f"{rec['toolkit_Phi_dot_instructions']:,}",
            fmt(rec["toolkit_Phi_dot_instructions"] / rec["toolkit"]["Phi"]["instructions"], 3),
            fmt_range(rec["pinocchio_numeric_python_ns"]["neutral"]),
        ]
        for robot, rec in res["robots"].items()
    ]
    t2 = table(
        [
            "robot",
            "B (Christoffel from the CRBA's D)",
            "B = ½ ∂h/∂v (alternative)",
            "Φ instr.",
            "Φ̇ instr.",
            "Φ̇ / Φ",
            "pin.neutral ns (≈ call overhead)",
        ],
        rows,
    )
    head = (
        f"Pinocchio⟨SX⟩ functions from `{res['source']}`; instructions of the SX functions, compiled C per call "
        f"(double, both sides in one unit, median (min–max) of the medians of {ROUNDS} alternating harness runs)."
    )
    return "\n\n".join([head, t1, t2])


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m benchmarks.case_pinocchio_sx DIR   (DIR holds the anchor's pin_casadi binary)")
    prepare(Path(sys.argv[1]))
