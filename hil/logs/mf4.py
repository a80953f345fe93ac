"""MF4 (ASAM MDF 4) bus-logging files read in blocks with asammdf.

python-can's MF4Reader asks asammdf for 1000 records at a time and builds a Message per
frame (about 50,000 frames/s here); this reader takes the ``CAN_DataFrame`` channel
group in blocks of :data:`BLOCK` records as numpy arrays. It handles the files with one
``CAN_DataFrame`` group and no error or remote frames (what python-can's MF4Writer and
most data loggers write); :func:`mf4_blocks` returns None for any other layout and the
caller falls back to python-can's reader.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

BLOCK = 200_000  # records per asammdf call (a block of 64-byte frames: ~14 MB)
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def _start_ns(mdf: Any) -> int:
    start = mdf.header.start_time
    if start.tzinfo is None:
        start = start.astimezone()  # asammdf gives local time without a zone
    delta = start - _EPOCH
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


def _data_group(mdf: Any) -> int | None:
    from asammdf import Source
    from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT

    found = None
    for index, group in enumerate(mdf.groups):
        cg = group.channel_group
        src = cg.acq_source
        if not cg.flags & FLAG_CG_BUS_EVENT or src is None:
            continue
        if not src.source_type & Source.SOURCE_BUS or src.bus_type != Source.BUS_TYPE_CAN:
            continue
        names = {c.name for c in group.channels}
        if "CAN_DataFrame" not in names:
            if cg.cycles_nr:
                return None  # error or remote frames: leave them to python-can
            continue
        if found is not None:
            return None
        found = index
    return found


def mf4_blocks(path: Path) -> Iterator[dict[str, np.ndarray]] | None:
    """Blocks of frames as arrays (``t_ns``, ``id``, ``ide``, ``length``, ``data``,
    ``channel``, ``edl``, ``brs``), or None when the layout is not the simple one."""
    from asammdf import MDF

    mdf = MDF(str(path))
    group = _data_group(mdf)
    if group is None:
        mdf.close()
        return None
    return _blocks(mdf, group)


def _blocks(mdf: Any, group: int) -> Iterator[dict[str, np.ndarray]]:
    try:
        start_ns = _start_ns(mdf)
        cycles = int(mdf.groups[group].channel_group.cycles_nr)
        for offset in range(0, cycles, BLOCK):
            sig = mdf.get("CAN_DataFrame", group, record_offset=offset, record_count=BLOCK,
                          raw=False)
            s = sig.samples
            names = set(s.dtype.names or ())
            n = s.shape[0]

            def col(name: str, default: int = 0, s: Any = s, n: int = n,
                    names: set[str] = names) -> np.ndarray:
                full = f"CAN_DataFrame.{name}"
                return np.asarray(s[full]) if full in names else np.full(n, default)

            yield {
                "t_ns": start_ns + np.round(np.asarray(sig.timestamps) * 1e9).astype(np.int64),
                "id": col("ID").astype(np.int64) & 0x1FFFFFFF,
                "ide": col("IDE").astype(bool),
                "length": col("DataLength").astype(np.int64),
                "data": np.asarray(s["CAN_DataFrame.DataBytes"]),
                "channel": col("BusChannel").astype(np.int64),
                "edl": col("EDL").astype(bool),
                "brs": col("BRS").astype(bool),
            }
    finally:
        mdf.close()
