"""Two observers of one bus (our logger and ``candump -L``, say): their receive-time
differences, frame by frame.

Frames are paired per CAN id in order (two sockets on one bus see each id in the same
order; the interleaving of different ids may differ), on equal payloads. The figures
derived from time differences (periods, jitter, chain latencies) of the two logs can
then differ by at most twice the largest deviation of a pair's difference from the
median difference (the clocks' offset): :func:`receive_time_differences` gives that
bound as ``bound_us``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hil.analysis.stats import p50_p99_max
from hil.mcap_log.reader import FrameArrays


def _by_id(fa: FrameArrays) -> dict[tuple[int, bool], np.ndarray]:
    usable = np.flatnonzero(~(fa.is_error_frame | fa.is_remote_frame))
    key = fa.arbitration_id[usable].astype(np.int64) * 2 + fa.is_extended[usable]
    order = usable[np.lexsort((fa.log_time_ns[usable], key))]
    skey = fa.arbitration_id[order].astype(np.int64) * 2 + fa.is_extended[order]
    cuts = np.flatnonzero(np.diff(skey)) + 1
    return {(int(g[0] // 2), bool(g[0] % 2)): rows
            for g, rows in zip(np.split(skey, cuts), np.split(order, cuts), strict=True)
            if g.size}


def receive_time_differences(ref: FrameArrays, other: FrameArrays) -> dict[str, Any]:
    """Receive time in ``other`` minus in ``ref`` for each frame both logged.

    Per id, frames are paired in order while their payloads agree (a frame missing in
    one log ends that id's pairing at the first disagreement, counted as unpaired).
    Keys: ``paired``, ``unpaired_ref``, ``unpaired_other``, ``offset_us`` (median
    difference), ``deviation_us`` (p50/p99/max of |difference - median|) and
    ``bound_us`` (2 x the largest deviation: how far a figure made of two stamps may
    differ between the two logs).
    """
    a, b = _by_id(ref), _by_id(other)
    diffs: list[np.ndarray] = []
    unpaired_ref = unpaired_other = 0
    for key in set(a) | set(b):
        ra, rb = a.get(key, np.zeros(0, dtype=np.int64)), b.get(key, np.zeros(0, dtype=np.int64))
        n = min(ra.size, rb.size)
        width = min(ref.data.shape[1], other.data.shape[1])
        same = np.all(ref.data[ra[:n], :width] == other.data[rb[:n], :width], axis=1)
        same &= ref.length[ra[:n]] == other.length[rb[:n]]
        ok = n if bool(np.all(same)) else int(np.argmin(same))
        diffs.append(other.log_time_ns[rb[:ok]] - ref.log_time_ns[ra[:ok]])
        unpaired_ref += ra.size - ok
        unpaired_other += rb.size - ok
    d = np.concatenate(diffs) if diffs else np.zeros(0, dtype=np.int64)
    out: dict[str, Any] = {"paired": int(d.size), "unpaired_ref": unpaired_ref,
                           "unpaired_other": unpaired_other}
    if d.size == 0:
        out.update(offset_us=None, deviation_us=p50_p99_max([]), bound_us=None)
        return out
    median = float(np.median(d))
    dev = np.abs(d - median)
    out.update(offset_us=median / 1e3, deviation_us=p50_p99_max(dev, 1e-3),
               bound_us=2.0 * float(dev.max()) / 1e3)
    return out
