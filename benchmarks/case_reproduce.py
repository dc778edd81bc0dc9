"""Case 9: the whole ``rled reproduce`` (5 laws, step halving, order study, figures, report), warm cache.

Each run is the real entry point in a fresh interpreter (``python -m rled.studies.cli reproduce``), so
the wall time includes the imports. The first run fills the benchmark's cache (not timed); then
``repeats`` timed runs alternate with the same command without its checks (``--no-halving``).
Side by side in the same runs: the sum of the five laws' own loop times (``wall_s`` per law in
metrics.json), i.e. what the reproduction costs beyond simulating the scenario once. The load
average is read before each run: the machine may be shared.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from .common import Context, fmt, table

GOAL_S = 10.0


def _reproduce(out: Path, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "rled.studies.cli", "reproduce", "--out", str(out), "--no-progress", *extra]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    loops = sum(m["wall_s"] for m in metrics["laws"].values())
    return {"wall_s": wall, "load_before": load, "laws_loop_s": loops, "reported_wall_s": metrics["wall_s"]}


def run(ctx: Context, results: dict | None = None) -> dict:
    work = ctx.settings.work_dir / "reproduce"
    repeats = 1 if ctx.settings.quick else 3
    work.mkdir(parents=True, exist_ok=True)
    _reproduce(work / "warm")  # fills the cache: every later run is warm
    out: dict = {"repeats": repeats, "with_checks": [], "no_halving": []}
    for k in range(repeats):
        out["with_checks"].append(_reproduce(work / f"checks{k}"))
        out["no_halving"].append(_reproduce(work / f"plain{k}", "--no-halving"))
    return out


def report(res: dict) -> str:
    rows = []
    for kind, label in (("with_checks", "rled reproduce"), ("no_halving", "rled reproduce --no-halving")):
        for r in res[kind]:
            rows.append(
                [
                    label,
                    fmt(r["wall_s"], 3),
                    fmt(r["laws_loop_s"], 3),
                    fmt(r["wall_s"] / r["laws_loop_s"], 3),
                    f"{r['load_before']:.2f}",
                ]
            )
    return table(["command (warm cache)", "wall [s]", "5 law loops [s]", "wall / loops", "load before"], rows)


def targets(res: dict) -> list[dict]:
    best = min(r["wall_s"] for r in res["with_checks"])
    loads = ", ".join(f"{r['load_before']:.1f}" for r in res["with_checks"])
    return [
        {
            "target": f"rled reproduce with its checks < {GOAL_S:g} s (warm cache)",
            "goal": GOAL_S,
            "value": best,
            "met": best < GOAL_S,
            "detail": f"best of {len(res['with_checks'])}, load averages {loads}",
        }
    ]
