"""Run a tuning: CMA-ES per law on the sweep's samples and cluster, then the held-out comparison.

The work is the sweep's: every candidate is a :class:`~rled.studies.sweep.evaluate.BatchTask`
(one law, its gains added to each uncertainty sample of the sweep's plan), evaluated by
``evaluate_batch`` in this process or on the Dask cluster of ``rled sweep``
(:func:`~rled.studies.sweep.runner.batch_executor`), on one parametric library per law built
before the first candidate and shipped once to every worker. The laws are tuned side by side:
generation ``g`` of every law is one round of tasks, scored here (:mod:`.objective`), told to
each law's CMA-ES (:mod:`.optimiser`) and written as ``state/batches/batch_<g>.parquet`` before
the next is asked for. ``--resume`` replays the stored generations (no simulation) and goes on.

Then every law's best feasible candidate, and the law's default (the paper's) gains as a
reference row, run on a fresh plan of the same uncertainty (``holdout_seed``): the comparison,
stored the same way in ``state/holdout/``. The results are written by :mod:`.outputs`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from ..results.owned_output import MANIFEST_NAME, owned_output
from ..sweep.evaluate import (
    BatchTask,
    LibraryBundle,
    Variant,
    build_libraries,
    has_imperfections,
    spec_columns,
    variant_of,
)
from ..sweep.plan import BATCHES_PER_WORKER, batches, sample_plan
from ..sweep.runner import BatchExecutor, batch_executor, check_base, default_workers
from ..sweep.store import SweepStore, table_schema
from .gain_sets import reference_gains, start_gains
from .objective import Outcome, score
from .optimiser import GainSearch, default_popsize
from .tuning_spec import TuneSpec

log = logging.getLogger(__name__)

TOOL = "rled tune"
STATE = "state"
STATE_MANIFEST = "tune.json"
HOLDOUT = "holdout"
HOLDOUT_INDEX0 = 1_000_000
"""Held-out sample k runs as sample index HOLDOUT_INDEX0 + k: its sensor-noise seed (``[base]
noise_seed`` + index) differs from every tuning sample's."""

GainCheck = Callable[[str, Mapping[str, float]], Mapping[str, Any]]
"""A check of a tuned gain set (law, tuned values) for the report, e.g. ``rled verify``'s conditions."""


@dataclass(frozen=True)
class TuneOutcome:
    """What a tuning did: where, the generations and candidates evaluated now, timings [s], files."""

    out_dir: Path
    generations_total: int
    generations_run: int
    candidates_run: int
    best: Mapping[str, Mapping[str, Any] | None]
    cluster_start_s: float = 0.0
    worker_setup_s: float = 0.0
    tune_s: float = 0.0
    holdout_s: float = 0.0
    prepare_s: float = 0.0
    libraries: int = 0
    libraries_compiled: int = 0
    files: tuple[Path, ...] = field(default=())


def boundary_layer(spec: TuneSpec, law: str) -> bool:
    """The law runs on a boundary-layer library when ``[base]`` sets epsilon or the law tunes it."""
    return "epsilon" in spec.sweep.base or any(g.name == "epsilon" for g in spec.gains[law])


def imperfect(spec: TuneSpec) -> bool:
    """Whether the tuning's sweep has drive or sensor imperfections (then its loops compile them in)."""
    return has_imperfections(spec.sweep.base, [d.name for d in spec.sweep.dimensions])


def history_schema(spec: TuneSpec) -> pa.Schema:
    """law, generation, candidate, one column per tuned gain, objective, one per constraint, status."""
    return pa.schema(
        [("law", pa.string()), ("generation", pa.int64()), ("candidate", pa.int64())]
        + [(g, pa.float64()) for g in spec.tuned_gains()]
        + [("objective", pa.float64())]
        + [(c.metric, pa.float64()) for c in spec.constraints]
        + [("feasible", pa.bool_()), ("failed_samples", pa.int64()), ("fitness", pa.float64())]
    )


def comparison_schema(spec: TuneSpec, columns: Sequence[str]) -> pa.Schema:
    """gain_set ("tuned" or "paper") first, then a sweep table's columns (the tuned gains as parameters)."""
    params = [d.name for d in spec.sweep.dimensions] + spec.tuned_gains()
    base = table_schema(params, columns)
    return pa.schema([base.field("sample"), base.field("law"), ("gain_set", pa.string()), *list(base)[2:]])


