"""The non-volatile SecOC state of a node: a JSON file its runner keeps.

What :meth:`firmware_py.comm.secoc.Freshness.state` holds (each freshness source's trip
counter, own or adopted, and the bound on the highest freshness value accepted per
message), in a file per node process: the HIL's run folder (``secoc/state/NODE.json``,
beside the run's keys), a bundle's ``--state FILE`` (default beside the bundle), a
board's state-file path. Written atomically (a temporary file, then a rename), mode
0600, whenever the manager asks (:attr:`~firmware_py.comm.secoc.Freshness.persist_due`:
a new trip, a bound reached) and at exit. A missing file is a first start.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from firmware_py.comm.secoc import Freshness

FORMAT = "fourwics-secoc-state"
VERSION = 1


class StateFileError(ValueError):
    """A state file that cannot be used (one line)."""


def load_state(path: str | Path, fvm: Freshness) -> bool:
    """Restore ``fvm`` from ``path``; False when there is no file (a first start)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        return False
    except (OSError, ValueError) as exc:
        raise StateFileError(f"state file {p}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise StateFileError(f"state file {p}: not a {FORMAT} file")
    if data.get("version") != VERSION:
        raise StateFileError(f"state file {p}: version {data.get('version')!r}, expected "
                             f"{VERSION}")
    try:
        fvm.load(data)
    except (TypeError, ValueError, KeyError, IndexError) as exc:
        raise StateFileError(f"state file {p}: {exc}") from None
    return True


def save_state(path: str | Path, fvm: Freshness, node: str = "") -> None:
    """Write ``fvm``'s non-volatile state to ``path`` (atomic, mode 0600)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps({"format": FORMAT, "version": VERSION, "node": node,
                            **fvm.state()}, sort_keys=True) + "\n")
    os.replace(tmp, p)
    fvm.persisted()


class StateFile:
    """``fvm``'s state file at ``path`` (None: volatile, nothing written): loaded now,
    written by :meth:`sync` when due and by :meth:`close`."""

    def __init__(self, path: str | Path | None, fvm: Freshness, node: str = "") -> None:
        self.path = None if path is None else Path(path)
        self.fvm = fvm
        self.node = node
        self.writes = 0
        self.loaded = self.path is not None and load_state(self.path, fvm)

    def sync(self) -> None:
        """Write the state if the manager asks for it."""
        if self.path is not None and self.fvm.persist_due:
            save_state(self.path, self.fvm, self.node)
            self.writes += 1

    def close(self) -> None:
        if self.path is not None:
            save_state(self.path, self.fvm, self.node)
            self.writes += 1
