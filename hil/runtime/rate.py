"""Periodic scheduling on absolute deadlines with lag accounting.

Deadlines are ``start + k * period`` (``next += period``), never "now + period", so
wake-up latency does not accumulate into drift. Each deadline that is served counts as
one cycle; its *lateness* is the time between the deadline and when it was served.

Policy when behind (documented, tested):

* lateness over ``late_tolerance_ns`` (default half a period) counts a *late cycle*;
* still behind after serving a deadline, but by fewer than ``max_lag_periods``
  periods: the following deadlines are already due and are served back to back
  (catch-up, nothing is lost - what a plant integrating fixed steps needs);
* behind by ``max_lag_periods`` or more: the missed deadlines are *skipped* (counted)
  and the schedule resumes at the first deadline after now, keeping its phase.
  ``max_lag_periods=None`` never skips.

:meth:`Rate.mark` returns how many deadlines were consumed (1 + skipped), so a caller
that must account for every period (the plant's simulated time) can do so.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from hil.runtime.clock import Clock


@dataclass
class RateStats:
    """Counts of a :class:`Rate` (times in ns)."""

    cycles: int = 0
    late_cycles: int = 0
    skipped_cycles: int = 0
    worst_lateness_ns: int = 0
    total_lateness_ns: int = 0

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = asdict(self)
        out["mean_lateness_us"] = (self.total_lateness_ns / self.cycles / 1e3
                                   if self.cycles else 0.0)
        return out


class Rate:
    """Absolute-deadline scheduler over an injected :class:`~hil.runtime.clock.Clock`."""

    def __init__(self, period_ns: int, clock: Clock, *, start_ns: int | None = None,
                 late_tolerance_ns: int | None = None,
                 max_lag_periods: int | None = 10) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be > 0 ns, got {period_ns}")
        if max_lag_periods is not None and max_lag_periods < 1:
            raise ValueError(f"max_lag_periods must be >= 1 or None, got {max_lag_periods}")
        self.period_ns = int(period_ns)
        self.clock = clock
        self.late_tolerance_ns = (self.period_ns // 2 if late_tolerance_ns is None
                                  else int(late_tolerance_ns))
        self.max_lag_periods = max_lag_periods
        self.next_ns = clock.now_ns() + self.period_ns if start_ns is None else int(start_ns)
        self.stats = RateStats()

    def remaining_ns(self, now_ns: int | None = None) -> int:
        """Time to the next deadline (negative when it is past)."""
        now = self.clock.now_ns() if now_ns is None else now_ns
        return self.next_ns - now

    def due(self, now_ns: int | None = None) -> bool:
        """Whether the next deadline has been reached."""
        return self.remaining_ns(now_ns) <= 0

    def mark(self, now_ns: int | None = None) -> int:
        """Serve the current deadline at ``now_ns`` (>= it); returns deadlines consumed.

        Returns 0 (and changes nothing) when called before the deadline.
        """
        now = self.clock.now_ns() if now_ns is None else now_ns
        lateness = now - self.next_ns
        if lateness < 0:
            return 0
        st = self.stats
        st.cycles += 1
        st.total_lateness_ns += lateness
        st.worst_lateness_ns = max(st.worst_lateness_ns, lateness)
        if lateness > self.late_tolerance_ns:
            st.late_cycles += 1
        self.next_ns += self.period_ns
        behind = now - self.next_ns
        if self.max_lag_periods is not None and behind >= self.max_lag_periods * self.period_ns:
            skipped = behind // self.period_ns + 1
            self.next_ns += skipped * self.period_ns
            st.skipped_cycles += skipped
            return 1 + skipped
        return 1

    def wait(self) -> int:
        """Sleep until the next deadline and serve it (see :meth:`mark`)."""
        self.clock.sleep_until(self.next_ns)
        return self.mark(self.clock.now_ns())