def _generations(spec: TuneSpec) -> dict[str, int]:
    """Generations per law: the budget in generations of the law's population (the last one partial)."""
    return {law: -(-spec.budget // popsize(spec, law)) for law in spec.laws}


def popsize(spec: TuneSpec, law: str) -> int:
    """The CMA-ES population of ``law``: the spec's ``popsize``, or the default for its number of gains."""
    return spec.popsize or default_popsize(len(spec.gains[law]))


SEARCH_STREAM = 7
"""The CMA-ES random stream of every law is ``(spec.seed, SEARCH_STREAM)``: the same for every law."""


def _searches(spec: TuneSpec) -> dict[str, GainSearch]:
    """One CMA-ES per law, every one on the same random stream (common random numbers): laws with
    the same landscape get the same search, so a gap between tuned laws is the laws', not the
    seeds' (full and simplified, within 1e-6 deg of each other at equal gains, ended 1.8x apart
    held out when each law had a stream of its own)."""
    start = start_gains(spec)
    return {
        law: GainSearch(
            spec.gains[law], start, sigma0=spec.sigma0, popsize=popsize(spec, law), seed=(spec.seed, SEARCH_STREAM)
        )
        for law in spec.laws
    }


def _variants(spec: TuneSpec, plans: Sequence[Sequence[Mapping[str, float]]]) -> list[tuple[Variant, float | None]]:
    """Every library the candidates need: per law and reference variant of the plans' samples."""
    seen: dict[Variant, float | None] = {}
    base, imperfections = spec.sweep.base, imperfect(spec)
    eps = start_gains(spec)["epsilon"]
    for law in spec.laws:
        for plan in plans:
            for params in plan:
                seen.setdefault(variant_of(base, law, params, boundary_layer(spec, law), imperfections), eps)
    return list(seen.items())


def _task(
    spec: TuneSpec, law: str, gains: Mapping[str, float], samples: Sequence[tuple[int, Mapping[str, float]]], batch: int
) -> BatchTask:
    """One candidate (or a chunk of a held-out row): the law's gains on each sample."""
    _, columns = spec_columns(spec.sweep)
    return BatchTask(
        base=dict(spec.sweep.base),
        laws=(law,),
        metrics=spec.sweep.metrics,
        columns=tuple(columns),
        samples=tuple((i, {**params, **gains}) for i, params in samples),
        batch=batch,
        boundary_layer=boundary_layer(spec, law),
        imperfections=imperfect(spec),
    )


def history_row(
    spec: TuneSpec, law: str, generation: int, candidate: int, gains: Mapping[str, float], o: Outcome
) -> dict:
    """One row of history.parquet."""
    return {
        "law": law,
        "generation": generation,
        "candidate": candidate,
        **{g: float(gains.get(g, math.nan)) for g in spec.tuned_gains()},
        "objective": o.objective,
        **{c.metric: float(o.constraints[c.metric]) for c in spec.constraints},
        "feasible": o.feasible,
        "failed_samples": o.failed_samples,
        "fitness": o.fitness,
    }


Evaluator = Callable[[list[tuple[str, dict[str, float]]]], list[Outcome]]
"""Scores a generation: (law, gains) candidates in, their outcomes in the same order."""


def tune_loop(
    spec: TuneSpec,
    store: SweepStore,
    evaluate: Evaluator,
    progress: bool | None = None,
) -> tuple[int, int]:
    """Replay the generations ``store`` holds, then ask, ``evaluate``, write and tell the rest, every
    law side by side; returns (generations, candidates) evaluated now. ``evaluate`` is the only
    physics: the simulation on the cluster, or a synthetic objective (the wiring's tests)."""
    searches = _searches(spec)
    per_law = _generations(spec)
    total = max(per_law.values())
    done = store.done()
    replayed = 0
    while replayed in done:
        table = pq.read_table(store.batch_path(replayed)).to_pylist()
        for law in spec.laws:
            if replayed >= per_law[law]:
                continue
            rows = sorted((r for r in table if r["law"] == law), key=lambda r: r["candidate"])
            searches[law].replay([{g: r[g] for g in searches[law].names} for r in rows], [r["fitness"] for r in rows])
        replayed += 1
    if replayed < total and any(g >= replayed for g in done):
        log.warning("tune: generations after %d are stored without their predecessors; evaluating them again", replayed)
    remaining = sum(max(0, spec.budget - replayed * popsize(spec, law)) for law in spec.laws)
    bar = tqdm(total=remaining, desc="tune", unit="candidate", disable=None if progress is None else not progress)
    run, candidates = 0, 0
    with bar:
        for generation in range(replayed, total):
            start = time.perf_counter()
            asked: list[tuple[str, int, dict[str, float]]] = []
            for law in spec.laws:
                if generation >= per_law[law]:
                    continue
                first = generation * popsize(spec, law)
                for j, gains in enumerate(searches[law].ask()[: spec.budget - first]):
                    asked.append((law, first + j, gains))
            outcomes = evaluate([(law, gains) for law, _, gains in asked])
            rows = [
                history_row(spec, law, generation, index, gains, o)
                for (law, index, gains), o in zip(asked, outcomes, strict=True)
            ]
            store.write_batch(generation, rows, time.perf_counter() - start)
            for law in spec.laws:
                if generation >= per_law[law]:
                    continue
                fitness = [o.fitness for (name, _, _), o in zip(asked, outcomes, strict=True) if name == law]
                if len(fitness) == searches[law].popsize:
                    searches[law].tell(fitness)
            run += 1
            candidates += len(asked)
            bar.update(len(asked))
    return run, candidates


def best_candidates(history: pa.Table, spec: TuneSpec) -> dict[str, dict[str, Any] | None]:
    """Per law, the feasible candidate of least fitness (the earliest of equals), or None."""
    rows = history.to_pylist()
    out: dict[str, dict[str, Any] | None] = {}
    for law in spec.laws:
        feasible = [r for r in rows if r["law"] == law and r["feasible"]]
        out[law] = min(feasible, key=lambda r: (r["fitness"], r["candidate"])) if feasible else None
    return out


def open_state(spec: TuneSpec, out: Path, generations: int, resume: bool, command: str) -> SweepStore:
    """The tuning's directory: created through the owned-output mechanism (a manifest, nothing else)
    with the generations' store in ``state/``; with ``resume`` reopened (the same spec)."""
    state = out / STATE
    if not resume:
        if out.exists():
            hint = "pass --resume to complete it" if (state / STATE_MANIFEST).is_file() else "choose a new directory"
            raise ValueError(f"{out} already exists; {hint} (a tuning writes only into a directory it creates)")
        with owned_output(out, command):
            pass  # the directory, with rled's manifest: the results are committed into it at the end
    elif not (out / MANIFEST_NAME).is_file() or not (state / STATE_MANIFEST).is_file():
        raise FileNotFoundError(
            f"--resume: {out} holds no {STATE}/{STATE_MANIFEST}; it is not a directory of {TOOL} "
            "(drop --resume to start a new tuning there)"
        )
    ranges = [(g, g + 1) for g in range(generations)]
    import cma

    return SweepStore.open(
        state,
        spec,
        spec.samples,
        ranges,
        history_schema(spec),
        resume,
        tool=TOOL,
        manifest_name=STATE_MANIFEST,
        extra={"cma": cma.__version__},
        rows_are_samples=False,  # a batch is a generation of candidates
    )


def run_tune(
    spec: TuneSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
    check: GainCheck | None = None,
    command: str = TOOL,
) -> TuneOutcome:
    """Tune every law of ``spec`` into ``out``, compare the tuned laws on held-out samples and write
    the results (:mod:`.outputs`).

    ``workers`` None starts a ``LocalCluster`` with one single-threaded worker per core, 0 runs
    serially in this process, ``scheduler`` (an address) uses an existing cluster, as
    ``rled sweep``. Finished generations are on disk as they arrive; ``resume`` replays them and
    evaluates the rest, then the missing held-out batches. ``check`` (law, tuned gains) -> facts
    adds a check of every tuned gain set to the report (the CLI passes ``rled verify``'s)."""
    from .outputs import write_outputs

    if workers is not None and (isinstance(workers, bool) or workers < 0):
        raise ValueError(f"--workers must be 0 (serial) or a positive count, got {workers!r}")
    if scheduler is not None and workers is not None:
        raise ValueError("--scheduler uses the cluster's workers; drop --workers")
    out = Path(out)
    plan = sample_plan(spec.sweep)
    holdout_plan = sample_plan(spec.held_out())
    n, columns = spec_columns(spec.sweep)
    check_base(spec.sweep)
    total = max(_generations(spec).values())
    store = open_state(spec, out, total, resume, command)
    with store:
        start = time.perf_counter()
        bundle, compiled = build_libraries(_variants(spec, [plan, holdout_plan]))
        prepare_s = time.perf_counter() - start
        log.info("tune %s: %d libraries ready (%d compiled now)", spec.name, len(bundle.libraries), compiled)
        variants = _variants(spec, [plan, holdout_plan])
        needs_cluster = len(store.done()) < total or not _holdout_complete(out)
        executor_workers = 0 if not needs_cluster else workers
        if not needs_cluster:
            bundle = LibraryBundle()
        with batch_executor(executor_workers, scheduler if needs_cluster else None, bundle, variants) as executor:

            def evaluate(candidates: list[tuple[str, dict[str, float]]]) -> list[Outcome]:
                samples = list(enumerate(plan))
                tasks = [_task(spec, law, gains, samples, k) for k, (law, gains) in enumerate(candidates)]
                results = {r.batch: r.rows for r in executor.map(tasks)}
                return [score(results[k], spec, n) for k in range(len(candidates))]

            start = time.perf_counter()
            generations_run, candidates_run = tune_loop(spec, store, evaluate, progress)
            tune_s = time.perf_counter() - start
            history = store.results()
            best = best_candidates(history, spec)
            start = time.perf_counter()
            comparison = _held_out(spec, out, holdout_plan, columns, best, executor, workers)
            holdout_s = time.perf_counter() - start
        checks = {}
        if check is not None:
            for law, row in best.items():
                if row is not None:
                    checks[law] = dict(check(law, {g.name: float(row[g.name]) for g in spec.gains[law]}))
        timing = {
            "cluster_start_s": executor.cluster_start_s,
            "worker_setup_s": executor.setup_s,
            "tune_s": tune_s,
            "holdout_s": holdout_s,
            "prepare_libraries_s": prepare_s,
            "libraries": len(variants),
            "libraries_compiled": compiled,
            "generations_run_now": generations_run,
            "candidates_run_now": candidates_run,
            "workers": 0 if workers == 0 else (workers or (None if scheduler else default_workers())),
        }
        files = write_outputs(out, spec, n, history, comparison, best, checks, timing, command)
    return TuneOutcome(
        out_dir=out,
        generations_total=total,
        generations_run=generations_run,
        candidates_run=candidates_run,
        best=best,
        cluster_start_s=executor.cluster_start_s,
        worker_setup_s=executor.setup_s,
        tune_s=tune_s,
        holdout_s=holdout_s,
        prepare_s=prepare_s,
        libraries=len(variants),
        libraries_compiled=compiled,
        files=tuple(files),
    )


def _holdout_complete(out: Path) -> bool:
    """Whether a held-out store with every batch exists (then a resumed run needs no cluster)."""
    path = out / STATE / HOLDOUT / STATE_MANIFEST
    if not path.is_file():
        return False
    import json

    ranges = json.loads(path.read_text()).get("batches", [])
    return all((out / STATE / HOLDOUT / "batches" / f"batch_{k:05d}.parquet").is_file() for k in range(len(ranges)))


def holdout_rows(
    spec: TuneSpec, best: Mapping[str, Mapping[str, Any] | None]
) -> list[tuple[str, str, dict[str, float]]]:
    """The comparison's rows: per law, its tuned gains (when a feasible candidate exists), then the paper's."""
    rows = []
    for law in spec.laws:
        row = best[law]
        if row is not None:
            rows.append((law, "tuned", {g.name: float(row[g.name]) for g in spec.gains[law]}))
        rows.append((law, "paper", reference_gains(spec, law)))
    return rows


def _held_out(
    spec: TuneSpec,
    out: Path,
    plan: Sequence[Mapping[str, float]],
    columns: Sequence[str],
    best: Mapping[str, Mapping[str, Any] | None],
    executor: BatchExecutor,
    workers: int | None,
) -> pa.Table:
    """Run every comparison row on the held-out plan (stored in ``state/holdout``, resumable)."""
    rows = holdout_rows(spec, best)
    # about BATCHES_PER_WORKER tasks per worker over all the rows (chunks of one row's samples)
    size = max(1, -(-len(plan) * len(rows) // (BATCHES_PER_WORKER * max(1, workers or default_workers()))))
    chunks = batches(len(plan), size)
    units = [(r, c) for r in range(len(rows)) for c in range(len(chunks))]
    path = out / STATE / HOLDOUT
    store = SweepStore.open(
        path,
        spec,
        len(plan),
        list(units),
        comparison_schema(spec, columns),
        (path / STATE_MANIFEST).is_file(),
        tool=f"{TOOL} (held-out comparison)",
        manifest_name=STATE_MANIFEST,
        extra={"rows": [[law, gain_set, gains] for law, gain_set, gains in rows]},
        rows_are_samples=False,  # a batch is one comparison row's chunk of held-out samples
    )
    with store:
        if store.manifest.get("rows") != [[law, gain_set, gains] for law, gain_set, gains in rows]:
            raise ValueError(
                f"--resume: {path} holds a comparison of other gains than the tuning's best; "
                "start a new tuning in another --out"
            )
        done = store.done()
        tasks = []
        for k, (r, c) in enumerate(units):
            if k in done:
                continue
            law, _, gains = rows[r]
            a, b = chunks[c]
            tasks.append(_task(spec, law, gains, [(HOLDOUT_INDEX0 + i, plan[i]) for i in range(a, b)], k))
        for result in executor.map(tasks):
            law, gain_set, _ = rows[units[result.batch][0]]
            table: list[dict[str, Any]] = [{**row, "gain_set": gain_set} for row in result.rows]
            for row in table:
                row["sample"] -= HOLDOUT_INDEX0
            store.write_batch(result.batch, table, result.wall_s)
        return store.results()
