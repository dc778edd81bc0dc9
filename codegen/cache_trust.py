"""What makes a cached library trusted, checked before it is ever opened.

* **The source inside the file.** Every library is linked with one more translation unit that
  holds the string ``RLED-SOURCE-SHA256:<hex>``, the hash of the sources, flags and compiler it
  was built from (the cache key's full hash). :func:`embedded_source_hash` finds it by scanning
  the file's bytes, so a cache hit is accepted only when the library itself says it was built
  from the problem asked for, without loading it (no constructor runs before the checks).
* **Records signed with this user's key.** Each ``rled-build.json`` carries an HMAC-SHA256 of
  its content under a per-user key kept outside the cache directory
  (``$RLED_CACHE_KEY_FILE``, default ``$XDG_CONFIG_HOME/rled/cache-key``, i.e.
  ``~/.config/rled/cache-key``, created with mode 0600 on first use). A record edited or written
  by someone without the key (another user of a shared cache, a copied cache) fails the check
  and the entry is rebuilt.

What this protects against: accidents (damage, truncation, a library of another problem or
variant placed under a key, a record edited to match it) and anyone who can write the cache but
not the key file. What it does not: someone who can read the key file or write the user's
files can forge entries; such a user can run code as that user anyway.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import os
import re
import stat
from pathlib import Path

log = logging.getLogger(__name__)

KEY_ENV = "RLED_CACHE_KEY_FILE"
MARKER = b"RLED-SOURCE-SHA256:"
MARKER_SOURCE = "rled_source_marker.c"
"""The translation unit added to every cached build (written into the cache entry)."""
_HEX64 = re.compile(rb"[0-9a-f]{64}")

_keys: dict[str, bytes] = {}


def key_path() -> Path:
    """Where this user's cache key lives: ``$RLED_CACHE_KEY_FILE`` or ``~/.config/rled/cache-key``."""
    explicit = os.environ.get(KEY_ENV)
    if explicit:
        return Path(explicit)
    config = os.environ.get("XDG_CONFIG_HOME") or os.path.expanduser("~/.config")
    return Path(config) / "rled" / "cache-key"


def cache_key(cache_root: Path | None = None) -> bytes:
    """This user's key (created on first use). A key file that cannot be used (inside the cache,
    readable by others, not the user's, unwritable home) is reported once and replaced by a key
    for this process only: entries of earlier runs are then rebuilt, never trusted."""
    path = key_path()
    ident = str(path)
    if ident in _keys:
        return _keys[ident]
    try:
        key = _read_or_create(path, cache_root)
    except (OSError, ValueError) as exc:
        log.warning("the cache key %s is unusable (%s); set %s to a private file outside the cache. Cached "
                    "builds of earlier runs are rebuilt, not trusted.", path, exc, KEY_ENV)  # fmt: skip
        key = os.urandom(32)
    _keys[ident] = key
    return key


def _read_or_create(path: Path, cache_root: Path | None) -> bytes:
    if cache_root is not None:
        root = os.path.realpath(cache_root)
        if os.path.commonpath([root, os.path.realpath(path)]) == root:
            raise ValueError(f"it lies inside the cache directory {cache_root}, which it is meant to protect")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except FileNotFoundError:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
        except FileExistsError:  # created by a concurrent process: read that one
            return _read_or_create(path, cache_root)
        with os.fdopen(fd, "w") as handle:
            handle.write(os.urandom(32).hex() + "\n")
        log.info("created the cache key %s", path)
        return _read_or_create(path, cache_root)
    with os.fdopen(fd, "rb") as handle:
        st = os.fstat(handle.fileno())
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
            raise ValueError("it must be a regular file of this user with mode 0600")
        text = handle.read(200).strip()
    if not re.fullmatch(rb"[0-9a-f]{64}", text):
        raise ValueError("it does not hold a 64-digit hex key")
    return bytes.fromhex(text.decode())


def _canonical(record: dict) -> bytes:
    return json.dumps({k: v for k, v in record.items() if k != "hmac"}, sort_keys=True,
                      separators=(",", ":")).encode()  # fmt: skip


def sign(record: dict, cache_root: Path | None = None) -> dict:
    """``record`` with its ``hmac`` under this user's key."""
    mac = hmac.new(cache_key(cache_root), _canonical(record), hashlib.sha256).hexdigest()
    return {**{k: v for k, v in record.items() if k != "hmac"}, "hmac": mac}


def signed(record: dict, cache_root: Path | None = None) -> bool:
    """Whether ``record``'s ``hmac`` is this user's signature of its content."""
    mac = record.get("hmac")
    if not isinstance(mac, str):
        return False
    expected = hmac.new(cache_key(cache_root), _canonical(record), hashlib.sha256).hexdigest()
    return hmac.compare_digest(mac, expected)


def marker_source(source_hash: str) -> str:
    """The C unit that embeds ``source_hash`` in a library."""
    if not _HEX64.fullmatch(source_hash.encode()):
        raise ValueError(f"source hash {source_hash!r} is not 64 lowercase hex digits")
    return ("/* The hash of the sources this library was built from (codegen.cache_trust). */\n"
            f'const char rled_source_sha256[] = "{MARKER.decode()}{source_hash}";\n')  # fmt: skip


def embedded_source_hash(library: Path | bytes) -> str | None:
    """The source hash a library (a path or its bytes) carries, read from its bytes (never
    loaded); None when it carries none or several different ones."""
    data = library if isinstance(library, bytes) else Path(library).read_bytes()
    found = set()
    start = data.find(MARKER)
    while start >= 0:
        value = data[start + len(MARKER) : start + len(MARKER) + 64]
        if _HEX64.fullmatch(value):
            found.add(value.decode())
        start = data.find(MARKER, start + 1)
    return found.pop() if len(found) == 1 else None
