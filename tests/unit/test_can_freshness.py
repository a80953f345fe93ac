"""Freshness and health of received messages, driven by explicit timestamps."""

from __future__ import annotations

import pytest

from firmware_py.comm import codec
from firmware_py.comm.codec import Decoder, DecodeStatus, Encoder
from firmware_py.comm.freshness import FreshnessConfig, MessageHealth

MS = 1_000_000


def _frames(name: str, sender: str, n: int) -> list[tuple[int, bytes]]:
    enc = Encoder(sender)
    return [enc.encode(name, codec.example_signals(name)) for _ in range(n)]


def test_timeout_from_dbc_cycle_time() -> None:
    cfg = FreshnessConfig(missed_cycles=3, jitter_margin_cycles=0.0)
    h = MessageHealth.for_message("CenterTargetsZ", cfg)
    assert h.timeout_ns == 60 * MS
    assert MessageHealth.for_message("Status_BODY", cfg).timeout_ns == 1500 * MS
    assert MessageHealth.for_message("LocalCmd_FR").timeout_ns == 65 * MS  # default margin


def test_stale_after_three_missed_cycles() -> None:
    cfg = FreshnessConfig(missed_cycles=3, jitter_margin_cycles=0.0)
    h = MessageHealth.for_message("WheelSensor_FR", cfg)
    dec = Decoder()
    assert h.stale(0) and not h.valid(0)  # never received
    frames = _frames("WheelSensor_FR", "WHEEL_FR", 3)
    for k, f in enumerate(frames):
        h.update(dec.decode(*f), k * 20 * MS)
    last = 40 * MS
    assert h.valid(last + 60 * MS)
    assert not h.valid(last + 60 * MS + 1)
    assert h.age_ns(last + 5 * MS) == 5 * MS
    assert h.value("SuspDefl") == pytest.approx(
        codec.example_signals("WheelSensor_FR")["SuspDefl"], abs=1e-4
    )
    h.reset()
    assert h.stale(last) and h.good_frames == 0


def test_error_counts_and_consecutive_bad() -> None:
    cfg = FreshnessConfig(max_consecutive_bad=2)
    h = MessageHealth.for_message("LocalCmd_FR", cfg)
    dec = Decoder()
    frames = _frames("LocalCmd_FR", "LOCAL_FR", 6)
    h.update(dec.decode(*frames[0]), 0)
    fid, data = frames[1]
    h.update(dec.decode(fid, bytes([data[0] ^ 1]) + data[1:]), 20 * MS)
    assert h.crc_failures == 1 and h.valid(20 * MS)
    h.update(dec.decode(fid, data[:5]), 21 * MS)
    assert h.dlc_errors == 1 and not h.valid(21 * MS)  # two bad in a row
    h.update(dec.decode(*frames[1]), 22 * MS)
    assert h.valid(22 * MS) and h.consecutive_bad == 0
    h.update(dec.decode(*frames[1]), 40 * MS)  # repeated: no refresh
    assert h.last_status is DecodeStatus.REPEATED and h.counter_jumps == 1
    assert h.last_good_ns == 22 * MS
    h.update(dec.decode(*frames[5]), 60 * MS)  # 3 lost
    assert h.counter_jumps == 2 and h.lost_frames == 3 and h.last_good_ns == 60 * MS


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        FreshnessConfig(missed_cycles=0)
    with pytest.raises(ValueError):
        FreshnessConfig(jitter_margin_cycles=1.5)
    with pytest.raises(codec.UnknownMessageError):
        MessageHealth.for_message("Nope")
