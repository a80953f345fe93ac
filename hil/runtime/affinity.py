"""CPU affinity of the node processes from one spec string (``--cpu-affinity``).

``""`` (default): no pinning. ``auto``: the simulated hardware and the logger (plant,
logger) on the first CPU, the controllers on the last, so a controller is never queued
behind the plant's integration (on one CPU: no pinning). Otherwise ``NAME=CPUS`` pairs
separated by ``;``, CPUS as ``0`` or ``0,1`` or ``0-1``; NAME a node name or a prefix
ending in ``*`` (``local_*``); nodes not named are not pinned.
"""

from __future__ import annotations

import os

from firmware_py.ecu.table import NODE_NAMES


def _cpus(text: str) -> tuple[int, ...]:
    out: set[int] = set()
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        lo = int(a)
        hi = int(b) if sep else lo
        if lo < 0 or hi < lo:
            raise ValueError(f"bad CPU range {part!r}")
        out.update(range(lo, hi + 1))
    return tuple(sorted(out))


def parse_affinity(spec: str, n_cpus: int | None = None) -> dict[str, tuple[int, ...]]:
    """``{node: cpus}`` of ``spec`` (see module doc); ValueError naming the bad part."""
    spec = spec.strip()
    if not spec:
        return {}
    n = n_cpus if n_cpus is not None else (os.cpu_count() or 1)
    if spec == "auto":
        if n < 2:
            return {}
        hw, ctl = (0,), (n - 1,)
        return {name: hw if name in ("plant", "logger") else ctl for name in NODE_NAMES}
    out: dict[str, tuple[int, ...]] = {}
    for item in spec.split(";"):
        name, eq, cpus = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise ValueError(f"--cpu-affinity {item!r}: expected NAME=CPUS (e.g. plant=0)")
        try:
            got = _cpus(cpus)
        except ValueError as exc:
            raise ValueError(f"--cpu-affinity {item!r}: {exc}") from exc
        if any(c >= n for c in got):
            raise ValueError(f"--cpu-affinity {item!r}: this machine has CPUs 0-{n - 1}")
        names = ([x for x in NODE_NAMES if x.startswith(name[:-1])] if name.endswith("*")
                 else [name] if name in NODE_NAMES else [])
        if not names:
            raise ValueError(f"--cpu-affinity {item!r}: unknown node; nodes: "
                             f"{', '.join(NODE_NAMES)}")
        out.update(dict.fromkeys(names, got))
    return out
