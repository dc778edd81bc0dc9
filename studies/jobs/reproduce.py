"""The main job: reproduce Section IV — run, step-halving check, metrics, figures, report."""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import ParamSpec, TypeVar

from ... import robot_models
from ...codegen.schemes import Scheme
from ...controllers import law_spec
from ..results.figures import diagnostic_figures, figure_set, save_timeseries
from ..results.metrics import scenario_metrics
from ..results.owned_output import check_target, owned_output
from ..results.report import step_halving, write_report
from ..scenario.model import Scenario, paper_scenario
from ..simulate.convergence import PendingConvergence
from ..simulate.run import PendingScenario, ScenarioDiverged, ScenarioRun, build_simulators

log = logging.getLogger(__name__)
_P = ParamSpec("_P")
_T = TypeVar("_T")

SIDE_BY_SIDE = 4
"""Most CPU-bound threads at once (one per core up to this, :class:`CoreSlots`): each run is one
thread in the compiled loop, the main thread building laws or drawing figures another."""


@dataclass(frozen=True)
class Reproduction:
    """What a reproduction wrote, and its metrics."""

    out_dir: Path
    metrics: dict
    files: tuple[Path, ...]
    wall_s: float


def reproduce(
    out_dir: str | Path = "rled-reproduce",
    scenario: Scenario | None = None,
    halving: bool = True,
    progress: bool | None = None,
    dynamics: robot_models.Dynamics | None = None,
    force: bool = False,
    command: str = "rled reproduce",
) -> Reproduction:
    """Run ``scenario`` (Section IV by default) and write figures, metrics.json, report.md and .npz files.

    ``dynamics``: the scenario's robot, already derived (derived here when omitted).

    ``out_dir`` is written as an owned output directory (:mod:`studies.results.owned_output`): checked before
    the run, assembled aside and moved into place complete, with ``rled-manifest.json``.
    """
    start = time.perf_counter()
    scenario = scenario or paper_scenario()
    target = check_target(out_dir, force)
    diverged: ScenarioDiverged | None = None
    with owned_output(target, command, force=force) as staging:
        try:
            metrics, files, wall = _run_and_write(scenario, dynamics, staging, halving, progress, start)
        except ScenarioDiverged as exc:
            diverged = exc
            files = _write_diverged(exc, staging)
    if diverged is not None:
        completed = list(diverged.completed.runs)
        diverged.args = (
            f"{diverged.args[0]}; wrote {'the completed law(s) ' + ', '.join(completed) + ' and ' if completed else ''}"
            f"the partial log of {diverged.law!r} (timeseries_{diverged.law}_partial.npz, divergence.json) to {target}",
        )
        raise diverged
    written = tuple(target / p.relative_to(staging) for p in files)
    log.info("reproduction written to %s in %.2f s", target, wall)
    return Reproduction(out_dir=target, metrics=metrics, files=written, wall_s=wall)


def _write_diverged(exc: ScenarioDiverged, out: Path) -> list[Path]:
    """What a diverged scenario still tells: the completed laws' metrics and logs, the partial log."""
    files = save_timeseries(exc.completed, out)
    partial = save_timeseries(
        ScenarioRun(exc.completed.scenario, exc.completed.dynamics, {exc.law: exc.partial}, 0.0), out
    )
    for path in partial:
        files.append(path.rename(path.with_name(f"{path.stem}_partial{path.suffix}")))
    metrics = scenario_metrics(exc.completed)
    metrics["diverged"] = {
        "law": exc.law,
        "t": float(exc.t),
        "step": int(exc.step),
        "message": str(exc),
        "completed_laws": list(exc.completed.runs),
        "logged_rows": int(exc.result.t.size),
    }
    path = out / "divergence.json"
    path.write_text(json.dumps(metrics, indent=2))
    return [*files, path]


