"""Pytest plugin the harness loads on the host to learn which files hold selected tests.

Collection inside the TCG guest is about 40x slower than on the host, and ``-m vcan``
still imports every test module; collecting once on the host lets the guest ``--ignore``
the files that hold no selected test.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: File the plugin writes the selected tests' module paths to, one absolute path a line.
OUTPUT_ENV = "FOURWICS_VM_COLLECT_OUT"


def pytest_collection_finish(session: pytest.Session) -> None:
    """Write the paths of the modules that hold the selected (not deselected) items."""
    out = os.environ.get(OUTPUT_ENV)
    if not out:
        return
    paths = sorted({str(Path(item.path).resolve()) for item in session.items})
    Path(out).write_text("".join(f"{p}\n" for p in paths))
