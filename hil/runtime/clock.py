"""Clocks the runtime schedules against: integer nanoseconds, injectable for tests.

:class:`MonotonicClock` is the real one (``time.monotonic_ns``); :class:`FakeClock`
holds explicit time that only moves when told to (``sleep_until`` jumps there), so
rate-keeping logic is unit tested without sleeping.
"""

from __future__ import annotations

import time
from typing import Protocol

# Below this remaining time sleep_until spins instead of sleeping: the kernel's timer
# slack (50 us default) plus scheduler wake-up would otherwise make every wake late.
SPIN_NS = 200_000


class Clock(Protocol):
    """Monotonic time source in ns with an absolute-deadline sleep."""

    def now_ns(self) -> int:
        """Current time, ns (monotonic, arbitrary origin)."""
        ...

    def sleep_until(self, t_ns: int) -> None:
        """Return at or after ``t_ns`` (immediately when it is already past)."""
        ...


class MonotonicClock:
    """``time.monotonic_ns`` with a sleep to an absolute deadline (sleep, then a short spin)."""

    def __init__(self, spin_ns: int = SPIN_NS) -> None:
        if spin_ns < 0:
            raise ValueError(f"spin_ns must be >= 0, got {spin_ns}")
        self.spin_ns = spin_ns

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, t_ns: int) -> None:
        remaining = t_ns - time.monotonic_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
        while time.monotonic_ns() < t_ns:
            pass


class FakeClock:
    """Explicit time for tests: ``advance``/``set`` move it, ``sleep_until`` jumps to the deadline.

    ``sleep_overshoot_ns`` is added to every sleep that actually waits (wake-up latency).
    """

    def __init__(self, start_ns: int = 0, sleep_overshoot_ns: int = 0) -> None:
        self._t = start_ns
        self.sleep_overshoot_ns = sleep_overshoot_ns
        self.sleeps = 0

    def now_ns(self) -> int:
        return self._t

    def advance(self, dt_ns: int) -> None:
        """Let ``dt_ns`` pass (work done by the caller)."""
        if dt_ns < 0:
            raise ValueError("time cannot go backwards")
        self._t += dt_ns

    def sleep_until(self, t_ns: int) -> None:
        if t_ns > self._t:
            self.sleeps += 1
            self._t = t_ns + self.sleep_overshoot_ns