def _run_and_write(
    scenario: Scenario,
    dynamics: robot_models.Dynamics | None,
    out: Path,
    halving: bool,
    progress: bool | None,
    start: float,
) -> tuple[dict, list[Path], float]:
    """Build every law once, run the scenario, its dt/2 check and the order study on the cores (the
    compiled loop releases the GIL) and draw the figures while the checks run, never more
    CPU-bound threads at once than cores (:class:`CoreSlots`): the main thread holds a core while
    it builds the laws, loads matplotlib and draws, and lends it to the runs while it waits, so
    that each law's ``wall_s`` is its compiled loop on a core of its own, as through the API."""
    make_figures = figure_set(scenario.figures)
    if dynamics is None:
        dynamics = robot_models.derive(robot_models.load_robot(scenario.robot, **dict(scenario.robot_overrides)))
    if len(scenario.q0) != dynamics.n:
        raise ValueError(
            f"Scenario.q0 has {len(scenario.q0)} values, robot {dynamics.robot_name} has {dynamics.n} joints"
        )
    simulators = {}
    written: list[Path] = []
    with _side_by_side() as (pool, writer, cancel, cores):
        with cores.held():  # the laws run on the other cores while the next is built
            main = PendingScenario(scenario, None, progress, pool, cancel)
            for name in scenario.laws:
                simulators.update(build_simulators(scenario.only(name), dynamics))
                main.add(simulators[name])
            _import_figure_backend()  # while the last laws run
        run: ScenarioRun = main.result()  # the scenario's laws first, then the checks on the free cores
        half = convergence = None
        with cores.held():
            if halving:
                half = PendingScenario(scenario.refined(), simulators, progress, pool, cancel)
                law = next((name for name in scenario.laws if law_spec(name).exact_dId), scenario.laws[0])
                if scenario.scheme != Scheme.ADAPTIVE:  # the order study halves a fixed step
                    convergence = PendingConvergence(
                        scenario, dynamics, law=law, simulators=simulators, pool=pool, cancel=cancel
                    )
            metrics = scenario_metrics(run)
            saved = writer.submit(save_timeseries, run, out)  # compressing the logs releases the GIL
            written += make_figures(run, out)
            written += diagnostic_figures(run, out)
        try:
            series = saved.result()
            written += series
            halving_result = None
            if half is not None:
                halving_result = step_halving(metrics, scenario_metrics(half.result()), scenario.horizon)
                metrics["step_halving"] = halving_result
            if convergence is not None:
                metrics["convergence"] = convergence.result().as_dict()
        except ScenarioDiverged:
            for path in written:  # a diverged check writes what _write_diverged says, not a half result
                path.unlink(missing_ok=True)
            raise
    figures = [p for p in written if p not in series]
    wall = time.perf_counter() - start
    metrics["wall_s"] = wall
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2))
    report = write_report(out / "report.md", run, metrics, halving_result, figures, wall)
    return metrics, [*figures, *series, metrics_path, report], wall


def _import_figure_backend() -> None:
    import matplotlib.backends.backend_agg
    import matplotlib.figure  # noqa: F401 - imported for its side effect: loads the module ahead of the figures


class CoreSlots:
    """At most one CPU-bound thread per core: a thread :meth:`held` a slot while it computes, and a
    run submitted through :meth:`executor` waits for a free slot before its compiled loop starts.
    Slots go in the order they were asked for (a run that ends cannot take the next one ahead of
    a run that waits), so the scenario's laws run before the checks submitted after them.

    Two runs and a thread drawing figures on two cores would share them by time slices: each
    run's C calls would take half again as long as the same run alone (``benchmarks/
    reproduce_vs_api.py``). With the slots a run's ``wall_s`` is its own loop on its own core."""

    def __init__(self, cores: int) -> None:
        if cores < 1:
            raise ValueError(f"cores={cores!r} must be at least 1")
        self.cores = cores
        self._busy = 0
        self._queue: deque[object] = deque()
        self._changed = threading.Condition()

    @property
    def waiting(self) -> int:
        """How many threads wait for a slot now."""
        with self._changed:
            return len(self._queue)

    @contextmanager
    def held(self) -> Iterator[None]:
        """One slot for the calling thread's block (waits for its turn and a free slot)."""
        ticket = object()
        with self._changed:
            self._queue.append(ticket)
            try:
                while self._busy >= self.cores or self._queue[0] is not ticket:
                    self._changed.wait()
            except BaseException:  # Ctrl-C while waiting: give up the turn
                self._queue.remove(ticket)
                self._changed.notify_all()
                raise
            self._queue.popleft()
            self._busy += 1
            self._changed.notify_all()  # the next in line may take another free slot
        try:
            yield
        finally:
            with self._changed:
                self._busy -= 1
                self._changed.notify_all()

    def executor(self, pool: Executor) -> Executor:
        """``pool`` whose tasks each hold a slot while they run."""
        return _SlotExecutor(pool, self)


class _SlotExecutor(Executor):
    """An executor's ``submit``, with each task run inside :meth:`CoreSlots.held`."""

    def __init__(self, pool: Executor, slots: CoreSlots) -> None:
        self._pool, self._slots = pool, slots

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> Future[_T]:
        """``fn(*args, **kwargs)`` on the pool, once a slot is free."""
        return self._pool.submit(self._held, fn, *args, **kwargs)

    def _held(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> _T:
        with self._slots.held():
            return fn(*args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


@contextmanager
def _side_by_side() -> Iterator[tuple[Executor, Executor, threading.Event, CoreSlots]]:
    """A thread pool with one worker per core for the runs (the scenario's laws first, in order,
    then the checks), one worker for writing files, the :class:`CoreSlots` all of them and the
    calling thread share, and an event that stops the runs between chunks when the block is left
    early (an error, a divergence, Ctrl-C), so that leaving does not wait for them."""
    cancel = threading.Event()
    cores = max(1, min(SIDE_BY_SIDE, os.cpu_count() or 1))
    slots = CoreSlots(cores)
    pools = (
        ThreadPoolExecutor(max_workers=cores, thread_name_prefix="rled-run"),
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="rled-write"),
    )
    try:
        yield slots.executor(pools[0]), slots.executor(pools[1]), cancel, slots
    except BaseException:
        cancel.set()
        raise
    finally:
        for pool in pools:
            pool.shutdown(wait=True, cancel_futures=True)
