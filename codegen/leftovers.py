"""Temporary files of processes that died: recognised by the pid in their name, removed by the
next run into the same place (issue 23, defect 11).

Every temporary name the toolkit creates beside a result carries its creator's pid
(``.out.rled-tmp-<pid>-…``, ``.batch_00003.parquet.tmp<pid>``, ``.<lib>-objects-<pid>-…``,
``.lib<name>.<pid>.so``). A leftover is removed when no process has that pid, or when it is older
than :data:`MAX_AGE_S` (a pid reused by an unrelated process, another host on a shared disk).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
import time
from pathlib import Path

log = logging.getLogger(__name__)

MAX_AGE_S = 7 * 24 * 3600.0


def pid_alive(pid: int) -> bool:
    """Whether a process with ``pid`` exists (on this host)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_dead_temporaries(directory: Path, pattern: str) -> list[Path]:
    """Remove the entries of ``directory`` whose whole name matches ``pattern`` (its first group:
    the creator's pid) and whose creator is gone or that are older than :data:`MAX_AGE_S`."""
    removed: list[Path] = []
    try:
        entries = list(Path(directory).iterdir())
    except OSError:
        return removed
    regex = re.compile(pattern)
    now = time.time()
    for entry in entries:
        match = regex.fullmatch(entry.name)
        if match is None:
            continue
        pid = int(match.group(1))
        try:
            age = now - entry.lstat().st_mtime
        except OSError:
            continue
        if pid == os.getpid() or (pid_alive(pid) and age < MAX_AGE_S):
            continue
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
            log.info("removed %s, left by process %d, which is gone", entry, pid)
    return removed
