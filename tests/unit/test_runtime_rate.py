"""Rate keeping on absolute deadlines, with an explicit fake clock (no sleeps)."""

from __future__ import annotations

import gc

import pytest

from hil.runtime.clock import FakeClock
from hil.runtime.rate import Rate
from hil.runtime.realtime import apply_realtime, freeze_gc

MS = 1_000_000


def test_deadlines_are_absolute_so_work_does_not_drift() -> None:
    clock = FakeClock(start_ns=5 * MS)
    rate = Rate(MS, clock, start_ns=10 * MS)
    served = []
    for k in range(100):
        assert rate.wait() == 1
        served.append(clock.now_ns())
        clock.advance((k % 7) * 100_000)  # 0..0.6 ms of work, varying
    assert served == [10 * MS + k * MS for k in range(100)]
    assert rate.next_ns == 110 * MS
    assert rate.stats.cycles == 100
    assert rate.stats.late_cycles == 0 and rate.stats.worst_lateness_ns == 0


def test_wake_up_latency_is_counted_as_lateness() -> None:
    clock = FakeClock(sleep_overshoot_ns=30_000)
    rate = Rate(MS, clock, start_ns=MS)
    for _ in range(10):
        rate.wait()
    assert rate.stats.total_lateness_ns == 10 * 30_000
    assert rate.stats.worst_lateness_ns == 30_000
    assert rate.stats.late_cycles == 0  # under the half-period tolerance
    assert rate.next_ns == 11 * MS  # the overshoot did not shift the schedule


def test_late_cycles_and_catch_up_below_the_skip_limit() -> None:
    clock = FakeClock()
    rate = Rate(MS, clock, start_ns=MS, max_lag_periods=10)
    rate.wait()
    clock.advance(3 * MS + 200_000)  # a 3.2 ms stall
    consumed = [rate.wait() for _ in range(4)]
    assert consumed == [1, 1, 1, 1]  # served back to back, nothing skipped
    assert rate.stats.skipped_cycles == 0
    assert rate.stats.worst_lateness_ns == 2 * MS + 200_000
    # deadlines 2, 3, 4 ms served at 4.2 ms: 2.2 and 1.2 ms late; 0.2 ms is within tolerance
    assert rate.stats.late_cycles == 2
    assert rate.remaining_ns() > 0


def test_far_behind_skips_and_keeps_phase() -> None:
    clock = FakeClock()
    rate = Rate(MS, clock, start_ns=MS, max_lag_periods=5)
    rate.wait()
    clock.advance(20 * MS + 300_000)  # 20.3 ms stall, deadline at 2 ms was due
    consumed = rate.wait()
    assert consumed > 1
    assert rate.stats.skipped_cycles == consumed - 1
    assert rate.next_ns % MS == 0 and rate.next_ns > clock.now_ns()
    assert rate.next_ns - clock.now_ns() <= MS


def test_never_skip_policy_serves_every_deadline() -> None:
    clock = FakeClock()
    rate = Rate(MS, clock, start_ns=MS, max_lag_periods=None)
    rate.wait()
    clock.advance(50 * MS)
    total = sum(rate.wait() for _ in range(51))
    assert total == 51 and rate.stats.skipped_cycles == 0
    assert rate.stats.cycles == 52


def test_mark_before_the_deadline_does_nothing() -> None:
    clock = FakeClock()
    rate = Rate(MS, clock, start_ns=MS)
    assert not rate.due()
    assert rate.mark() == 0 and rate.stats.cycles == 0
    clock.advance(MS)
    assert rate.due() and rate.mark() == 1


@pytest.mark.parametrize("kwargs", [{"period_ns": 0}, {"period_ns": MS, "max_lag_periods": 0}])
def test_bad_rate_arguments(kwargs: dict[str, int]) -> None:
    with pytest.raises(ValueError):
        Rate(clock=FakeClock(), **kwargs)


def test_realtime_helpers_report_what_they_applied() -> None:
    was_enabled = gc.isenabled()
    try:
        rep = apply_realtime(0, cpus=None)
        assert rep.sched_fifo_priority == 0 and rep.gc_disabled and not gc.isenabled()
        freeze_gc(rep)
        assert rep.gc_frozen and gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
