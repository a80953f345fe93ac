"""Output paths checked before any work: a command that will write a file or a folder
proves it can, first, and leaves nothing behind when it cannot (one-line error)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


class OutputPathError(ValueError):
    """The path cannot be written (a one-line message, exit code 2)."""


def probe_folder(folder: Path, *, keep: bool) -> Path:
    """Create ``folder`` (and parents) and write a probe file into it.

    ``keep``: leave the created folders (else remove the ones this call made, so a
    check leaves no trace). On failure the created folders are always removed.
    """
    folder = Path(folder)
    created: list[Path] = []
    p = folder
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    ok = False
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fourwics-probe-")
        os.close(fd)
        os.unlink(probe)
        ok = True
    except OSError as exc:
        raise OutputPathError(f"{folder} is not writable: {exc.strerror or exc}") from exc
    finally:
        if not (ok and keep):
            for d in created:  # innermost first; only the empty folders made here
                with contextlib.suppress(OSError):
                    d.rmdir()
    return folder.resolve()


def check_output(path: Path, option: str, *, directory: bool = False) -> None:
    """Prove that ``path`` (a file; with ``directory`` a folder) can be written.

    Raises :class:`OutputPathError` naming ``option``; writes nothing that stays.
    """
    path = Path(path)
    if directory and path.exists() and not path.is_dir():
        raise OutputPathError(f"{option} {path}: exists and is not a directory")
    if not directory and path.is_dir():
        raise OutputPathError(f"{option} {path}: is a directory, give a file name")
    try:
        probe_folder(path if directory else path.parent, keep=False)
    except OutputPathError as exc:
        raise OutputPathError(f"{option} {path}: cannot write there ({exc})") from exc
    if not directory and path.exists() and not os.access(path, os.W_OK):
        raise OutputPathError(f"{option} {path}: the file is not writable")
