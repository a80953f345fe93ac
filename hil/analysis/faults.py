"""The ``Faults`` bits of the ``Status_<NODE>`` frames, decoded, with when they were set.

Bit meanings (dbc/README.md): wheel ECUs use :class:`~firmware_py.comm.codec.WheelFault`;
the center sets bit i when LocalReport of wheel i (FR, FL, RR, RL) is missing; a local
layer sets bit 0 target stale, 1 sensor stale, 2 wheel status stale, 3 force limited.
Each bit is reported with its frames and first/last time (s from the log start), split
into the frames inside the road window (while the plant sent its cycle frames) and
those outside it (start-up and shutdown, when stale inputs are expected).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from firmware_py.comm.codec import WheelFault
from fourwics_contract import WHEELS

LOCAL_FAULT_NAMES = ("target stale", "sensor stale", "wheel status stale", "force limited")
CENTER_FAULT_NAMES = tuple(f"LocalReport_{w} missing" for w in WHEELS)


def fault_bit_names(dbc_node: str) -> tuple[str, ...]:
    """Names of bits 0..7 of ``Status_<dbc_node>.Faults`` ("bit N" where undefined)."""
    named: Sequence[str] = ()
    if dbc_node.startswith("WHEEL_"):
        named = [str(f.name).lower().replace("_", " ") for f in WheelFault]
    elif dbc_node.startswith("LOCAL_"):
        named = LOCAL_FAULT_NAMES
    elif dbc_node == "CENTER":
        named = CENTER_FAULT_NAMES
    return tuple(named[i] if i < len(named) else f"bit {i}" for i in range(8))


def decode_faults(dbc_node: str, value: int) -> list[str]:
    """The names of the bits set in ``value``."""
    names = fault_bit_names(dbc_node)
    return [names[i] for i in range(8) if value >> i & 1]


def fault_summary(dbc_node: str, faults: np.ndarray, times_ns: np.ndarray, t0_ns: int,
                  road_ns: tuple[int, int] | None,
                  states: np.ndarray | None = None,
                  state_names: Mapping[int, str] | None = None) -> dict[str, Any]:
    """Per set bit: frames, first/last s, states seen; inside vs outside the road window.

    ``road_ns``: (first, last) log time of the plant's cycle frames, None if unknown
    (then every frame counts as inside).
    """
    names = fault_bit_names(dbc_node)
    if road_ns is None:
        inside = np.ones(faults.shape, dtype=bool)
    else:
        inside = (times_ns >= road_ns[0]) & (times_ns <= road_ns[1])
    out: dict[str, Any] = {"during_road": [], "outside_road": []}
    for i in range(8):
        hit = (faults >> i & 1).astype(bool)
        for key, sel in (("during_road", hit & inside), ("outside_road", hit & ~inside)):
            if not sel.any():
                continue
            t = times_ns[sel]
            entry: dict[str, Any] = {"bit": i, "name": names[i], "frames": int(sel.sum()),
                                     "first_s": (int(t[0]) - t0_ns) / 1e9,
                                     "last_s": (int(t[-1]) - t0_ns) / 1e9}
            if states is not None:
                seen = sorted({int(v) for v in states[sel]})
                entry["states"] = [(state_names or {}).get(v, str(v)) for v in seen]
            out[key].append(entry)
    return out


def fault_text(summary: Mapping[str, Any]) -> str:
    """One line: the faults during the road (with times), then a note on the others."""
    def fmt(entries: Sequence[Mapping[str, Any]]) -> str:
        groups: dict[str, list[str]] = {}  # bits set in the same frames share one clause
        for e in entries:
            when = (f"{e['frames']} frame{'s' if e['frames'] != 1 else ''}, "
                    f"{e['first_s']:.2f}-{e['last_s']:.2f} s")
            groups.setdefault(when, []).append(e["name"])
        return "; ".join(f"{' + '.join(names)} ({when})" for when, names in groups.items())

    during = summary.get("during_road", [])
    text = f"faults: {fmt(during)}" if during else "no faults during the road"
    outside = summary.get("outside_road", [])
    if outside:
        text += f"; outside it (start-up/shutdown, expected): {fmt(outside)}"
    return text
