"""Codec speed: one frame encoded, E2E-protected, checked and decoded, plan against cantools.

For every DBC message (an application-signal dict at 37 % of each range) the time of
``Decoder.decode(*Encoder.encode(name, signals, strict=False))`` (encode with range
policy, alive counter and CRC; CRC check, counter check, range check and decode), on the
compiled plan (the codec's default) and on cantools' own encode/decode (``engine=
"cantools"``, what the codec ran on before the plan) in the same run, alternating, so the
ratio holds under load. Medians per message over ``rounds`` samples of ``number`` frames,
averaged over the messages. This module reads clocks; firmware never does.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from firmware_py.comm import codec

ENGINES = ("plan", "cantools")
PLAN_TARGET_US = 3.0
RATIO_TARGET = 0.3


def codec_frame_bench(rounds: int = 30, number: int = 200) -> dict[str, Any]:
    """``plan_us`` and ``cantools_us``: encode + decode + E2E of one frame (us), the mean
    over the messages of the median per message; ``ratio`` plan / cantools; per-message
    medians under ``messages``."""
    if rounds < 1 or number < 1:
        raise ValueError("rounds and number must be >= 1")
    dbs = {e: codec.get_database(engine=e) for e in ENGINES}
    clock = time.perf_counter_ns
    per_message: dict[str, dict[str, float]] = {}
    for name in codec.message_names():
        signals = codec.example_signals(name, 0.37)
        pairs = {e: (codec.Encoder(db=db), codec.Decoder(db=db)) for e, db in dbs.items()}
        samples: dict[str, list[float]] = {e: [] for e in ENGINES}
        for _ in range(rounds):
            for e, (enc, dec) in pairs.items():
                t0 = clock()
                for _ in range(number):
                    dec.decode(*enc.encode(name, signals, strict=False))
                samples[e].append((clock() - t0) / number / 1e3)
        per_message[name] = {f"{e}_us": statistics.median(samples[e]) for e in ENGINES}
    plan_us = statistics.fmean(m["plan_us"] for m in per_message.values())
    cantools_us = statistics.fmean(m["cantools_us"] for m in per_message.values())
    return {"plan_us": plan_us, "cantools_us": cantools_us, "ratio": plan_us / cantools_us,
            "rounds": rounds, "number": number, "messages": per_message}
