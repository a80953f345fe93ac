"""The compiled DBC kept between processes, keyed by the DBC's SHA-256 (CPython only).

Loading the DBC with cantools and compiling every message's straight-line codec
functions costs about 0.15 s per process; a cache entry holds both, so a process that
finds one skips the parsing and the compilation:

* the cantools ``Database`` parsed from the DBC (pickled), keyed by the SHA-256 of the
  DBC's bytes, the cantools version and the Python version, so an edited DBC, another
  cantools or another interpreter never reads an old entry (the full key is stored in
  the entry and compared on load);
* the code objects of the plan's functions (marshalled), each keyed by the SHA-256 of
  its generated source: a changed plan builder generates other sources and compiles
  them anew, so a code object is only ever used for the exact text it was compiled
  from.

Where: ``$FOURWICS_CACHE_DIR``, else ``$XDG_CACHE_HOME/fourwics``, else
``~/.cache/fourwics``; ``FOURWICS_DBC_CACHE=0`` turns the cache off. An entry is a
SHA-256 of its payload followed by the payload, written to a temporary file and renamed
(atomic); an entry that is truncated, corrupt, of another key, not owned by this user
or unreadable is ignored and rewritten, and a cache directory that cannot be written
leaves the codec working without it. The cache is trusted like ``__pycache__``: it lives
in the user's own directory.
"""

from __future__ import annotations

import hashlib
import marshal
import os
import pickle
import sys
import tempfile
from pathlib import Path
from types import CodeType
from typing import Any

FORMAT = 1  # bump when the entry's layout changes
_DIGEST = 32  # bytes of the SHA-256 in front of the payload


def cache_dir() -> Path | None:
    """The cache directory (see the module doc), None when the cache is off."""
    if os.environ.get("FOURWICS_DBC_CACHE", "1") == "0":
        return None
    env = os.environ.get("FOURWICS_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        base = Path(xdg) if xdg else Path.home() / ".cache"
    except RuntimeError:  # no home directory
        return None
    return base / "fourwics"


def entry_key(dbc_bytes: bytes, cantools_version: str) -> str:
    """What an entry depends on: the DBC's SHA-256, cantools', Python's and the format's
    versions (marshal and pickle are only read back by the interpreter that wrote them)."""
    return (f"dbc-{hashlib.sha256(dbc_bytes).hexdigest()}-cantools-{cantools_version}"
            f"-py-{sys.implementation.cache_tag}-{FORMAT}")


def _path(key: str) -> Path | None:
    d = cache_dir()
    return None if d is None else d / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.pickle"


def source_key(source: str) -> str:
    """The key of a generated source's code object."""
    return hashlib.sha256(source.encode()).hexdigest()


def load(key: str) -> tuple[Any, dict[str, CodeType]] | None:
    """The cached ``(cantools database, {source key: code object})`` of ``key``, None when
    there is no good entry."""
    path = _path(key)
    if path is None:
        return None
    try:
        with open(path, "rb") as f:
            if hasattr(os, "getuid") and os.fstat(f.fileno()).st_uid != os.getuid():
                return None  # someone else's file: not trusted
            blob = f.read()
        digest, payload = blob[:_DIGEST], blob[_DIGEST:]
        if len(digest) != _DIGEST or hashlib.sha256(payload).digest() != digest:
            return None
        entry = pickle.loads(payload)
        if not isinstance(entry, dict) or entry.get("key") != key:
            return None
        code = {k: marshal.loads(v) for k, v in entry["code"].items()}
        return entry["db"], code
    except Exception:  # noqa: BLE001 - any bad entry is a miss: rebuilt and rewritten
        return None


def store(key: str, db: Any, code: dict[str, CodeType]) -> bool:
    """Write the entry of ``key`` (atomically); False when it could not be written."""
    path = _path(key)
    if path is None:
        return False
    try:
        payload = pickle.dumps({"key": key, "db": db,
                                "code": {k: marshal.dumps(c) for k, c in code.items()}},
                               protocol=pickle.HIGHEST_PROTOCOL)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(hashlib.sha256(payload).digest() + payload)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
        return True
    except Exception:  # noqa: BLE001 - an unwritable cache only costs time
        return False
