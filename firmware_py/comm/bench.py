"""Micro-benchmark of the codec (a tool for the CLI, not used by firmware steps).

It reads the performance counter, which firmware step functions never do; keep it
out of control code.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from firmware_py.comm.codec import Decoder, Encoder

BENCH_MESSAGE = "LocalCmd_FR"
BENCH_SIGNALS: dict[str, Any] = {
    "ForceCmd": 1234.4,
    "TargetCounter": 3,
    "SensorCounter": 7,
    "Mode": 0,
    "CycleIndex": 5,
}


def codec_bench(
    rounds: int = 200,
    number: int = 50,
    message: str = BENCH_MESSAGE,
    signals: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Median (and p99) microseconds of encode, decode and encode+decode of one frame.

    ``rounds`` timing samples, each the mean over ``number`` calls.
    """
    if rounds < 1 or number < 1:
        raise ValueError("rounds and number must be >= 1")
    sig = dict(BENCH_SIGNALS if signals is None else signals)
    enc, dec = Encoder(), Decoder()
    frame_id, data = enc.encode(message, sig)
    samples: dict[str, list[float]] = {"encode": [], "decode": [], "encode_decode": []}
    clock = time.perf_counter_ns
    for _ in range(rounds):
        t0 = clock()
        for _ in range(number):
            enc.encode(message, sig)
        t1 = clock()
        for _ in range(number):
            dec.decode(frame_id, data)
        t2 = clock()
        for _ in range(number):
            dec.decode(*enc.encode(message, sig))
        t3 = clock()
        samples["encode"].append((t1 - t0) / number / 1e3)
        samples["decode"].append((t2 - t1) / number / 1e3)
        samples["encode_decode"].append((t3 - t2) / number / 1e3)
    out: dict[str, Any] = {"message": message, "rounds": rounds, "number": number}
    for key, values in samples.items():
        ordered = sorted(values)
        out[f"{key}_median_us"] = statistics.median(ordered)
        out[f"{key}_p99_us"] = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
    return out
