"""Load generator: valid DBC frames, rolling counters, exact long-run rate, and a smoke
run of the HIL benchmark harness (tiny sizes)."""

from __future__ import annotations

import uuid
from collections import Counter

import can
import pytest

from firmware_py.comm import codec
from hil.harness.loadgen import LoadGenerator


class FakeClock:
    """Virtual time: sleep advances it (no real waiting)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.t += dt


def _pair() -> tuple[can.BusABC, can.BusABC]:
    channel = f"loadgen-{uuid.uuid4().hex}"
    return (can.Bus(interface="virtual", channel=channel),
            can.Bus(interface="virtual", channel=channel))


def test_frames_are_valid_and_counters_roll_per_message() -> None:
    tx, rx = _pair()
    clock = FakeClock()
    try:
        gen = LoadGenerator(tx, 9000.0, clock=clock.now, sleep=clock.sleep)
        stats = gen.run(0.1)
        frames = []
        while (m := rx.recv(0)) is not None:
            frames.append(m)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert stats.sent == 900 == len(frames)
    dec = codec.Decoder()
    statuses = Counter(dec.decode(m.arbitration_id, bytes(m.data)).status for m in frames)
    # every frame decodes cleanly and each message's AliveCounter steps by one
    assert statuses == Counter({codec.DecodeStatus.OK: 900})
    assert sum(stats.by_message.values()) == 900
    assert len(stats.by_message) == len(codec.message_names())


def test_absolute_deadlines_keep_the_rate_when_bursts_are_late() -> None:
    tx, rx = _pair()
    clock = FakeClock()

    def slow_sleep(dt: float) -> None:
        clock.sleep(dt + 0.0007)  # every wake-up 0.7 ms late

    try:
        gen = LoadGenerator(tx, 5000.0, burst_period_s=0.001, clock=clock.now, sleep=slow_sleep)
        stats = gen.run(1.0)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert stats.sent == 5000
    # late wake-ups do not accumulate: the run still takes about 1 s
    assert stats.elapsed_s == pytest.approx(1.0, abs=0.01)
    assert stats.rate_fps == pytest.approx(5000, rel=0.01)


def test_bad_rate_is_refused() -> None:
    tx, rx = _pair()
    try:
        with pytest.raises(ValueError, match="rate"):
            LoadGenerator(tx, 0.0)
    finally:
        tx.shutdown()
        rx.shutdown()
