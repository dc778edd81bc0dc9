"""``python -m benchmarks [--quick] [--json FILE] [--markdown FILE] [--cases ...]``

Runs every case in one process (comparisons side by side, repeated), prints markdown tables,
checks the targets, and writes the results and the machine to JSON. Compiled code goes to a
temporary RLED_CACHE_DIR created for the run, so every compile time is cold (warm times are
measured explicitly where they matter) and the user's cache is never touched.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import tempfile
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path

from rled.codegen.sliding import Switching

HERE = Path(__file__).resolve().parent

CASES = {
    "simulation": ("1. Closed-loop simulation step (two-link)", "case_simulation"),
    "control_step": ("2. Control step as generated C, with Pinocchio anchors", "case_control_step"),
    "phi_dot": ("3. The exact regressor derivative Φ̇ against Φ", "case_phi_dot"),
    "cost_growth": ("4. Cost growth with n: derive, build, generate, compile", "case_cost_growth"),
    "memory": ("5. Peak memory of a long simulation (subprocess)", "case_memory"),
    "pinocchio_sx": ("6. Symbolic dynamics against Pinocchio's algorithms on casadi::SX", "case_pinocchio_sx"),
    "scheme": ("7. Exponential scheme: accuracy and speed against RK4, NumPy, cvodes, Radau", "case_scheme"),
    "n_dof": ("8. n-DoF simulators (ur5, panda): build, run and step, exponential against RK4", "case_n_dof"),
    "reproduce": ("9. The whole rled reproduce, warm cache", "case_reproduce"),
    "adaptive": ("10. Boundary-layer law: the adaptive scheme against cvodes, side by side", "case_adaptive"),
    "work_precision": (
        "11. Boundary-layer law: work-precision diagram against cvodes, Radau, BDF",
        "case_work_precision",
    ),
}


def _targets(results: dict) -> list[dict]:
    """Each target of the issue: the measured number and whether it is met."""
    out = []
    sim = results.get("simulation")
    if sim:
        for key, label, goal in (
            ("numpy", "compiled ≥ 100× faster than the NumPy loop", 100.0),
            ("vm_stages", "compiled ≥ 20× faster than the CasADi VM (per-stage calls)", 20.0),
            ("vm_buffer", "(context) compiled vs the VM without Python overhead (buffer call)", 20.0),
        ):
            default = {k: r for k, r in sim["laws"].items() if r["switching_rule"] == Switching.IMPLICIT}
            worst = min(r["speedup_vs_compiled"][key]["median"] for r in default.values())
            per_law = {k: r["speedup_vs_compiled"][key]["median"] for k, r in default.items()}
            out.append(
                {
                    "target": label,
                    "goal": goal,
                    "value": worst,
                    "met": worst >= goal,
                    "detail": "median speed-up per law: " + ", ".join(f"{k} {v:.0f}×" for k, v in per_law.items()),
                }
            )
    phi = results.get("phi_dot")
    if phi:
        worst = max(r["instruction_ratio"] for r in phi["robots"].values())
        out.append(
            {
                "target": "Φ̇ ≤ 3× Φ in instructions",
                "goal": 3.0,
                "value": worst,
                "met": worst <= 3.0,
                "detail": ", ".join(f"{k} {r['instruction_ratio']:.2f}" for k, r in phi["robots"].items()),
            }
        )
    growth = results.get("cost_growth")
    panda = growth["robots"].get("panda") if growth else None
    if panda:
        t = panda["times"]["full.pipeline_s"]
        out.append(
            {
                "target": "panda full law: derive + generate + compile < 60 s",
                "goal": 60.0,
                "value": t["max"],
                "met": t["max"] < 60.0,
                "detail": f"median {t['median']:.2f} s, worst {t['max']:.2f} s (cold compile)",
            }
        )
    if results.get("scheme"):
        from .case_scheme import targets as scheme_targets

        out += scheme_targets(results["scheme"])
    if results.get("adaptive"):
        from .case_adaptive import targets as adaptive_targets

        out += adaptive_targets(results["adaptive"])
    if results.get("work_precision"):
        from .case_work_precision import targets as work_precision_targets

        out += work_precision_targets(results["work_precision"])
    if results.get("n_dof"):
        from .case_n_dof import targets as n_dof_targets

        out += n_dof_targets(results["n_dof"])
    mem = results.get("memory")
    if mem:
        peak = mem["peak_bytes"] / 1024**2
        out.append(
            {
                "target": f"peak RSS of a {mem['steps']:.0e}-step simulation < 300 MB",
                "goal": 300.0,
                "value": peak * 1024**2 / 1e6,
                "met": peak * 1024**2 / 1e6 < 300.0,
                "detail": f"{peak:.1f} MiB peak ({peak * 1.048576:.1f} MB), baseline "
                f"{mem['baseline_peak_bytes'] / 1024**2:.1f} MiB",
            }
        )
    if results.get("reproduce"):
        from .case_reproduce import targets as reproduce_targets

        out += reproduce_targets(results["reproduce"])
    pinsx = results.get("pinocchio_sx")
    if pinsx and "robots" in pinsx:
        from .case_pinocchio_sx import targets as pinsx_targets

        out.extend(pinsx_targets(pinsx))
    return out


def _targets_table(targets: list[dict]) -> str:
    from .common import fmt, table

    rows = []
    for t in targets:
        context = t["target"].startswith("(context)")
        status = "context" if context else ("met" if t["met"] else "MISSED")
        rows.append([t["target"], fmt(t["value"]), status, t["detail"]])
    return table(["target", "measured", "status", "detail"], rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[1])
    parser.add_argument("--quick", action="store_true", help="small sizes, about a minute")
    parser.add_argument(
        "--json",
        type=Path,
        default=None,
        help="results file (default benchmarks/results.json; benchmarks/results-quick.json with --quick)",
    )
    parser.add_argument("--markdown", type=Path, default=None, help="also write the tables to this file")
    parser.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES), help="run only these cases")
    parser.add_argument("--keep-work", action="store_true", help="keep the temporary work/cache directory")
    args = parser.parse_args(argv)

    json_path = args.json or HERE / ("results-quick.json" if args.quick else "results.json")
    work = Path(tempfile.mkdtemp(prefix="rled-bench-"))
    os.environ["RLED_CACHE_DIR"] = str(work / "cache")  # cold compiles; children inherit it
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    try:
        return _run(args, json_path, work)
    finally:
        if args.keep_work:
            print(f"work directory kept: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


def _run(args: argparse.Namespace, json_path: Path, work: Path) -> int:
    import importlib

    from .common import Context, Settings, machine

    settings = Settings.create(args.quick, work)
    ctx = Context(settings)
    info = machine()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    blocks = [
        f"# rled benchmarks ({'quick' if args.quick else 'full'} run, {started})",
        f"Machine: {info['cpu']} ({info['cores']} cores, {info['cores_usable']} usable), {info['os']}; "
        f"Python {info['python']}, NumPy {info['numpy']}, CasADi {info['casadi']}, Pinocchio {info['pinocchio']}; "
        f"{info['compiler_version']}. Load average at start {load_start[0]:.2f} (1 min) -- the machine may be "
        "shared; read the minima as well as the medians.",
    ]
    print("\n\n".join(blocks), flush=True)
    results: dict = {}
    timings: dict = {}
    errors: dict = {}
    for key in args.cases:
        title, module_name = CASES[key]
        module = importlib.import_module(f".{module_name}", __package__)
        t0 = time.perf_counter()
        try:
            res = module.run(ctx) if key == "simulation" else module.run(ctx, results)
            results[key] = res
            text = module.report(res)
        except Exception:  # a failing case is reported, the others still run
            errors[key] = traceback.format_exc()
            text = f"**failed**:\n\n```\n{errors[key]}\n```"
        timings[key] = time.perf_counter() - t0
        block = f"## {title}\n\n{text}\n\n_case wall time {timings[key]:.1f} s_"
        blocks.append(block)
        print("\n" + block, flush=True)

    try:
        targets = _targets(results)
    except Exception:  # e.g. a partial run: report, do not lose the results
        errors["targets"] = traceback.format_exc()
        targets = []
    total = time.perf_counter() - t_start
    load_end = os.getloadavg()
    block = (
        f"## Targets\n\n{_targets_table(targets)}\n\n_total wall time {total:.1f} s; load average at the "
        f"end {load_end[0]:.2f} (1 min), {load_end[1]:.2f} (5 min)_"
    )
    blocks.append(block)
    print("\n" + block, flush=True)

    payload = {
        "started": started,
        "quick": args.quick,
        "wall_s": total,
        "case_wall_s": timings,
        "load_average": {"start": list(load_start), "end": list(load_end)},
        "machine": info,
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in settings.__dict__.items()},
        "targets": targets,
        "errors": errors,
        "cases": results,
    }
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    print(f"\nresults written to {json_path}", flush=True)
    if args.markdown:
        args.markdown.write_text("\n\n".join(blocks) + "\n")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
