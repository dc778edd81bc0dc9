"""Each law's simulation inside ``rled reproduce`` against the same run through the Python API.

Issue 21 asks that the simulations of ``rled reproduce`` run at the speed of the API (the figures,
the step check and the other laws must not hold the simulation thread), with each law's ``wall_s``
in metrics.json the simulation's own time. Side by side, alternating, on a warm cache:

* the CLI: ``python -m rled.studies.cli reproduce --out DIR --no-progress`` in a fresh interpreter
  (the whole command's wall time, and each law's ``wall_s`` from its metrics.json);
* the API, in this process: for each law, ``run_scenario(paper_scenario().only(law))``, the
  dynamics derived once beforehand as an API user holds them: its ``wall_s`` (the same quantity as
  the CLI's: the time inside the C calls) and the wall time around the call (everything the law's
  simulation costs through the API).

The like-for-like ratio per law is CLI ``wall_s`` / API ``wall_s`` (medians over the rounds); the
target is <= 1.2. CLI ``wall_s`` / API call time is printed beside it.

    python -m benchmarks.reproduce_vs_api --rounds 3 --json benchmarks/results-reproduce-vs-api.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rled.robot_models import derive, load_robot
from rled.studies.scenario.model import paper_scenario
from rled.studies.simulate.run import run_scenario

TARGET_RATIO = 1.2


def cli_round(out: Path) -> dict:
    """One ``rled reproduce`` in a fresh interpreter: its wall time and each law's ``wall_s``."""
    cmd = [sys.executable, "-m", "rled.studies.cli", "reproduce", "--out", str(out), "--no-progress"]
    load = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    laws = {name: float(m["wall_s"]) for name, m in metrics["laws"].items()}
    return {"command_wall_s": wall, "load_before": load, "laws_wall_s": laws}


def api_round(dynamics, laws: list[str]) -> dict[str, dict[str, float]]:
    """Each law alone through ``run_scenario``: its ``wall_s`` and the wall time around the call."""
    scenario = paper_scenario()
    times = {}
    for law in laws:
        start = time.perf_counter()
        run = run_scenario(scenario.only(law), dynamics=dynamics, progress=False)
        times[law] = {"call_s": time.perf_counter() - start, "wall_s": float(run.runs[law].result.wall_s)}
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    dynamics = derive(load_robot("two_link_benchmark"))
    laws = list(paper_scenario().laws)
    with tempfile.TemporaryDirectory(prefix="rled-repro-api-") as tmp:
        cli_round(Path(tmp) / "warm")  # fills the compiled-code cache; not timed
        api_round(dynamics, laws)
        rounds = []
        for k in range(args.rounds):
            cli = cli_round(Path(tmp) / f"r{k}")
            api = api_round(dynamics, laws)
            rounds.append({"cli": cli, "api": api})
    summary = {}
    for law in laws:
        cli_med = statistics.median(r["cli"]["laws_wall_s"][law] for r in rounds)
        api_med = statistics.median(r["api"][law]["wall_s"] for r in rounds)
        call_med = statistics.median(r["api"][law]["call_s"] for r in rounds)
        summary[law] = {
            "cli_wall_s": cli_med,
            "api_wall_s": api_med,
            "api_call_s": call_med,
            "ratio": cli_med / api_med,
            "ratio_to_call": cli_med / call_med,
        }
    command = [r["cli"]["command_wall_s"] for r in rounds]
    print("| law | CLI wall_s | API wall_s | ratio | API call | CLI wall_s / API call |")
    print("|---|---|---|---|---|---|")
    for law, s in summary.items():
        print(
            f"| {law} | {s['cli_wall_s']:.3f} s | {s['api_wall_s']:.3f} s | {s['ratio']:.2f} "
            f"| {s['api_call_s']:.3f} s | {s['ratio_to_call']:.2f} |"
        )
    print(f"whole `rled reproduce`: {', '.join(f'{w:.2f}' for w in command)} s wall")
    worst = max(s["ratio"] for s in summary.values())
    print(f"worst ratio {worst:.2f} (target <= {TARGET_RATIO}): {'met' if worst <= TARGET_RATIO else 'not met'}")
    if args.json is not None:
        args.json.write_text(json.dumps({"rounds": rounds, "summary": summary, "command_wall_s": command}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
