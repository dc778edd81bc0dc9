"""Where ``rled reproduce``'s time goes: a timeline of its threads, in this process.

``python -m benchmarks.reproduce_profile [--progress] [--json FILE]`` (on a warm compiled-code cache:
run ``rled reproduce`` once before)

Runs ``studies.jobs.reproduce.reproduce`` as ``rled reproduce --no-progress`` does (the robot
derived first; ``--progress`` forces the progress bars, 100 C calls per run) and records, for every
compiled run, the thread it ran on, its interval, the wall time inside its C calls (the run's
``wall_s``), the thread CPU time of the whole loop and the elapsed time outside the calls (the
waits for the GIL between calls and the progress bar), and the intervals of the main thread's
CPU-bound phases (building the laws, the figures) and of the log compression. Then each law of
the scenario alone through ``run_scenario`` in the same process (its simulator built beforehand),
for its ``wall_s`` and the thread CPU time of the call.

CPU time below the wall time inside the calls means the run lost its core to another thread (time
slices); CPU time above the API's means the calls themselves did more work or stalled (caches,
memory bandwidth); a gap outside the calls means the run waited for the GIL.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

from rled.codegen import simulator as simulator_module
from rled.robot_models import derive, load_robot
from rled.studies.jobs import reproduce as job
from rled.studies.scenario.model import paper_scenario
from rled.studies.simulate.run import build_simulators, run_scenario

PHASES = ("build_simulators", "diagnostic_figures", "save_timeseries", "scenario_metrics")
"""The functions of the job whose intervals are recorded, besides the compiled runs."""


class Timeline:
    """Intervals recorded from any thread, relative to the timeline's start."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.events: list[dict] = []
        self._lock = threading.Lock()

    def add(self, **event: object) -> None:
        with self._lock:
            self.events.append(event)

    def timed(self, kind: str, fn):
        """``fn`` recording its interval and thread CPU time as ``kind``."""

        def wrapper(*args, **kwargs):
            start, cpu = time.perf_counter(), time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                end = time.perf_counter()
                self.add(
                    kind=kind,
                    thread=threading.current_thread().name,
                    start=start - self.t0,
                    end=end - self.t0,
                    cpu=time.thread_time() - cpu,
                )

        return wrapper


def instrument(timeline: Timeline) -> None:
    """Record every compiled run's loop and the job's phases (for this process)."""
    loop = simulator_module.CompiledSimulator._loop

    def timed_loop(self, plan, *args, **kwargs):
        start, cpu = time.perf_counter(), time.thread_time()
        status, done, inside = loop(self, plan, *args, **kwargs)
        end = time.perf_counter()
        timeline.add(
            kind="run",
            name=self.name,
            steps=plan.steps,
            thread=threading.current_thread().name,
            start=start - timeline.t0,
            end=end - timeline.t0,
            cpu=time.thread_time() - cpu,
            inside=inside,
        )
        return status, done, inside

    simulator_module.CompiledSimulator._loop = timed_loop
    for name in PHASES:
        setattr(job, name, timeline.timed(name, getattr(job, name)))
    figure_set = job.figure_set
    job.figure_set = lambda name: timeline.timed("figures", figure_set(name))


def _law_of(simulator: str) -> str | None:
    """The law a compiled run's name (``<robot>_<law>_...``) names: the longest that fits."""
    laws = [law for law in paper_scenario().laws if f"_{law}_" in simulator]
    return max(laws, key=len) if laws else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--progress", action="store_true", help="show the progress bars (100 C calls per run)")
    parser.add_argument("--json", type=Path, default=None, help="write the timeline here")
    args = parser.parse_args(argv)
    timeline = Timeline()
    instrument(timeline)
    scenario = paper_scenario()
    dynamics = derive(load_robot(scenario.robot))
    with tempfile.TemporaryDirectory(prefix="rled-profile-") as tmp:
        timeline.t0 = time.perf_counter()
        cpu = time.process_time()
        result = job.reproduce(Path(tmp) / "out", scenario, progress=args.progress or False, dynamics=dynamics)
        process_cpu = time.process_time() - cpu
    events = sorted(timeline.events, key=lambda e: e["start"])
    steps = round(scenario.horizon / scenario.dt)
    api = {}
    for law in scenario.laws:
        alone = scenario.only(law)
        simulators = build_simulators(alone, dynamics)
        start = time.thread_time()
        run = run_scenario(alone, progress=False, simulators=simulators)
        api[law] = {"wall_s": run.runs[law].result.wall_s, "cpu_s": time.thread_time() - start}
    print(f"reproduce: {result.wall_s:.2f} s wall, {process_cpu:.2f} s CPU of the process\n")
    print("| start | end | thread | what | inside C calls | thread CPU | outside calls |")
    print("|---|---|---|---|---|---|---|")
    for e in events:
        if e["kind"] == "run":
            what = f"{e['name']} ({e['steps']} steps)"
            inside = f"{e['inside']:.3f}"
            outside = f"{e['end'] - e['start'] - e['inside']:.3f}"
        else:
            what, inside, outside = e["kind"], "", ""
        print(f"| {e['start']:.2f} | {e['end']:.2f} | {e['thread']} | {what} | {inside} | {e['cpu']:.3f} | {outside} |")
    print("\nthe scenario's laws (the runs metrics.json reports) against the same law through the API:\n")
    print("| law | wall_s | thread CPU | CPU / wall_s | outside calls | API wall_s | API CPU | wall_s / API wall_s |")
    print("|---|---|---|---|---|---|---|---|")
    for law in scenario.laws:
        (e,) = [e for e in events if e["kind"] == "run" and e["steps"] == steps and _law_of(e["name"]) == law]
        a = api[law]
        print(
            f"| {law} | {e['inside']:.3f} | {e['cpu']:.3f} | {e['cpu'] / e['inside']:.2f} | "
            f"{e['end'] - e['start'] - e['inside']:.3f} | {a['wall_s']:.3f} | {a['cpu_s']:.3f} | "
            f"{e['inside'] / a['wall_s']:.2f} |"
        )
    if args.json is not None:
        args.json.write_text(json.dumps({"wall_s": result.wall_s, "events": events, "api": api}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
