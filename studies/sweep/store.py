"""A sweep's output directory: manifest, one parquet file per finished batch, a lock.

The directory is created by the sweep and holds ``sweep.json`` (the spec, its digest and the
batch ranges). Each batch is written to ``batches/`` aside and renamed into place, so a file
there is always complete; an interrupted sweep loses only the batches in flight, and
``--resume`` evaluates the missing ones. A lock (``flock``, released when the process dies)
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

    def digest(self) -> str: ...

    def as_dict(self) -> dict[str, object]: ...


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

    def __init__(self, out: Path, manifest: dict, schema: pa.Schema) -> None:
        self.out = out
        self.tool = str(manifest.get("tool", TOOL))
        self.manifest = manifest
        self.schema = schema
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
    ) -> SweepStore:
        """Create ``out`` (it must not exist), or reopen it with ``resume`` (same spec and plan).

        ``spec`` is anything with ``digest()`` and ``as_dict()`` (a sweep's or a tuning's spec);
        ``tool`` and ``manifest_name`` name the command that owns the directory (``rled tune``
        keeps its generations in a store of its own), ``extra`` adds entries to the manifest."""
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
                manifest.get("tool") != tool
                or manifest.get("digest") != spec.digest()
                or manifest.get("samples") != n_samples
            ):
                raise ValueError(
                    f"--resume: {out} was started with another spec or sample count (digest {manifest.get('digest')}, "
                    f"{manifest.get('samples')} samples; now {spec.digest()}, {n_samples}); give the same spec and "
                    "overrides, or a new --out"
                )
            store = cls(out, manifest, schema)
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
                **dict(extra or {}),
            }
            store = cls(out, manifest, schema)
            write_atomic(manifest_path, json.dumps(manifest, indent=2))
        return store

    @property
    def ranges(self) -> list[tuple[int, int]]:
        return [tuple(r) for r in self.manifest["batches"]]

    def batch_path(self, batch: int) -> Path:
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
        """Batches with a readable file of the right rows (a damaged file is evaluated again)."""
        finished = set()
        for batch, (_a, _b) in enumerate(self.ranges):
            path = self.batch_path(batch)
            if not path.exists():
                continue
            try:
                meta = pq.read_metadata(path)
                ok = meta.schema.to_arrow_schema().remove_metadata().equals(self.schema) and meta.num_rows > 0
            except (OSError, pa.ArrowException) as exc:
                log.warning("batch file %s is unreadable (%s); evaluating it again", path, exc)
                ok = False
            if ok:
                finished.add(batch)
        return finished

    def write_batch(self, batch: int, rows: list[dict], wall_s: float) -> None:
        table = pa.Table.from_pylist(rows, schema=self.schema.with_metadata({"wall_s": repr(wall_s)}))
        write_atomic(self.batch_path(batch), lambda p: pq.write_table(table, p))

    def batch_wall_s(self) -> list[float]:
        walls = []
        for batch in range(len(self.ranges)):
            meta = pq.read_schema(self.batch_path(batch)).metadata or {}
            walls.append(float(meta.get(b"wall_s", b"nan")))
        return walls

    def results(self) -> pa.Table:
        """Every batch in one table, sorted by sample and law order."""
        tables = [pq.read_table(self.batch_path(b)).replace_schema_metadata(None) for b in range(len(self.ranges))]
        return pa.concat_tables(tables)
