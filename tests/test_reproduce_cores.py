"""The reproduction's orchestration on the cores (issue 21, "no slowdown in the CLI").

Oracles: the intervals the CPU-bound work actually ran in (recorded around each compiled loop,
each law's build, the figures and the log compression) never overlap more than there are cores;
the slots are granted in the order asked; each law's ``wall_s`` in metrics.json is the time its
compiled loop reported (not the call around it, nor the scenario's). No wall-clock assertion.
"""

from __future__ import annotations

import json
import threading
import time

import pytest

from rled.codegen import simulator as simulator_module
from rled.studies.jobs import reproduce as job
from rled.studies.scenario.model import paper_scenario


def _max_overlap(intervals: list[tuple[float, float]]) -> int:
    """The most intervals open at one instant (an interval ending where another starts: not both)."""
    edges = sorted([(a, 1) for a, _ in intervals] + [(b, -1) for _, b in intervals], key=lambda e: (e[0], e[1]))
    open_, most = 0, 0
    for _, step in edges:
        open_ += step
        most = max(most, open_)
    return most


def test_core_slots_hold_at_most_cores_and_go_in_the_order_asked():
    slots = job.CoreSlots(2)
    guard = threading.Lock()
    entered: list[int] = []
    inside = [0, 0]  # now, most

    def task(k: int) -> None:
        with slots.held():
            with guard:
                entered.append(k)
                inside[0] += 1
                inside[1] = max(inside[1], inside[0])
            time.sleep(0.002)
            with guard:
                inside[0] -= 1

    threads = [threading.Thread(target=task, args=(k,)) for k in range(8)]
    with slots.held(), slots.held():  # both slots taken: every task queues, in the order started
        for k, thread in enumerate(threads):
            thread.start()
            while slots.waiting < k + 1:
                time.sleep(0.001)
        assert entered == []
    for thread in threads:
        thread.join(timeout=30)
    assert entered == list(range(8))
    assert inside[1] == 2


def test_core_slots_refuse_no_cores():
    with pytest.raises(ValueError, match="cores=0"):
        job.CoreSlots(0)


@pytest.mark.slow
@pytest.mark.parametrize("cores", [1, 2])
def test_reproduce_runs_no_more_cpu_bound_threads_than_cores(cores, tmp_path, monkeypatch, two_link_dynamics):
    intervals: list[tuple[float, float]] = []
    loops: list[tuple[str, int, float]] = []  # simulator, steps, the seconds its _loop reported
    guard = threading.Lock()

    def timed(fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                with guard:
                    intervals.append((start, time.perf_counter()))

        return wrapper

    original_loop = simulator_module.CompiledSimulator._loop

    def loop(self, plan, *args, **kwargs):
        status, done, seconds = timed(original_loop)(self, plan, *args, **kwargs)
        with guard:
            loops.append((self.name, plan.steps, seconds))
        return status, done, seconds

    monkeypatch.setattr(simulator_module.CompiledSimulator, "_loop", loop)
    for name in ("build_simulators", "diagnostic_figures", "save_timeseries"):
        monkeypatch.setattr(job, name, timed(getattr(job, name)))
    figure_set = job.figure_set
    monkeypatch.setattr(job, "figure_set", lambda name: timed(figure_set(name)))
    monkeypatch.setattr(job, "SIDE_BY_SIDE", cores)

    scenario = paper_scenario().replace(horizon=0.6, laws=("full", "torque_level"))
    result = job.reproduce(tmp_path / "out", scenario, progress=False, dynamics=two_link_dynamics)

    # 2 laws + their dt/2 runs + the order study's 4 runs (over 0.5 s: told apart by their steps), 2 builds, 2 figure sets, 1 compression
    assert len(loops) == 2 + 2 + 4 and len(intervals) == 8 + 2 + 2 + 1
    assert _max_overlap(intervals) <= cores
    metrics = json.loads((result.out_dir / "metrics.json").read_text())
    steps = round(scenario.horizon / scenario.dt)
    for law, m in metrics["laws"].items():
        (own,) = [s for name, n, s in loops if n == steps and name.startswith(f"two_link_benchmark_{law}_")]
        assert m["wall_s"] == own, f"{law}: metrics.json wall_s {m['wall_s']} is not its loop's {own}"
