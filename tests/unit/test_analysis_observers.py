"""Receive-time differences of two observers of one bus, paired per id in order."""

from __future__ import annotations

import numpy as np
import pytest

from hil.analysis.observers import receive_time_differences
from hil.mcap_log import FrameArrays, RawFrame


def arrays(frames: list[tuple[int, int, bytes]]) -> FrameArrays:
    return FrameArrays.from_frames(RawFrame(t, t, i, False, len(d), d, "can0")
                                   for t, i, d in frames)


def test_offsets_and_bound_of_two_observers() -> None:
    rng = np.random.default_rng(2)
    ref, other = [], []
    for k in range(300):
        t = 10**18 + k * 1_000_000
        fid = 0x100 + k % 3
        data = bytes([k % 256])
        ref.append((t, fid, data))
        dev = int(rng.integers(-4_000, 4_001))  # +-4 us around a 50 us offset
        if k != 150:  # the second observer missed one frame
            other.append((t + 50_000 + dev, fid, data))
    other.sort()
    got = receive_time_differences(arrays(ref), arrays(other))
    # id 0x100 (k = 150 is one of its frames) pairs only up to the missing frame
    assert got["unpaired_ref"] == 100 - 50 and got["unpaired_other"] == 100 - 51
    assert got["paired"] == 200 + 50
    assert got["offset_us"] == pytest.approx(50.0, abs=1.0)
    assert got["deviation_us"]["max"] <= 5.0
    assert got["bound_us"] == pytest.approx(2 * got["deviation_us"]["max"])


def test_no_common_frames() -> None:
    got = receive_time_differences(arrays([(1, 1, b"a")]), arrays([(2, 2, b"b")]))
    assert got["paired"] == 0 and got["bound_us"] is None
