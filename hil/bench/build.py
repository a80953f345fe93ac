"""Which build of the hot modules runs: the pure Python sources or compiled extensions.

The firmware's hot modules are plain typed Python (what MicroPython and a bundle run); a
host may run them compiled from the same source. :func:`build_info` looks at the loaded
modules' files, so it names what actually runs, not what was meant to be installed.
"""

from __future__ import annotations

import importlib
import importlib.machinery
from typing import Any

# the modules a compiled build would compile (the per-frame and per-step code)
HOT_MODULES = ("firmware_py.comm.secoc", "firmware_py.comm.freshness", "firmware_py.comm.plan",
               "firmware_py.local_core", "firmware_py.signals", "firmware_py.ecu.local",
               "firmware_py.ecu.wheel", "firmware_py.ecu.center", "plant_sim.vehicle")


def build_info() -> dict[str, Any]:
    """``{"build": "pure" | "compiled" | "mixed", "compiled": [...], "pure": [...]}``."""
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    compiled: list[str] = []
    pure: list[str] = []
    for name in HOT_MODULES:
        path = getattr(importlib.import_module(name), "__file__", None) or ""
        (compiled if path.endswith(suffixes) else pure).append(name)
    build = "pure" if not compiled else ("compiled" if not pure else "mixed")
    return {"build": build, "compiled": compiled, "pure": pure}
