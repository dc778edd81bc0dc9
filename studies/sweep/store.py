"""A sweep's output directory: manifest, one parquet file per finished batch, a lock.

The directory is created by the sweep and holds ``sweep.json`` (the spec, its digest, the
batch ranges and the SHA-256 of every finished batch file). Each batch is written to
``batches/`` aside and renamed into place, so a file there is always complete; an interrupted
sweep loses only the batches in flight, and ``--resume`` evaluates the missing ones. A batch
file also records the spec digest, its batch index and its sample ids; ``--resume`` trusts a
file only when its SHA-256 is the recorded one and its contents say it is that batch of that
sweep (rows: exactly its samples, each law once), and refuses one that is not, naming it. A lock (``flock``, released when the process dies)
keeps two sweeps from writing one directory.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import pyarrow as pa
import pyarrow.parquet as pq

from ...codegen.compiler import write_atomic

log = logging.getLogger(__name__)

MANIFEST = "sweep.json"
TOOL = "rled sweep"


class StoredSpec(Protocol):
    """What a store records of its spec: a sweep's :class:`~.spec.SweepSpec` or a tuning's spec."""

    def digest(self) -> str:
        """The digest that identifies the spec in the store's manifest."""

    def as_dict(self) -> dict[str, object]:
        """The spec as recorded in the store's manifest."""


def table_schema(params: Sequence[str], columns: Sequence[str]) -> pa.Schema:
    """sample, law, every parameter, every metric, then the status columns."""
    return pa.schema(
        [("sample", pa.int64()), ("law", pa.string())]
        + [(p, pa.float64()) for p in params]
        + [(c, pa.float64()) for c in columns]
        + [("diverged", pa.bool_()), ("status", pa.string()), ("diverged_at_s", pa.float64()), ("reason", pa.string())]
    )


