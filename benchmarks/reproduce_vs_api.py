"""Each law's simulation inside ``rled reproduce`` against the same run through the Python API.

Issue 21 asks that the simulations of ``rled reproduce`` run at the speed of the API (the figures,
the step check and the other laws must not hold the simulation thread), with each law's ``wall_s``
in metrics.json the simulation's own time. Side by side, alternating, on a warm cache:

* the CLI: ``python -m rled.studies.cli reproduce --out DIR --no-progress`` in a fresh interpreter
  (the whole command's wall time and its user CPU, and each law's ``wall_s`` from its
  metrics.json); with ``--ref REV`` also the same command of that git revision (exported with
  ``git archive``, first on ``PYTHONPATH``, as ``reproduce_before_after.py`` runs it), the order
  of the two alternating, and their outputs compared (identical apart from wall times);
* the API, in this process: for each law, ``run_scenario(paper_scenario().only(law))``, the
  dynamics derived once beforehand as an API user holds them: its ``wall_s`` (the same quantity as
  the CLI's: the time inside the C calls) and the wall time around the call (everything the law's
  simulation costs through the API).

The like-for-like ratio per law is CLI ``wall_s`` / API ``wall_s`` (medians over the rounds); the
target is <= 1.2. CLI ``wall_s`` / API call time is printed beside it, and the ratio of the
minima over the rounds (the least disturbed run of each, on a machine shared with others).

    python -m benchmarks.reproduce_vs_api --rounds 3 [--ref REV] --json benchmarks/results-reproduce-vs-api.json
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

from .reproduce_before_after import REPO, export, same_results

TARGET_RATIO = 1.2


def cli_round(out: Path, tree: Path = REPO) -> dict:
    """One ``rled reproduce`` of ``tree`` in a fresh interpreter: its wall and user CPU time, each law's ``wall_s``."""
    cmd = [sys.executable, "-m", "rled.studies.cli", "reproduce", "--out", str(out), "--no-progress"]
    env = os.environ if tree == REPO else {**os.environ, "PYTHONPATH": str(tree)}
    load = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode() if proc.stderr else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} in {tree} failed: {err[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    laws = {name: float(m["wall_s"]) for name, m in metrics["laws"].items()}
    return {"command_wall_s": wall, "user_s": usage.ru_utime, "load_before": load, "laws_wall_s": laws}


def api_round(dynamics, laws: list[str]) -> dict[str, dict[str, float]]:
    """Each law alone through ``run_scenario``: its ``wall_s`` and the wall time around the call."""
    scenario = paper_scenario()
    times = {}
    for law in laws:
        start = time.perf_counter()
        run = run_scenario(scenario.only(law), dynamics=dynamics, progress=False)
        times[law] = {"call_s": time.perf_counter() - start, "wall_s": float(run.runs[law].result.wall_s)}
    return times


def summarize(rounds: list[dict], tree: str, laws: list[str]) -> dict:
    """Per law the medians of the CLI of ``tree`` and of the API, and the command's wall times."""
    per_law = {}
    for law in laws:
        cli = [r[tree]["laws_wall_s"][law] for r in rounds]
        api = [r["api"][law]["wall_s"] for r in rounds]
        call_med = statistics.median(r["api"][law]["call_s"] for r in rounds)
        per_law[law] = {
            "cli_wall_s": statistics.median(cli),
            "api_wall_s": statistics.median(api),
            "api_call_s": call_med,
            "ratio": statistics.median(cli) / statistics.median(api),
            "ratio_to_call": statistics.median(cli) / call_med,
            "cli_min_wall_s": min(cli),
            "api_min_wall_s": min(api),
            "ratio_of_minima": min(cli) / min(api),
        }
    return {
        "laws": per_law,
        "command_wall_s": [r[tree]["command_wall_s"] for r in rounds],
        "user_s": [r[tree]["user_s"] for r in rounds],
        "load_before": [r[tree]["load_before"] for r in rounds],
    }


def _print(name: str, summary: dict) -> None:
    print(f"\n{name}:\n")
    print(
        "| law | CLI wall_s | API wall_s | ratio | API call | CLI wall_s / API call | CLI min | API min | ratio of minima |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for law, s in summary["laws"].items():
        print(
            f"| {law} | {s['cli_wall_s']:.3f} s | {s['api_wall_s']:.3f} s | {s['ratio']:.2f} "
            f"| {s['api_call_s']:.3f} s | {s['ratio_to_call']:.2f} | {s['cli_min_wall_s']:.3f} s "
            f"| {s['api_min_wall_s']:.3f} s | {s['ratio_of_minima']:.2f} |"
        )
    command = sorted(summary["command_wall_s"])
    print(
        f"whole `rled reproduce`: {', '.join(f'{w:.2f}' for w in summary['command_wall_s'])} s wall "
        f"(min {command[0]:.2f}, median {statistics.median(command):.2f}), user CPU median "
        f"{statistics.median(summary['user_s']):.2f} s, load before {', '.join(f'{x:.1f}' for x in summary['load_before'])}"
    )
    worst = max(s["ratio"] for s in summary["laws"].values())
    print(f"worst ratio {worst:.2f} (target <= {TARGET_RATIO}): {'met' if worst <= TARGET_RATIO else 'not met'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--ref", default=None, help="also run the CLI of this git revision, alternating")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    dynamics = derive(load_robot("two_link_benchmark"))
    laws = list(paper_scenario().laws)
    with tempfile.TemporaryDirectory(prefix="rled-repro-api-") as tmp:
        work = Path(tmp)
        trees = {"cli": REPO} if args.ref is None else {"cli": REPO, "ref": export(args.ref, work / "ref")}
        for name, tree in trees.items():
            cli_round(work / f"warm-{name}", tree)  # fills the compiled-code cache; not timed
        api_round(dynamics, laws)
        rounds = []
        for k in range(args.rounds):
            order = list(trees) if k % 2 == 0 else list(reversed(trees))
            measured: dict = {name: cli_round(work / f"{name}{k}", trees[name]) for name in order}
            measured["api"] = api_round(dynamics, laws)
            rounds.append(measured)
            print(f"round {k}: " + json.dumps(measured), flush=True)
        identical = None if args.ref is None else same_results(work / "ref0", work / "cli0")
    summaries = {name: summarize(rounds, name, laws) for name in trees}
    if args.ref is not None:
        _print(f"`rled reproduce` of {args.ref}", summaries["ref"])
        print(f"\nmetrics and time series of {args.ref} and this tree identical apart from wall times: {identical}")
    _print("`rled reproduce` of this tree", summaries["cli"])
    if args.json is not None:
        args.json.write_text(
            json.dumps({"ref": args.ref, "rounds": rounds, "summary": summaries, "identical": identical}, indent=1)
        )
    return 0 if identical in (None, True) else 1


if __name__ == "__main__":
    raise SystemExit(main())
