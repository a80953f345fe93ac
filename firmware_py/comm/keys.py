"""Key files: the SecOC pair keys of a vehicle, with a key check value per key.

A key file is JSON::

    {"format": "fourwics-keys", "version": 1, "name": "development",
     "keys": [{"sender": "LOCAL_FR", "receiver": "WHEEL_FR",
               "key": "<32 hex digits>", "kcv": "<6 hex digits>"}, ...]}

One key per node pair that the DBC authenticates (a MAC signal's ``SecOCReceiver`` and
its message's sender: LOCAL_x -> WHEEL_x, CENTRAL -> WHEEL_x, CENTER -> LOCAL_x; 12
pairs). ``kcv`` is :func:`~firmware_py.comm.secoc.key_check_value` of the key: a key
that was mistyped or belongs to another file fails it. :func:`load_keys` checks the
file and, for the nodes given, that every pair they take part in is there; each problem
is one :class:`KeyFileError` line.

The **development key set** (:func:`development_keys`) is deterministic (SHA-256 of a
fixed text per pair) and public: it protects nothing. Nothing uses it by default: it is
only taken when asked for by name (``--development-keys``, the frozen golden vectors),
and then every status line, report and bundle manifest says so. Runs provision their
own random keys (:func:`provision_keys`, mode 0600; ``fourwics keys --out FILE``; an
offline run without a file: :func:`random_keys`, in memory).
"""

from __future__ import annotations

import hashlib
import json
import secrets
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from firmware_py.comm.secoc import KEY_BYTES, KeyRing, key_check_value

FORMAT = "fourwics-keys"
VERSION = 1
DEVELOPMENT_NAME = "development"
RANDOM_NAME = "random (in memory)"
_DEV_TEXT = "fourwics development key v1: "


class KeyFileError(ValueError):
    """A key file that cannot be used (one line saying why)."""


def required_pairs(db: Any = None) -> tuple[tuple[str, str], ...]:
    """The (sender, receiver) pairs the DBC authenticates, sorted."""
    from firmware_py.comm.auth import database_auth
    from firmware_py.comm.codec import get_database

    plans = database_auth(db if db is not None else get_database())
    return tuple(sorted({(p.sender, s.receiver) for p in plans.values() for s in p.slots}))


def node_pairs(nodes: Iterable[str], db: Any = None) -> tuple[tuple[str, str], ...]:
    """The pairs one of ``nodes`` takes part in (the keys those nodes must hold)."""
    mine = set(nodes)
    return tuple(p for p in required_pairs(db) if p[0] in mine or p[1] in mine)


def development_key(sender: str, receiver: str) -> bytes:
    """The public development key of one pair (deterministic)."""
    return hashlib.sha256(f"{_DEV_TEXT}{sender}->{receiver}".encode()).digest()[:KEY_BYTES]


def key_file_data(keys: dict[tuple[str, str], bytes], name: str) -> dict[str, Any]:
    """The JSON form of ``keys``."""
    return {"format": FORMAT, "version": VERSION, "name": name,
            "keys": [{"sender": s, "receiver": r, "key": k.hex(), "kcv": key_check_value(k)}
                     for (s, r), k in sorted(keys.items())]}


def development_keys(db: Any = None) -> KeyRing:
    """Every pair's development key (see the module doc: public, for HIL and offline)."""
    return KeyRing({p: development_key(*p) for p in required_pairs(db)}, DEVELOPMENT_NAME)


def random_key_data(name: str, db: Any = None) -> dict[str, Any]:
    """A new key file's data: a random key per pair (:func:`secrets.token_bytes`)."""
    return key_file_data({p: secrets.token_bytes(KEY_BYTES) for p in required_pairs(db)}, name)


def keys_from_data(data: Any, source: str = "key file",
                   nodes: Iterable[str] | None = None, db: Any = None) -> KeyRing:
    """Check key file ``data`` and return its keys (only those of ``nodes`` when given,
    which must all be there); KeyFileError names the first problem."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise KeyFileError(f"{source}: not a {FORMAT} file")
    if data.get("version") != VERSION:
        raise KeyFileError(f"{source}: version {data.get('version')!r}, expected {VERSION}")
    entries = data.get("keys")
    if not isinstance(entries, list):
        raise KeyFileError(f"{source}: 'keys' must be a list")
    known = set(required_pairs(db))
    keys: dict[tuple[str, str], bytes] = {}
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise KeyFileError(f"{source}: key #{i + 1} is not an object")
        pair = (str(e.get("sender")), str(e.get("receiver")))
        label = f"{source}: key {pair[0]}->{pair[1]}"
        if pair not in known:
            raise KeyFileError(f"{label}: the DBC authenticates no such pair")
        if pair in keys:
            raise KeyFileError(f"{label}: given twice")
        try:
            key = bytes.fromhex(str(e.get("key")))
        except ValueError:
            raise KeyFileError(f"{label}: key is not hex") from None
        if len(key) != KEY_BYTES:
            raise KeyFileError(f"{label}: key has {len(key)} bytes, expected {KEY_BYTES}")
        if str(e.get("kcv", "")).lower() != key_check_value(key):
            raise KeyFileError(f"{label}: wrong key (check value {e.get('kcv')!r} does not "
                               "match)")
        keys[pair] = key
    name = str(data.get("name", ""))
    ring = KeyRing(keys, name)
    if nodes is None:
        return ring
    nodes = tuple(nodes)
    missing = [p for p in node_pairs(nodes, db) if p not in keys]
    if missing:
        s, r = missing[0]
        raise KeyFileError(f"{source}: no key for {s}->{r} (needed by "
                           f"{', '.join(n for n in (s, r) if n in nodes)})")
    return ring.for_nodes(nodes)


def load_keys(path: str | Path, nodes: Iterable[str] | None = None,
              db: Any = None) -> KeyRing:
    """The keys of file ``path``, checked (see :func:`keys_from_data`). There is no
    default: the public development set is :func:`development_keys`, asked for by name."""
    if path is None:
        raise KeyFileError("no key file given (the public development keys are only used "
                           "when asked for: --development-keys)")
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise KeyFileError(f"key file {p}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise KeyFileError(f"key file {p}: not JSON ({exc})") from None
    return keys_from_data(data, f"key file {p}", nodes, db)


def random_keys(db: Any = None, name: str = RANDOM_NAME) -> KeyRing:
    """A fresh random key set in memory (an offline run's, when no file is given)."""
    return keys_from_data(random_key_data(name, db), name, None, db)


def write_key_file(path: str | Path, data: dict[str, Any]) -> Path:
    """Write key file ``data`` to ``path`` readable by its owner only (mode 0600, set
    before any key byte is written)."""
    import os

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(json.dumps(data, indent=1) + "\n")
    return p


def provision_keys(path: str | Path, name: str = "run", db: Any = None) -> Path:
    """A fresh random key file at ``path`` (mode 0600): a run's own key set."""
    return write_key_file(path, random_key_data(name, db))


def is_development(ring: KeyRing) -> bool:
    """True when ``ring`` holds a public development key (anyone can derive it)."""
    return any(k.key == development_key(*pair) for pair, k in ring.keys.items())
