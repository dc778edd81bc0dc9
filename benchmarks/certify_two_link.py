"""The whole ``rled verify --certify`` of the two-link arm against the plain (sampled) ``rled verify``.

``python -m benchmarks.certify_two_link [--rounds 3] [--budget 2000] [--json FILE]``

Runs the two commands alternately as subprocesses (the real CLI entry point, from a cold start each
time, the compiled-library cache warm) and records per run the wall time, the CPU time of the process
and its children (``resource.RUSAGE_CHILDREN``: the certified suprema run in a forked child on the
second core), and from ``--json``: the boxes, whether every enclosure reached the gap, and rho, varrho.
The ratio certify / plain of the CPU times is the machine-independent number; the wall time is what the
issue's 10 s target is about, and depends on how many of the 2 cores the other users of the machine leave.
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


def main(argv: list[str] | None = None) -> int:
    """Alternate plain and certified runs; print a markdown table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--budget", type=int, default=2000)
    p.add_argument("--json", type=Path)
    a = p.parse_args(argv)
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
