"""``rled-manifest.json``: the record of what a command wrote into a directory, read as data.

A manifest never grants authority over a path. Every name it lists must be a plain relative
path inside its directory (normalised, no ``..``, no absolute path, no empty or ``.`` part);
a manifest that lists anything else is refused as a whole. A listed file counts as the
toolkit's only while it is a regular file reached without any symlink, inside the directory,
whose current SHA-256 equals the recorded one, with or without ``--force``; only such a file is
ever removed. The manifest carries the SHA-256 of its own content (``manifest_sha256``), so an
edited or truncated manifest is detected and refused with a message that says what to do.

The digest detects edits and damage; it is not a signature (anyone who can write the directory
can recompute it). What keeps a hostile manifest harmless is the confinement and the per-file
hash check, which do not depend on it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import posixpath
import stat
from pathlib import Path

from ...codegen.compiler import file_sha256

log = logging.getLogger(__name__)

MANIFEST_NAME = "rled-manifest.json"
DIGEST_KEY = "manifest_sha256"


class OutputDirError(ValueError):
    """An output directory cannot be written without losing files the toolkit did not write."""


def manifest_digest(data: dict) -> str:
    """SHA-256 of a manifest's content without its own digest (canonical JSON)."""
    content = {k: v for k, v in data.items() if k != DIGEST_KEY}
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def confined_name(name: object) -> str | None:
    """``name`` when it is a normalised relative POSIX path of plain parts, else None."""
    if not isinstance(name, str) or not name or "\x00" in name or name.startswith("/"):
        return None
    if posixpath.normpath(name) != name:
        return None
    if any(part in ("", ".", "..") for part in name.split("/")):
        return None
    return name


def build_manifest(directory: Path, command: str, version: str) -> dict:
    """The manifest of every regular file under ``directory`` (itself excluded), with its digest."""
    files = {
        p.relative_to(directory).as_posix(): file_sha256(p)
        for p in sorted(directory.rglob("*"))
        if p.is_file() and not p.is_symlink() and p.name != MANIFEST_NAME
    }
    manifest = {"tool": "rled", "command": command, "version": version, "files": files}
    manifest[DIGEST_KEY] = manifest_digest(manifest)
    return manifest


def write_manifest_file(directory: Path, manifest: dict) -> Path:
    """Write ``manifest`` as ``directory``'s manifest file (sorted JSON); its path."""
    path = directory / MANIFEST_NAME
    path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def read_manifest(target: Path) -> dict | None:
    """The validated manifest of ``target``, or None when there is none.

    Raises :class:`OutputDirError` (naming the file and what to do) when the manifest is not a
    regular file, is not JSON, has no ``files`` object, was edited since rled wrote it, or lists
    a name that is not confined to ``target``.
    """
    path = Path(target) / MANIFEST_NAME
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputDirError(f"cannot read {path} ({exc.strerror}); move the directory {target} away") from exc
    if not stat.S_ISREG(st.st_mode):
        raise OutputDirError(f"{path} is not a regular file (a symlink or another kind of entry); rled does not "
                             f"follow it: move the directory {target} away or remove {path}")  # fmt: skip
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise OutputDirError(
            f"{path} is unreadable ({exc}); move the directory {target} away or repair the manifest"
        ) from exc
    if not isinstance(data, dict) or not isinstance(data.get("files"), dict):
        raise OutputDirError(f"{path} is not an rled manifest (no 'files' object); move {target} away")
    if data.get(DIGEST_KEY) != manifest_digest(data):
        raise OutputDirError(
            f"{path} was edited since rled wrote it (its {DIGEST_KEY} does not match its content), so rled "
            f"cannot tell which files of {target} are its own; move {target} away, or delete {path} and rerun "
            "with --force (files are then kept, never deleted)"
        )
    for name, digest in data["files"].items():
        if confined_name(name) is None:
            raise OutputDirError(
                f"{path} lists {name!r}, which is not a plain relative path inside {target}; rled never "
                f"touches files outside its output: move {target} away, or delete {path} and rerun with --force"
            )
        if not isinstance(digest, str):
            raise OutputDirError(f"{path} lists {name!r} with no SHA-256 ({digest!r}); move {target} away")
    return data


def regular_file_inside(root: Path, name: str) -> bool:
    """Whether ``root/name`` is a regular file reached through real directories only (no symlink in
    any part, ``root`` itself included) and resolves inside ``root``."""
    if confined_name(name) is None:
        return False
    try:
        if not stat.S_ISDIR(os.lstat(root).st_mode):
            return False
        current = Path(root)
        parts = name.split("/")
        for part in parts[:-1]:
            current = current / part
            if not stat.S_ISDIR(os.lstat(current).st_mode):
                return False
        if not stat.S_ISREG(os.lstat(current / parts[-1]).st_mode):
            return False
    except OSError:
        return False
    real_root = os.path.realpath(root)
    return os.path.commonpath([real_root, os.path.realpath(root / name)]) == real_root


def unchanged_file(root: Path, name: str, digest: str) -> bool:
    """A regular file confined to ``root`` whose current SHA-256 is ``digest``."""
    if not regular_file_inside(root, name):
        return False
    try:
        return file_sha256(root / name) == digest
    except OSError:
        return False


def owned_files(target: Path, manifest: dict | None) -> dict[str, str]:
    """The files of ``target`` that are still the toolkit's: name -> recorded SHA-256.

    A listed file that is missing, not a regular file, reached through a symlink, or changed
    since (``--force`` or not) is the user's now and is kept (a warning names a changed one).
    The manifest itself is owned (its digest was checked when it was read).
    """
    if manifest is None:
        return {}
    owned: dict[str, str] = {}
    for name, digest in manifest["files"].items():
        if unchanged_file(target, name, digest):
            owned[name] = digest
        elif regular_file_inside(target, name):
            log.warning("%s was changed since rled wrote it; it is kept", Path(target) / name)
    if regular_file_inside(target, MANIFEST_NAME):
        owned[MANIFEST_NAME] = file_sha256(Path(target) / MANIFEST_NAME)
    return owned


def remove_owned(root: Path, owned: dict[str, str]) -> list[str]:
    """Unlink each owned file of ``root`` after checking it once more (confined, regular, same
    SHA-256); return the names kept because the check failed."""
    kept = []
    for name, digest in owned.items():
        if unchanged_file(root, name, digest):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(root / name)
        elif os.path.lexists(root / name):
            kept.append(name)
    return kept
