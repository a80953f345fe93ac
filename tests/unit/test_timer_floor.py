"""The timer floor: an idle process's wake-up lateness to absolute instants."""

from __future__ import annotations

from hil.harness.timer_floor import measure_here, wake_latencies_ns


def test_wake_ups_are_never_early_and_are_counted() -> None:
    late = wake_latencies_ns(50, 0.001)
    assert len(late) == 50 and min(late) >= 0
    res = measure_here(50, 0.001, priority=0)
    lat = res["latency_us"]
    assert res["wakeups"] == 50 and res["sched_fifo"] is False
    assert 0 <= lat["p50"] <= lat["p99"] <= lat["max"]
    assert lat["p99"] <= res["p999_us"] <= lat["max"]
