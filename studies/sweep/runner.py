"""Run a sweep: plan, batch, evaluate on dask.distributed (or in-process), stream batches to disk."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from .evaluate import (
    BatchResult,
    BatchTask,
    LibraryBundle,
    evaluate_batch,
    has_boundary_layer,
    has_imperfections,
    load_libraries,
    prepare_libraries,
    scenario_of,
    spec_columns,
    sweep_variants,
)
from .plan import DEFAULT_MAX_SAMPLES, auto_batch_size, batches, check_plan_size, sample_plan
from .scheduler import DEFAULT_SCHEDULER_TIMEOUT, check_scheduler
from .spec import SpecError, SweepSpec, check_joints
from .store import SweepStore, table_schema

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did: where, how many batches it evaluated now, and its timings [s]."""

    out_dir: Path
    samples: int
    batches_total: int
    batches_run: int
    cluster_start_s: float
    evaluate_s: float
    files: tuple[Path, ...] = field(default=())
    libraries: int = 0
    libraries_compiled: int = 0
    prepare_s: float = 0.0
    worker_setup_s: float = 0.0


def default_workers() -> int:
    """One worker per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
    max_samples: int = DEFAULT_MAX_SAMPLES,
    scheduler_timeout: float = DEFAULT_SCHEDULER_TIMEOUT,
) -> SweepOutcome:
    """Evaluate every sample of ``spec`` into ``out`` and write the table, summary, figures and report.

    ``workers`` None starts a ``LocalCluster`` with one single-threaded worker process per core,
    ``workers=0`` runs serially in this process, ``scheduler`` (an address) uses an existing
    cluster. Finished batches are on disk as they arrive; ``resume`` evaluates the missing ones.
    Every compiled library the plan needs is built here first (``prepare_s``) and shipped with
    the tasks; the workers install and load them (``worker_setup_s``, timed apart from the
    evaluation, like the cluster's start-up) and compile nothing.
    """
    from .summary import write_outputs

    if workers is not None and (isinstance(workers, bool) or workers < 0):
        raise ValueError(f"--workers must be 0 (serial) or a positive count, got {workers!r}")
    if scheduler is not None and workers is not None:
        raise ValueError("--scheduler uses the cluster's workers; drop --workers")
    n, columns = spec_columns(spec)
    check_joints(spec, n, str(spec.base.get("robot", "two_link_benchmark")))  # before the plan is drawn
    check_plan_size(spec, max_samples)
    if scheduler is not None:
        check_scheduler(scheduler, scheduler_timeout)  # a peer that is no Dask scheduler: refused, not waited on
    plan = sample_plan(spec)
    check_base(spec)
    params = [d.name for d in spec.dimensions]
    n_workers = 1 if workers == 0 else (workers or default_workers())
    size = spec.batch_size or auto_batch_size(len(plan), n_workers)
    store = SweepStore.open(out, spec, len(plan), batches(len(plan), size), table_schema(params, columns), resume)
    with store:
        done = store.done()
        boundary_layer, imperfections = has_boundary_layer(spec.base, params), has_imperfections(spec.base, params)
        tasks = [
            BatchTask(
                base=dict(spec.base),
                laws=spec.laws,
                metrics=spec.metrics,
                columns=tuple(columns),
                samples=tuple((i, plan[i]) for i in range(a, b)),
                batch=k,
                boundary_layer=boundary_layer,
                imperfections=imperfections,
            )
            for k, (a, b) in enumerate(store.ranges)
            if k not in done
        ]
        log.info(
            "sweep %s: %d samples x %d laws in %d batches, %d to evaluate",
            spec.name,
            len(plan),
            len(spec.laws),
            len(store.ranges),
            len(tasks),
        )
        needed = [plan[i] for t in tasks for i, _ in t.samples]
        start = time.perf_counter()
        bundle, compiled = prepare_libraries(spec, needed) if tasks else (LibraryBundle(), 0)
        prepare_s = time.perf_counter() - start
        variants = sweep_variants(spec, needed)
        cluster_s, setup_s, evaluate_s = _evaluate(tasks, store, workers, scheduler, progress, bundle, variants)
        timing = {
            "cluster_start_s": cluster_s,
            "worker_setup_s": setup_s,
            "evaluate_s": evaluate_s,
            "prepare_libraries_s": prepare_s,
            "libraries": len(bundle.libraries),
            "libraries_compiled": compiled,
            "batches_run_now": len(tasks),
        }
        files = write_outputs(store, spec, n, columns, timing)
        _refuse_all_invalid(store)
    return SweepOutcome(
        out_dir=store.out,
        samples=len(plan),
        batches_total=len(store.ranges),
        batches_run=len(tasks),
        cluster_start_s=cluster_s,
        evaluate_s=evaluate_s,
        files=tuple(files),
        libraries=len(bundle.libraries),
        libraries_compiled=compiled,
        prepare_s=prepare_s,
        worker_setup_s=setup_s,
    )


def _refuse_all_invalid(store: SweepStore) -> None:
    """SpecError when no row is a result: every sample of every law was refused by its scenario
    (a base no sample can run, e.g. a horizon whose log does not fit in memory). The files are
    written, and say so; the exit code must too."""
    table = store.results()
    status = table.column("status").to_pylist()
    if status and all(s == "invalid" for s in status):
        reason = table.column("reason").to_pylist()[0]
        raise SpecError(
            f"every sample of every law is invalid, e.g. sample 0: {reason}; fix the spec's [base] or "
            f"dimensions (the table of reasons is in {store.out / 'results.parquet'})"
        )


def check_base(spec: SweepSpec) -> None:
    """Reject a base scenario no sample could run (else every row would be 'invalid')."""
    # One value of each robot-override dimension, so a robot that lacks the override is refused here.
    probe = {d.name: 1.0 for d in spec.dimensions if d.name == "load_mass"}
    if "delay" in [d.name for d in spec.dimensions]:
        probe["delay"] = 1.0  # a delay needs the sampled mode
    try:
        scenario_of(spec.base, spec.laws, probe)
    except ValueError as exc:
        raise SpecError(f"{spec.name}: [base] does not make a scenario: {exc}") from exc


def _evaluate(
    tasks: list[BatchTask],
    store: SweepStore,
    workers: int | None,
    scheduler: str | None,
    progress: bool | None,
    bundle: LibraryBundle,
    variants: list,
) -> tuple[float, float, float]:
    """Run ``tasks``, writing each batch as it finishes; returns the seconds of the cluster's
    start-up, of the workers' set-up (install and load the libraries) and of the evaluation."""
    total = sum(len(t.samples) for t in tasks)
    bar = tqdm(total=total, desc="sweep", unit="sample", disable=None if progress is None else not progress)
    with bar:
        if not tasks:
            return 0.0, 0.0, 0.0
        with batch_executor(workers, scheduler, bundle, variants) as executor:
            start = time.perf_counter()
            by_batch = {t.batch: t for t in tasks}
            for result in executor.map(tasks):
                store.write_batch(result.batch, result.rows, result.wall_s)
                bar.update(len(by_batch[result.batch].samples))
            return executor.cluster_start_s, executor.setup_s, time.perf_counter() - start


class BatchExecutor:
    """Evaluates batch tasks in this process (``client`` None) or on a Dask cluster whose workers
    hold the shipped libraries; :meth:`map` yields the results as they finish."""

    def __init__(self, client: object | None = None, shipped: object | None = None) -> None:
        self.client = client
        self.shipped = shipped
        self.cluster_start_s = 0.0
        self.setup_s = 0.0

    def map(self, tasks: Sequence[BatchTask]) -> Iterator[BatchResult]:
        """Every task's result, in the order they finish (serially: in task order)."""
        if self.client is None:  # the libraries were built in this process
            for task in tasks:
                yield evaluate_batch(task)
            return
        from dask.distributed import as_completed

        client = self.client
        futures = client.map(evaluate_batch, list(tasks), libraries=self.shipped, pure=False)  # type: ignore[attr-defined]
        pending = set(futures)
        try:
            for future in as_completed(futures):
                pending.discard(future)
                result = future.result()
                future.release()
                yield result
        finally:  # an interrupted caller leaves no task of its own running on the cluster
            if pending:
                client.cancel(list(pending))  # type: ignore[attr-defined]


@contextlib.contextmanager
def batch_executor(
    workers: int | None, scheduler: str | None, bundle: LibraryBundle, variants: Sequence
) -> Iterator[BatchExecutor]:
    """Where batch tasks run: serially in this process (``workers`` 0), on a ``LocalCluster`` of
    single-threaded worker processes (``workers`` None: one per core) or on the cluster at
    ``scheduler``. The bundle is sent once to every worker present, which installs it and builds
    every variant's simulator before the first task (a worker that joins later gets it with its
    first task); the cluster is closed on exit. ``cluster_start_s`` and ``setup_s`` time the two."""
    if workers == 0:
        yield BatchExecutor()
        return
    from dask.distributed import Client, LocalCluster

    if not log.isEnabledFor(logging.INFO):  # distributed logs every nanny and comm at INFO
        logging.getLogger("distributed").setLevel(logging.WARNING)
    _drop_interrupted_sync_race()
    start = time.perf_counter()
    cluster = None
    if scheduler is None:
        with _quiet_worker_processes():
            cluster = LocalCluster(
                n_workers=workers or default_workers(),
                threads_per_worker=1,
                processes=True,
                dashboard_address="127.0.0.1:0",  # no fixed HTTP port to clash on
                scheduler_port=0,
            )
    try:
        with Client(scheduler if scheduler is not None else cluster, timeout="30s") as client:
            cluster_s = time.perf_counter() - start
            start = time.perf_counter()
            [shipped] = client.scatter([bundle], broadcast=True, hash=False)
            client.run(load_libraries, bundle, list(variants))
            executor = BatchExecutor(client, shipped)
            executor.cluster_start_s, executor.setup_s = cluster_s, time.perf_counter() - start
            yield executor
    except KeyboardInterrupt:
        if not log.isEnabledFor(logging.INFO):  # the cluster's shutdown warnings are not the user's news
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
        raise
    finally:
        if cluster is not None:
            cluster.close()


class _InterruptedSyncRace(logging.Filter):
    """Drops the one record distributed's ``sync`` leaves when Ctrl-C lands inside a blocking
    client call: its cancel callback then reads ``future`` before assignment and tornado logs the
    NameError (a race inside the library, after the user's interrupt; nothing the user can act on)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not (isinstance(exc, NameError) and "'future'" in str(exc))


def _drop_interrupted_sync_race() -> None:
    """Install :class:`_InterruptedSyncRace` on tornado's application logger (once)."""
    logger = logging.getLogger("tornado.application")
    if not any(isinstance(f, _InterruptedSyncRace) for f in logger.filters):
        logger.addFilter(_InterruptedSyncRace())


@contextlib.contextmanager
def _quiet_worker_processes() -> Iterator[None]:
    """Start a LocalCluster's worker processes with Ctrl-C ignored (the terminal sends SIGINT to
    the whole process group: each worker printed a KeyboardInterrupt traceback while this process
    was already stopping the cluster) and, unless -v, with distributed's logging at ERROR."""
    env = os.environ.get(_DASK_LOG_ENV)
    previous = signal.getsignal(signal.SIGINT) if threading.current_thread() is threading.main_thread() else None
    if previous is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited by the spawned workers; Python keeps it
    if env is None and not log.isEnabledFor(logging.INFO):
        os.environ[_DASK_LOG_ENV] = "error"
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        if env is None:
            os.environ.pop(_DASK_LOG_ENV, None)


_DASK_LOG_ENV = "DASK_LOGGING__DISTRIBUTED"
