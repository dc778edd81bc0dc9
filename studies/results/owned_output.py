"""Output directories the toolkit owns: assembled aside, moved into place whole, with a manifest.

Every command that writes a directory goes through :func:`owned_output`::

    with owned_output(out, "rled reproduce", force=args.force) as staging:
        ...write files into staging...

* The files are written into a temporary sibling of the target and moved into place only when
  complete; an exception or Ctrl-C discards the sibling and leaves the previous result untouched.
* ``rled-manifest.json`` in the target lists the command, the toolkit's version and each file
  with its SHA-256. A target holding such a manifest is the toolkit's: a new run replaces the
  manifest's files (unchanged ones only, unless ``force``) and keeps every other file in place.
* A non-empty target without a manifest is refused (checked before any work starts), unless
  ``force``; even then only files listed in a manifest are ever deleted, and a name clash with
  a file the toolkit did not write is refused.
* Concurrent runs into one target serialise their final move on a lock of the parent directory:
  one complete result wins, none mixes.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ...codegen.compiler import file_sha256

log = logging.getLogger(__name__)

MANIFEST_NAME = "rled-manifest.json"
_STAGING_TAG = ".rled-tmp-"
_OLD_TAG = ".rled-old-"


class OutputDirError(ValueError):
    """An output directory cannot be written without losing files the toolkit did not write."""


def toolkit_version() -> str:
    """The installed version of the rled distribution."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rled")
    except PackageNotFoundError:
        return "unknown"


def read_manifest(target: Path) -> dict | None:
    """The manifest of ``target``, or None when there is none (a directory rled did not create)."""
    path = Path(target) / MANIFEST_NAME
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise OutputDirError(
            f"{path} is unreadable ({exc}); move the directory {target} away or repair the manifest"
        ) from exc
    if not isinstance(data, dict) or not isinstance(data.get("files"), dict):
        raise OutputDirError(f"{path} is not an rled manifest (no 'files' object); move {target} away")
    return data


def check_target(target: str | Path, force: bool = False) -> Path:
    """Raise :class:`OutputDirError` unless ``target`` may receive a new result; return it.

    Called before any work so that a refusal costs nothing: the target must be absent, empty,
    or hold an rled manifest (or ``force``), and its parent must be a writable directory.
    """
    target = Path(target)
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
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGING_TAG}", dir=parent))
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
    files = {
        p.relative_to(directory).as_posix(): file_sha256(p)
        for p in sorted(directory.rglob("*"))
        if p.is_file() and p.name != MANIFEST_NAME
    }
    manifest = {"tool": "rled", "command": command, "version": toolkit_version(), "files": files}
    path = directory / MANIFEST_NAME
    path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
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
    if not target.is_dir():
        raise OutputDirError(f"output {target} appeared as a file during the run; nothing was written")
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
    owned = _owned_files(target, manifest, force)
    new_files = {p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file()}
    kept = _foreign_entries(target, owned)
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


def _owned_files(target: Path, manifest: dict | None, force: bool) -> set[str]:
    """Files of ``target`` that the manifest lists; unless ``force``, only those still unchanged."""
    owned = {MANIFEST_NAME} if manifest is not None else set()
    for rel, digest in (manifest or {}).get("files", {}).items():
        path = target / rel
        if not path.is_file() or path.is_symlink():
            continue
        if force or file_sha256(path) == digest:
            owned.add(rel)
        else:
            log.warning("%s was changed since rled wrote it; it is kept", path)
    return owned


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


def _remove_owned(old: Path, owned: set[str]) -> None:
    """Delete the previous result: only the owned files, then the directories they leave empty."""
    for rel in owned:
        with contextlib.suppress(FileNotFoundError):
            (old / rel).unlink()
    for directory in sorted((p for p in old.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            directory.rmdir()
    try:
        old.rmdir()
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
        log.warning("kept %s: it holds files rled did not write", old)
