"""The whole ``rled verify --certify`` of the two-link arm against the plain (sampled) ``rled verify``.

``python -m benchmarks.certify_two_link [--rounds 3] [--budget 2000] [--json FILE] [--per-box N]``

Runs the two commands alternately as subprocesses (the real CLI entry point, from a cold start each
time, the compiled-library cache warm) and records per run the wall time, the CPU time of the process
and its children (``resource.RUSAGE_CHILDREN``: the certified suprema run in a forked child on the
second core), and from ``--json``: the boxes, whether every enclosure reached the gap, and rho, varrho.
The ratio certify / plain of the CPU times is the machine-independent number; the wall time is what the
issue's 10 s target is about, and depends on how many of the 2 cores the other users of the machine leave.

``--critical-path``: instead, the CPU seconds of the parent's and the child's halves in one process
(see ``critical_path``), from which the wall time on an idle 2-core machine follows.

``--per-box N``: instead, the cost of one box of the scalar ||phi_1||^2 (rho's first row over (q1, q2, t))
on the same N random boxes, by python-flint arb one box at a time (``controllers.intervals``, natural
extension and centred form) against the batched NumPy interval + affine evaluation
(``controllers.interval_batch.ScalarBoxes``), in thread CPU time, with the mean widths of both enclosures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path


def _rled() -> list[str]:
    exe = Path(sys.executable).with_name("rled")
    return [str(exe)] if exe.exists() else [shutil.which("rled") or "rled"]


def run_once(args: list[str]) -> dict:
    """One CLI run: wall and children CPU seconds, and the parsed JSON output."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    out = subprocess.run(_rled() + args, capture_output=True, text=True, check=True, env=dict(os.environ))
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "report": json.loads(out.stdout)}


def per_box(count: int) -> dict:
    """arb one box at a time against the batched evaluation on the same boxes (see the module doc)."""
    import casadi as ca
    import numpy as np

    from rled import robot_models
    from rled.controllers import certified as C
    from rled.controllers.interval_batch import ScalarBoxes
    from rled.controllers.intervals import IntervalFunction, lower, upper
    from rled.studies.scenario.model import default_scenario

    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    ref = default_scenario(dyn.robot).build_reference(2)
    fn, lo, hi = C._compose(lambda q, v, a, u: ca.sumsqr(dyn.regressor.Phi(q, v, a)[0, :]), dyn, ref, 10.0)
    rng = np.random.default_rng(0)
    c = rng.uniform(lo, hi, (count, lo.size))
    w = 0.05 * (hi - lo) * rng.uniform(0.1, 1.0, (count, 1))
    a_, b_ = c - w / 2, c + w / 2
    F = IntervalFunction(fn)
    t0 = time.thread_time()
    arb_w = [upper(v[0]) - lower(v[0]) for v in (F.balls(x, y) for x, y in zip(a_, b_))]
    t_arb = time.thread_time() - t0
    sb = ScalarBoxes(fn)
    t0 = time.thread_time()
    (fl, fh), _, _ = sb.evaluate(a_, b_)
    t_batch = time.thread_time() - t0
    return {
        "boxes": count,
        "arb_us_per_box": 1e6 * t_arb / count,
        "batch_us_per_box": 1e6 * t_batch / count,
        "ratio_arb_over_batch": t_arb / t_batch,
        "mean_width_arb": float(np.mean(arb_w)),
        "mean_width_batch": float(np.mean(fh - fl)),
    }


def critical_path(budget: int) -> dict:
    """CPU seconds of the two halves that ``rled verify --certify`` runs side by side, in this process:
    the parent's (the sampled verification and the certified positivity) and the forked child's (the
    certified suprema), and of the CLI's start (import and derivation). On an otherwise idle 2-core
    machine the command's wall time is about start + max(parent, child)."""
    t0 = time.process_time()
    from rled import robot_models
    from rled.controllers import certified as C
    from rled.studies.jobs import verify as V
    from rled.studies.scenario.model import default_scenario

    dyn = robot_models.derive(robot_models.load_robot("two_link_benchmark"))
    start = time.process_time() - t0
    sc = default_scenario(dyn.robot)
    t0 = time.process_time()
    V.verify(dyn, scenario=sc)
    sampled = time.process_time() - t0
    act, g = dyn.robot.actuators, sc.gains
    t0 = time.process_time()
    C.certified_positivity(dyn, act.KN, g.Gamma, g.gamma, g.kappa, 0.01, budget)
    positivity = time.process_time() - t0
    t0 = time.process_time()
    b = C.certified_bounds(dyn, sc.build_reference(dyn.n), sc.horizon, 0.01, budget)
    bounds = time.process_time() - t0
    return {
        "start_cpu_s": start,
        "parent_cpu_s": sampled + positivity,
        "sampled_cpu_s": sampled,
        "positivity_cpu_s": positivity,
        "child_bounds_cpu_s": bounds,
        "bounds_boxes": sum(e.boxes for _, e in b.items()),
        "bounds_certified": all(e.certified for _, e in b.items()),
        "estimate_idle_2_core_wall_s": start + max(sampled + positivity, bounds),
        "load_average": os.getloadavg()[0],
    }


def main(argv: list[str] | None = None) -> int:
    """Alternate plain and certified runs; print a markdown table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--budget", type=int, default=2000)
    p.add_argument("--json", type=Path)
    p.add_argument("--per-box", type=int, default=0, metavar="N")
    p.add_argument("--critical-path", action="store_true")
    a = p.parse_args(argv)
    if a.critical_path or a.per_box:
        res = critical_path(a.budget) if a.critical_path else per_box(a.per_box)
        print(json.dumps(res, indent=2))
        if a.json:
            a.json.write_text(json.dumps(res, indent=2) + "\n")
        return 0
    rows = []
    for r in range(a.rounds):
        plain = run_once(["verify", "--json"])
        cert = run_once(["verify", "--json", "--certify", "--budget", str(a.budget)])
        c = cert["report"]["certified"]
        rows.append(
            {
                "round": r + 1,
                "plain_wall_s": plain["wall_s"],
                "plain_cpu_s": plain["cpu_s"],
                "certify_wall_s": cert["wall_s"],
                "certify_cpu_s": cert["cpu_s"],
                "cpu_ratio": cert["cpu_s"] / plain["cpu_s"],
                "boxes": c["boxes"],
                "certified": c["certified"],
                "rho": [c["bounds"]["rho"]["lower"], c["bounds"]["rho"]["upper"]],
                "varrho": [c["bounds"]["varrho"]["lower"], c["bounds"]["varrho"]["upper"]],
                "load_average": os.getloadavg()[0],
            }
        )
        print(json.dumps(rows[-1]), file=sys.stderr)
    print("| round | plain wall / CPU s | certify wall / CPU s | CPU ratio | boxes | all certified | load |")
    print("|---|---|---|---|---|---|---|")
    for x in rows:
        print(
            f"| {x['round']} | {x['plain_wall_s']:.1f} / {x['plain_cpu_s']:.1f} | {x['certify_wall_s']:.1f} / "
            f"{x['certify_cpu_s']:.1f} | {x['cpu_ratio']:.2f} | {x['boxes']} | {x['certified']} | {x['load_average']:.1f} |"
        )
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