class SweepStore:
    """The output directory of one sweep (use as a context manager: holds the lock)."""

    def __init__(
        self, out: Path, manifest: dict, schema: pa.Schema, manifest_name: str = MANIFEST, rows_are_samples: bool = True
    ) -> None:
        self.out = out
        self.tool = str(manifest.get("tool", TOOL))
        self.manifest = manifest
        self.schema = schema
        self.manifest_name = manifest_name
        self.rows_are_samples = rows_are_samples
        self._lock_fd: int | None = None

    @classmethod
    def open(
        cls,
        out: str | Path,
        spec: StoredSpec,
        n_samples: int,
        ranges: list[tuple[int, int]],
        schema: pa.Schema,
        resume: bool,
        *,
        tool: str = TOOL,
        manifest_name: str = MANIFEST,
        extra: Mapping[str, object] | None = None,
        rows_are_samples: bool = True,
    ) -> SweepStore:
        """Create ``out`` (it must not exist), or reopen it with ``resume`` (same spec and plan).

        ``spec`` is anything with ``digest()`` and ``as_dict()`` (a sweep's or a tuning's spec);
        ``tool`` and ``manifest_name`` name the command that owns the directory (``rled tune``
        keeps its generations in a store of its own), ``extra`` adds entries to the manifest.
        ``rows_are_samples``: each batch ``(a, b)`` holds samples a..b-1 once per law (a sweep), which
        ``--resume`` checks; a store whose batches are other units (a tuning's generations) skips that."""
        out = Path(out)
        manifest_path = out / manifest_name
        if resume:
            if not manifest_path.is_file():
                raise FileNotFoundError(
                    f"--resume: {out} holds no {manifest_name}; it is not a {tool.split()[-1]} directory "
                    f"(drop --resume to start a new {tool.split()[-1]} there)"
                )
            try:
                manifest = json.loads(manifest_path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ValueError(f"--resume: {manifest_path} is damaged ({exc}); start a new sweep elsewhere") from exc
            if (
                not isinstance(manifest, dict)
                or manifest.get("tool") != tool
                or manifest.get("digest") != spec.digest()
                or manifest.get("samples") != n_samples
            ):
                raise ValueError(
                    f"--resume: {out} was started with another spec or sample count (digest "
                    f"{manifest.get('digest') if isinstance(manifest, dict) else None}, "
                    f"{manifest.get('samples') if isinstance(manifest, dict) else None} samples; now {spec.digest()}, "
                    f"{n_samples}); give the same spec and overrides, or a new --out"
                )
            if manifest.get("batches") != [list(r) for r in ranges] or not isinstance(
                manifest.get("batch_sha256", {}), dict
            ):
                raise ValueError(
                    f"--resume: {manifest_path} was edited (its batch plan is not the one this spec and "
                    "sample count give); start the sweep again in a new --out"
                )
            store = cls(out, manifest, schema, manifest_name, rows_are_samples)
            store._clear_leftovers()
            (out / "batches").mkdir(exist_ok=True)
        else:
            if out.exists():
                hint = "pass --resume to complete it" if manifest_path.is_file() else "choose a new directory"
                raise ValueError(
                    f"{out} already exists; {hint} (a {tool.split()[-1]} writes only into a directory it creates)"
                )
            out.mkdir(parents=True)
            (out / "batches").mkdir()
            manifest = {
                "tool": tool,
                "digest": spec.digest(),
                "samples": n_samples,
                "batches": [list(r) for r in ranges],
                "spec": spec.as_dict(),
                "batch_sha256": {},
                **dict(extra or {}),
            }
            store = cls(out, manifest, schema, manifest_name, rows_are_samples)
            write_atomic(manifest_path, json.dumps(manifest, indent=2))
        return store

    @property
    def ranges(self) -> list[tuple[int, int]]:
        """The [first, end) sample range of every batch."""
        return [tuple(r) for r in self.manifest["batches"]]

    def batch_path(self, batch: int) -> Path:
        """The Parquet file of batch ``batch``."""
        return self.out / "batches" / f"batch_{batch:05d}.parquet"

    def __enter__(self) -> SweepStore:
        self._lock_fd = os.open(self.out / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            os.close(self._lock_fd)
            self._lock_fd = None
            raise RuntimeError(f"another {self.tool} is writing {self.out}; wait for it or use another --out") from exc
        return self

    def __exit__(self, *exc: object) -> None:
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    def done(self) -> set[int]:
        """Batches whose file is the one this sweep wrote (recorded SHA-256) and holds that batch.

        A file that is not parquet at all (half written by hand, garbage) or that the sweep has no
        hash for but that says it is this batch (the process died between writing it and
        recording it) is evaluated again; a file whose hash or contents differ from what was recorded (copied,
        edited, damaged) is refused with its name: the sweep does not overwrite what it cannot
        tell is its own.
        """
        finished = set()
        recorded = self.manifest.setdefault("batch_sha256", {})
        for batch, (a, b) in enumerate(self.ranges):
            path = self.batch_path(batch)
            if not path.exists():
                continue
            digest = recorded.get(str(batch))
            try:
                meta = pq.read_metadata(path)
            except (OSError, pa.ArrowException) as exc:  # not even a parquet footer: half a file, garbage
                log.warning("batch file %s is unreadable (%s); evaluating it again", path, exc)
                continue
            problem = self._batch_problem(path, meta, batch, a, b, digest)
            if problem is None and digest is None:  # ours, but the process died before recording it
                log.info("batch file %s was not recorded as finished; evaluating it again", path)
                continue
            if problem is not None:
                raise ValueError(f"--resume: {path} {problem}; it is not the batch this sweep wrote: move it away "
                                 "(then --resume evaluates that batch again) or start a new --out")  # fmt: skip
            finished.add(batch)
        return finished

    def _batch_problem(self, path: Path, meta: pq.FileMetaData, batch: int, a: int, b: int,
                       digest: str | None) -> str | None:  # fmt: skip
        from ...codegen.compiler import file_sha256

        if digest is not None and file_sha256(path) != digest:
            return f"has SHA-256 {file_sha256(path)[:16]}..., not the recorded {digest[:16]}... (copied, edited or damaged)"
        own = meta.schema.to_arrow_schema().metadata or {}
        if not meta.schema.to_arrow_schema().remove_metadata().equals(self.schema):
            return "has another table schema"
        if (
            own.get(b"rled_spec_digest") != self.manifest["digest"].encode()
            or own.get(b"rled_batch") != str(batch).encode()
        ):
            return "was written by another sweep or for another batch"
        try:
            table = pq.read_table(path)  # every page read: a damaged one is found here, not later
        except (OSError, pa.ArrowException) as exc:
            return f"is damaged ({exc})"
        if not self.rows_are_samples:
            return None
        samples = table.column("sample").to_pylist()
        n_laws = len(self.manifest["spec"].get("laws", ())) or 1
        if sorted(samples) != sorted(i for i in range(a, b) for _ in range(n_laws)):
            return f"holds samples {sorted(set(samples))}, not {list(range(a, b))} once per law"
        return None

    def write_batch(self, batch: int, rows: list[dict], wall_s: float) -> None:
        """Write batch ``batch``'s rows and wall time atomically and record its digest in the manifest."""
        a, b = self.ranges[batch]
        metadata = {"wall_s": repr(wall_s), "rled_spec_digest": self.manifest["digest"], "rled_batch": str(batch),
                    "rled_samples": json.dumps([a, b])}  # fmt: skip
        table = pa.Table.from_pylist(rows, schema=self.schema.with_metadata(metadata))
        path = self.batch_path(batch)
        write_atomic(path, lambda p: pq.write_table(table, p))
        from ...codegen.compiler import file_sha256

        self.manifest.setdefault("batch_sha256", {})[str(batch)] = file_sha256(path)
        write_atomic(self.out / self.manifest_name, lambda p: p.write_text(json.dumps(self.manifest, indent=2)))

    def _clear_leftovers(self) -> None:
        """Remove the temporary files of sweeps that died while writing here (by pid)."""
        from ...codegen.leftovers import remove_dead_temporaries

        remove_dead_temporaries(self.out / "batches", r"\.batch_\d+\.parquet\.tmp(\d+)")
        remove_dead_temporaries(self.out, r"\.sweep\.json\.tmp(\d+)")

    def batch_wall_s(self) -> list[float]:
        """The recorded wall time of every batch [s] (NaN where a file has none)."""
        walls = []
        for batch in range(len(self.ranges)):
            meta = pq.read_schema(self.batch_path(batch)).metadata or {}
            walls.append(float(meta.get(b"wall_s", b"nan")))
        return walls

    def results(self) -> pa.Table:
        """Every batch in one table, sorted by sample and law order."""
        tables = [pq.read_table(self.batch_path(b)).replace_schema_metadata(None) for b in range(len(self.ranges))]
        return pa.concat_tables(tables)
