"""Certified eigenvalue range of M(q) = D(q) + J over the joint box (issue 22's benchmark).

``python -m benchmarks.certify_eigen [--robots ur5 panda] [--gap 0.01] [--budget 20000 [N2]]
[--direct-budget N [N2]] [--baseline-budget N [N2]] [--json FILE]``

For each robot: the instruction counts of M and of its Jacobian, the cost of one interval evaluation
on a box with python-flint's arb (natural extension and centred form, the measurement behind the
choice of library), and the certified inf lambda_min(M) and sup lambda_max(M) over the joint box by
``controllers.certified.eigen_range`` (``controllers.articulated``: the lower end through the light
joints with the subtree below the heavy ones set free; the upper end with the last body folded into
its parent and the base joint's rotation about the shoulder, and on panda the upper-arm roll,
relaxed away), then the same for the generalised eigenvalues of (M, K_N Gamma) with the paper's
Gamma = 15 I (the pencil ``certified_positivity`` uses), with the number of boxes, the gap reached,
the wall time and the CPU time of the process and the thread. ``--direct-budget`` also runs the
method before ``controllers.articulated`` (proved levels of the full M at both ends,
``definite.extremal_eigen``) in the same process, for the side-by-side table; ``--baseline-budget``
the arb search before ``controllers.definite``.
A sampled range (20000 uniform configurations, NumPy) is printed beside it as a sanity check: it
must lie inside the certified enclosure.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import casadi as ca
import numpy as np

from rled import robot_models
from rled.controllers import certified as C
from rled.controllers import sampling
from rled.controllers.articulated import (
    FoldedLeaf,
    RollRelaxation,
    ShoulderRelaxation,
    folded_lambda_max,
    freed_lambda_min,
)
from rled.controllers.definite import extremal_eigen


def baseline(mm: C.MassMatrixBoxes, floor: float, gap: float, budget: int) -> dict:
    """The arb search with Weyl and corner bounds on one box at a time (``eigen_range`` with a
    transform, here the identity), the method before ``controllers.definite``, for the before/now table."""
    t0, p0 = time.perf_counter(), time.process_time()
    r = C.eigen_range(mm, lambda A: A, gap=gap, budget=budget, tag="baseline", lambda_min_floor=floor)
    return {
        "lambda_min": r.lambda_min.as_dict(),
        "lambda_max": r.lambda_max.as_dict(),
        "boxes": r.lambda_min.boxes + r.lambda_max.boxes,
        "seconds": time.perf_counter() - t0,
        "process_cpu_s": time.process_time() - p0,
    }


def relaxations(dyn: robot_models.Dynamics) -> str:
    """Which relaxations folded_lambda_max applies after the fold (``articulated.ShoulderRelaxation``,
    ``articulated.RollRelaxation``), for the method column."""
    fold = FoldedLeaf.build(dyn.robot, 100.0)  # any target above the leaf's own inertia
    shoulder = (
        None if fold is None else ShoulderRelaxation.build(dyn.robot, fold.rest, fold.rest_params, fold.rest_armature)
    )
    if shoulder is None:
        return ""
    return " + shoulder + roll" if RollRelaxation.build(dyn.robot, shoulder) is not None else " + shoulder"


def generalised(mm: C.MassMatrixBoxes, gap: float, budget: int) -> dict:
    """The range of the generalised eigenvalues of (M, K_N Gamma) with the paper's Gamma, as
    ``certified_positivity`` computes it (the pencil through the same lemmas), with its thread CPU time."""
    from rled.controllers.gains import Gains

    dyn = mm.dynamics
    K = np.asarray(dyn.robot.actuators.KN, float) * float(Gains.paper().Gamma[0])  # Gamma = 15 I
    S_floor = C.pencil_floor(dyn.robot.model, K)
    c0 = time.thread_time()
    r = C.eigen_range(mm, name="S", gap=gap, budget=budget, lambda_min_floor=S_floor, metric=K)
    return {
        "K_N_Gamma": K.tolist(),
        "lambda_min": r.lambda_min.as_dict(),
        "lambda_max": r.lambda_max.as_dict(),
        "boxes": r.lambda_min.boxes + r.lambda_max.boxes,
        "thread_cpu_s": time.thread_time() - c0,
        "certified": r.certified,
    }


def direct(mm: C.MassMatrixBoxes, floor: float, gap: float, budget: int) -> dict:
    """Proved levels of the full M at both ends (``definite.extremal_eigen``), the method before
    ``controllers.articulated``, with its thread CPU time."""
    t0, c0 = time.perf_counter(), time.thread_time()
    dom = mm.domain
    lmin = extremal_eigen(mm.batch, "inf", dom.lo, dom.hi, gap, budget, floor, "lambda_min(M) direct")
    lmax = extremal_eigen(mm.batch, "sup", dom.lo, dom.hi, gap, budget, name="lambda_max(M) direct")
    return {
        "lambda_min": lmin.as_dict(),
        "lambda_max": lmax.as_dict(),
        "boxes": lmin.boxes + lmax.boxes,
        "seconds": time.perf_counter() - t0,
        "thread_cpu_s": time.thread_time() - c0,
        "certified": lmin.certified and lmax.certified,
    }


def measure(robot: str, gap: float, budget: int, baseline_budget: int = 0, direct_budget: int = 0) -> dict:
    """One robot's measurements (see the module doc); with ``baseline_budget`` also the arb baseline,
    with ``direct_budget`` also the proved levels of the full M at both ends."""
    dyn = robot_models.derive(robot_models.load_robot(robot))
    mm = C.MassMatrixBoxes.build(dyn)
    f = mm.function.f
    q = ca.SX.sym("q", len(mm.joints))
    Mfn = ca.Function("M", [q], [ca.densify(ca.vec(mm.function.f._numeric(q)))])
    Jfn = ca.Function("J", [q], [ca.jacobian(Mfn(q), q)])
    rng = np.random.default_rng(0)
    lo, hi = mm.domain.lo, mm.domain.hi
    c = rng.uniform(lo, hi)
    reps = 50
    t0 = time.perf_counter()
    for _ in range(reps):
        f._y([C.arb(float(v)) for v in c])
    natural_ms = (time.perf_counter() - t0) / reps * 1e3
    t0 = time.perf_counter()
    for _ in range(reps):
        f.balls(c - 0.01, c + 0.01)
    centred_ms = (time.perf_counter() - t0) / reps * 1e3
    t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    floor = C.inertia_floor(dyn.robot.model)  # min J when every body inertia is proved PSD (D >= 0)
    # eigen_range's two ends, timed apart, as eigen_range computes them: the lower end through the
    # light joints (articulated) when a root joint suits, the upper end with the leaf folded when that
    # applies, else the direct levels
    dom = mm.domain
    lmin = freed_lambda_min(dyn.robot, mm.batch, mm.joints, dom.lo, dom.hi, gap, budget, floor, "lambda_min(M)")
    method_min = "articulated" if lmin is not None else "direct"
    if lmin is None:
        lmin = extremal_eigen(mm.batch, "inf", dom.lo, dom.hi, gap, budget, floor, "lambda_min(M)")
    lmin_s = time.thread_time() - c0
    lmax = folded_lambda_max(dyn.robot, mm.batch, mm.joints, dom.lo, dom.hi, gap, budget, "lambda_max(M)")
    method_max = "folded" if lmax is not None else "direct"
    if lmax is not None:
        method_max += relaxations(dyn)
    if lmax is None:
        lmax = extremal_eigen(mm.batch, "sup", dom.lo, dom.hi, gap, budget, name="lambda_max(M)")
    r = C.EigenRange("M", lmin, lmax)
    seconds = time.perf_counter() - t0
    thread_s, process_s = time.thread_time() - c0, time.process_time() - p0
    qs = np.zeros((20000, dyn.n))
    qs[:, list(mm.joints)] = rng.uniform(lo, hi, (20000, lo.size))
    ev = np.linalg.eigvalsh(sampling.evaluate_batch(dyn.M, qs))
    sampled = (float(ev[:, 0].min()), float(ev[:, -1].max()))
    inside = r.lambda_min.lower <= sampled[0] and sampled[1] <= r.lambda_max.upper
    pencil = generalised(mm, gap, budget)
    base = baseline(mm, floor, gap, baseline_budget) if baseline_budget else None
    prev = direct(mm, floor, gap, direct_budget) if direct_budget else None
    if prev is not None:
        prev["sampled_inside_certified"] = bool(
            prev["lambda_min"]["lower"] <= sampled[0] and sampled[1] <= prev["lambda_max"]["upper"]
        )
    return {
        "generalised_M_KN_Gamma": pencil,
        "baseline_arb": base,
        "direct_levels": prev,
        "lambda_min_method": method_min,
        "lambda_max_method": method_max,
        "lambda_min_thread_cpu_s": lmin_s,
        "lambda_max_thread_cpu_s": thread_s - lmin_s,
        "robot": robot,
        "active_joints": [j + 1 for j in mm.joints],
        "M_instructions": Mfn.n_instructions(),
        "jacobian_instructions": Jfn.n_instructions(),
        "arb_point_eval_ms": natural_ms,
        "arb_box_eval_ms_natural_and_centred": centred_ms,
        "inertia_floor": floor,
        "lambda_min": r.lambda_min.as_dict(),
        "lambda_max": r.lambda_max.as_dict(),
        "boxes": r.lambda_min.boxes + r.lambda_max.boxes,
        "budget_per_end": budget,
        "seconds": seconds,
        "thread_cpu_s": thread_s,
        "process_cpu_s": process_s,
        "sampled_range": sampled,
        "sampled_inside_certified": bool(inside),
        "certified": r.certified,
    }


def main(argv: list[str] | None = None) -> int:
    """Run and print a markdown table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    p.add_argument("--gap", type=float, default=0.01)
    p.add_argument("--budget", type=int, nargs="+", default=[20000], help="boxes per end: one, or one per robot")
    p.add_argument(
        "--baseline-budget",
        type=int,
        nargs="+",
        default=[0],
        help="also run the arb search: boxes per end (one, or per robot)",
    )
    p.add_argument("--json", type=Path)
    p.add_argument(
        "--direct-budget",
        type=int,
        nargs="+",
        default=[0],
        help="also run the proved levels of the full M at both ends: boxes per end (one, or per robot)",
    )
    args = p.parse_args(argv)
    per_robot = []
    for flag, values in (
        ("--budget", args.budget),
        ("--baseline-budget", args.baseline_budget),
        ("--direct-budget", args.direct_budget),
    ):
        if len(values) not in (1, len(args.robots)):
            p.error(f"{flag} takes one value or one per robot ({len(args.robots)}), got {len(values)}")
        per_robot.append(values * len(args.robots) if len(values) == 1 else values)
    rows = [measure(r, args.gap, b, bb, db) for r, b, bb, db in zip(args.robots, *per_robot)]
    print(
        "| robot | method | inf lambda_min | sup lambda_max | boxes | CPU s (lower + upper) | certified | sampled inside |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        lm, lx = r["lambda_min"], r["lambda_max"]
        print(
            f"| {r['robot']} | {r['lambda_min_method']} lower, {r['lambda_max_method']} upper | "
            f"[{lm['lower']:.6g}, {lm['upper']:.6g}] gap {lm['gap']:.2g} ({lm['boxes']}) | "
            f"[{lx['lower']:.6g}, {lx['upper']:.6g}] gap {lx['gap']:.2g} ({lx['boxes']}) | {r['boxes']} | "
            f"{r['thread_cpu_s']:.1f} ({r['lambda_min_thread_cpu_s']:.1f} + {r['lambda_max_thread_cpu_s']:.1f}) | "
            f"{r['certified']} | {r['sampled_inside_certified']} |"
        )
        for key, label in (
            ("generalised_M_KN_Gamma", "pencil (M, K_N Gamma), same lemmas"),
            ("direct_levels", "direct levels, both ends"),
            ("baseline_arb", "arb baseline"),
        ):
            b = r[key]
            if b:
                cpu = b.get("thread_cpu_s", b.get("process_cpu_s"))
                print(
                    f"| {r['robot']} | {label} | [{b['lambda_min']['lower']:.6g}, {b['lambda_min']['upper']:.6g}] "
                    f"gap {b['lambda_min']['gap']:.2g} | [{b['lambda_max']['lower']:.6g}, "
                    f"{b['lambda_max']['upper']:.6g}] gap {b['lambda_max']['gap']:.2g} | {b['boxes']} | "
                    f"{cpu:.1f} | {b.get('certified', '')} | {b.get('sampled_inside_certified', '')} |"
                )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
