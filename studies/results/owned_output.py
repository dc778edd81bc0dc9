"""Output directories the toolkit owns: assembled aside, moved into place whole, with a manifest.

Every command that writes a directory goes through :func:`owned_output`::

    with owned_output(out, "rled reproduce", force=args.force) as staging:
        ...write files into staging...

* The files are written into a temporary sibling of the target and moved into place only when
  complete; an exception or Ctrl-C discards the sibling and leaves the previous result untouched.
* ``rled-manifest.json`` in the target lists the command, the toolkit's version and each file
  with its SHA-256 (:mod:`studies.manifest`: names confined to the target, the manifest's own
  digest). A target holding such a manifest is the toolkit's: a new run replaces the manifest's
  files that are still unchanged regular files inside the target (``force`` or not) and keeps
  every other file in place.
* A non-empty target without a manifest is refused (checked before any work starts), unless
  ``force``; even then only unchanged files listed in a manifest are ever deleted, and a name
  clash with a file the toolkit did not write (or one the user changed) is refused.
* ``--out`` that is a symlink to a directory is resolved once and the directory it names is the
  target (the link stays); ``.``, ``..``, ``''`` and the working directory itself are refused.
* Concurrent runs into one target serialise their final move on a lock of the parent directory:
  one complete result wins, none mixes.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ...codegen.leftovers import remove_dead_temporaries
from .manifest import (
    MANIFEST_NAME,
    OutputDirError,
    build_manifest,
    owned_files,
    read_manifest,
    remove_owned,
    write_manifest_file,
)

log = logging.getLogger(__name__)

__all__ = ["MANIFEST_NAME", "OutputDirError", "check_target", "owned_output", "read_manifest", "write_manifest"]

_STAGING_TAG = ".rled-tmp-"
_OLD_TAG = ".rled-old-"


def toolkit_version() -> str:
    """The installed version of the rled distribution."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rled")
    except PackageNotFoundError:
        return "unknown"


def check_target(target: str | Path, force: bool = False) -> Path:
    """Raise :class:`OutputDirError` unless ``target`` may receive a new result; return it.

    Called before any work so that a refusal costs nothing: the target must be absent, empty,
    or hold an rled manifest (or ``force``), and its parent must be a writable directory.
    """
    target = _resolved_target(target)
    if target.exists() and not target.is_dir():
        raise OutputDirError(f"output {target} exists and is not a directory; give a directory path")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise OutputDirError(f"cannot create {target}: its parent {parent} does not exist or is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputDirError(f"cannot write {target}: the directory {parent} is not writable")
    if target.is_dir():
        if read_manifest(target) is None and any(target.iterdir()) and not force:
            raise OutputDirError(
                f"output directory {target} is not empty and was not created by rled (no {MANIFEST_NAME}); "
                "choose another --out, empty it, or pass --force to write into it (files rled did not "
                "write are kept)"
            )
        if not os.access(target, os.W_OK | os.X_OK):
            raise OutputDirError(f"cannot write into {target}: the directory is not writable")
    return target


@contextlib.contextmanager
def owned_output(target: str | Path, command: str, force: bool = False) -> Iterator[Path]:
    """Yield a fresh staging directory; on success move its files into ``target`` with a manifest.

    ``command`` is recorded in the manifest (e.g. ``"rled codegen --all"``). On any exception
    (including KeyboardInterrupt) the staging directory is removed and ``target`` is unchanged.
    """
    target = check_target(target, force)
    parent = target.parent if str(target.parent) else Path(".")
    try:
        # Leftovers of runs into this target that died (SIGTERM, kill -9) go first; the pid in the name says whose.
        remove_dead_temporaries(parent, re.escape(f".{target.name}{_STAGING_TAG}") + r"(\d+)-\w+")
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGING_TAG}{os.getpid()}-", dir=parent))
    except OSError as exc:
        raise OutputDirError(f"cannot create a working directory beside {target}: {exc.strerror}") from exc
    umask = os.umask(0)
    os.umask(umask)
    staging.chmod(0o777 & ~umask)  # mkdtemp makes it private; the result gets the usual permissions
    try:
        yield staging
        write_manifest(staging, command)
        with _locked(parent):
            _commit(staging, target, force)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)


def write_manifest(directory: Path, command: str) -> Path:
    """Write ``rled-manifest.json`` listing every file under ``directory`` with its SHA-256."""
    return write_manifest_file(directory, build_manifest(directory, command, toolkit_version()))


