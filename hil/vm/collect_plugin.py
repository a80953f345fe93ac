"""Pytest plugin the harness uses to collect ``-m vcan`` tests once on the host.

Collection inside the TCG guest is about 40x slower than on the host, and ``-m vcan``
still imports every test module. On the host the plugin records which modules hold a
selected test (``FOURWICS_VM_COLLECT_OUT``); in the guest it makes pytest skip every
other test module (``FOURWICS_VM_COLLECT_ALLOW``), including ones added since.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: File the plugin writes the selected tests' module paths to, one absolute path a line.
OUTPUT_ENV = "FOURWICS_VM_COLLECT_OUT"
#: File listing the only test modules to collect (same format as the output file).
ALLOW_ENV = "FOURWICS_VM_COLLECT_ALLOW"


def read_paths(path: Path) -> set[Path]:
    """Paths from a file written by this plugin (one a line)."""
    return {Path(line) for line in path.read_text().splitlines() if line}


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """In the guest: ignore test modules the host found no selected test in."""
    allow = os.environ.get(ALLOW_ENV)
    if not allow or collection_path.suffix != ".py" or collection_path.name == "conftest.py":
        return None
    allowed = config.stash.get(_ALLOWED_KEY, None)
    if allowed is None:
        allowed = read_paths(Path(allow))
        config.stash[_ALLOWED_KEY] = allowed
    return True if collection_path.resolve() not in allowed else None


def pytest_collection_finish(session: pytest.Session) -> None:
    """On the host: write the paths of the modules that hold selected items."""
    out = os.environ.get(OUTPUT_ENV)
    if not out:
        return
    paths = sorted({str(Path(item.path).resolve()) for item in session.items})
    Path(out).write_text("".join(f"{p}\n" for p in paths))


_ALLOWED_KEY = pytest.StashKey[set[Path]]()
