"""Codec speed (runs only with --benchmark-enable; target: encode+decode < 20 us median)."""

from __future__ import annotations

from typing import Any

from firmware_py.comm.bench import BENCH_MESSAGE, BENCH_SIGNALS, codec_bench
from firmware_py.comm.codec import Decoder, Encoder


def test_bench_encode_decode_control_frame(benchmark: Any) -> None:
    enc, dec = Encoder("LOCAL_FR"), Decoder()

    def cycle() -> bool:
        return dec.decode(*enc.encode(BENCH_MESSAGE, BENCH_SIGNALS)).ok

    assert benchmark(cycle)


def test_codec_bench_function() -> None:
    # Shape only (timings are not asserted in unit tests).
    out = codec_bench(rounds=5, number=5)
    for key in ("encode", "decode", "encode_decode"):
        assert out[f"{key}_median_us"] > 0
        assert out[f"{key}_p99_us"] >= out[f"{key}_median_us"]