def _resolved_target(target: str | Path) -> Path:
    """``target`` as the directory to write: a symlink resolved once to the directory it names;
    the current directory, its parents and an empty name refused (they cannot be moved aside)."""
    raw = str(target)
    path = Path(target)
    if not raw.strip() or path.name in ("", ".", ".."):
        raise OutputDirError(f"output directory {raw!r} is not a directory rled can own (the current directory, "
                             "a parent or the root); give a new subdirectory, e.g. --out rled-out")  # fmt: skip
    if path.is_symlink():
        resolved = Path(os.path.realpath(path))
        if not resolved.is_dir():
            raise OutputDirError(f"output {path} is a symlink to {resolved}, which is not an existing directory; "
                                 "create that directory or give another --out")  # fmt: skip
        log.info("output %s is a symlink: writing into the directory it names, %s", path, resolved)
        path = resolved
    real, cwd = os.path.realpath(path), os.path.realpath(os.getcwd())
    if os.path.commonpath([real, cwd]) == real:
        raise OutputDirError(f"output directory {raw} is the working directory or holds it; rled moves its output "
                             "directory aside when it replaces it: give a subdirectory, e.g. --out rled-out")  # fmt: skip
    return path


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``directory`` itself (no lock file is left behind)."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _commit(staging: Path, target: Path, force: bool) -> None:
    """Move the complete ``staging`` into place as ``target`` (under the parent's lock)."""
    if not target.exists():
        os.rename(staging, target)
        return
    if target.is_symlink() or not target.is_dir():
        raise OutputDirError(f"output {target} appeared as a file or symlink during the run; nothing was written")
    manifest = read_manifest(target)
    if manifest is None and not any(target.iterdir()):
        target.rmdir()
        os.rename(staging, target)
        return
    if manifest is None and not force:
        raise OutputDirError(
            f"output directory {target} was filled by something else during the run (no {MANIFEST_NAME}); "
            "nothing was written"
        )
    owned = owned_files(target, manifest)
    new_files = {p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file()}
    kept = _foreign_entries(target, set(owned))
    clashes = sorted(rel for rel in kept if rel in new_files or any(f.startswith(rel + "/") for f in new_files))
    if clashes:
        raise OutputDirError(
            f"output directory {target} holds {', '.join(clashes)}, which rled did not write (or which was "
            "changed since), where the new result writes: move them away; nothing was written"
        )
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}{_OLD_TAG}", dir=target.parent))
    old.rmdir()
    os.rename(target, old)
    try:
        for rel in kept:  # the user's files stay where they were
            destination = staging / rel
            destination.parent.mkdir(parents=True, exist_ok=True)
            os.rename(old / rel, destination)
        os.rename(staging, target)
    except BaseException:
        for rel in kept:
            with contextlib.suppress(OSError):
                (old / rel).parent.mkdir(parents=True, exist_ok=True)
                os.rename(staging / rel, old / rel)
        if not target.exists():
            os.rename(old, target)
        raise
    _remove_owned(old, owned)


def _foreign_entries(target: Path, owned: set[str]) -> list[str]:
    """Top-most entries of ``target`` (relative paths) that hold no owned file: the user's."""
    prefixes = {str(Path(rel).parent.as_posix()) for rel in owned}
    owned_dirs = {p for rel in prefixes for p in _ancestors(rel)}
    out: list[str] = []

    def walk(directory: Path, rel: str) -> None:
        for entry in sorted(directory.iterdir()):
            sub = f"{rel}/{entry.name}" if rel else entry.name
            if sub in owned:
                continue
            if entry.is_dir() and not entry.is_symlink() and sub in owned_dirs:
                walk(entry, sub)
            else:
                out.append(sub)

    walk(target, "")
    return out


def _ancestors(rel: str) -> list[str]:
    parts = [] if rel in ("", ".") else rel.split("/")
    return ["/".join(parts[: i + 1]) for i in range(len(parts))]


def _remove_owned(old: Path, owned: dict[str, str]) -> None:
    """Delete the previous result: only the owned files (checked again), then the directories they
    leave empty."""
    remove_owned(old, owned)
    for directory in sorted((p for p in old.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            directory.rmdir()
    try:
        old.rmdir()
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
        log.warning("kept %s: it holds files rled did not write", old)
