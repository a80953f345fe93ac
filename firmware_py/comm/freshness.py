"""Receive-side freshness and health of CAN messages (pure, explicit time in ns).

Each monitored message has a :class:`MessageHealth`: it keeps the last good frame,
error counts and a ``valid`` flag. A message is *stale* when no good frame arrived for
``missed_cycles`` DBC cycle times (plus a jitter margin), and *invalid* when stale or
after ``max_consecutive_bad`` bad frames in a row (CRC, DLC, range, repeated counter,
MAC).

Good frames are those with :attr:`Decoded.ok` (status OK or SKIPPED). A SKIPPED frame
refreshes the message but counts a counter jump; a REPEATED frame carries no new data
and does not refresh it.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_py.comm.codec import CanDatabase, Decoded, DecodeStatus, get_database


@dataclass(frozen=True)
class FreshnessConfig:
    """Staleness rule shared by all monitored messages.

    ``missed_cycles``: stale after this many cycle times without a good frame.
    ``jitter_margin_cycles``: extra tolerance, in cycle times, for arrival jitter.
    ``max_consecutive_bad``: this many bad frames in a row make the message invalid.
    """

    missed_cycles: int = 3
    jitter_margin_cycles: float = 0.25
    max_consecutive_bad: int = 3

    def __post_init__(self) -> None:
        if self.missed_cycles < 1:
            raise ValueError(f"missed_cycles must be >= 1, got {self.missed_cycles}")
        if not 0.0 <= self.jitter_margin_cycles < 1.0:
            raise ValueError(
                f"jitter_margin_cycles must be in [0, 1), got {self.jitter_margin_cycles}"
            )
        if self.max_consecutive_bad < 1:
            raise ValueError(f"max_consecutive_bad must be >= 1, got {self.max_consecutive_bad}")

    def timeout_ns(self, cycle_time_ns: int) -> int:
        """Age (ns) of the last good frame beyond which a message is stale."""
        return round((self.missed_cycles + self.jitter_margin_cycles) * cycle_time_ns)


class MessageHealth:
    """Freshness, error counts and last good frame of one received message."""

    def __init__(self, name: str, cycle_time_ns: int, config: FreshnessConfig) -> None:
        if cycle_time_ns <= 0:
            raise ValueError(f"{name}: cycle time must be > 0 ns, got {cycle_time_ns}")
        self.name = name
        self.config = config
        self.cycle_time_ns = cycle_time_ns
        self.timeout_ns = config.timeout_ns(cycle_time_ns)
        self.reset()

    @classmethod
    def for_message(
        cls, name: str, config: FreshnessConfig | None = None, db: CanDatabase | None = None
    ) -> MessageHealth:
        """Health monitor of DBC message ``name`` using its ``GenMsgCycleTime``."""
        spec = (db or get_database()).spec(name)
        return cls(spec.name, spec.cycle_time_ns, config or FreshnessConfig())

    def reset(self) -> None:
        """Back to 'never received'."""
        self.last_good: Decoded | None = None
        self.last_good_ns: int | None = None
        self.last_status: DecodeStatus | None = None
        self.good_frames = 0
        self.crc_failures = 0
        self.dlc_errors = 0
        self.range_errors = 0
        self.mac_failures = 0  # MAC or freshness value did not verify
        self.counter_jumps = 0  # repeated or skipped counters
        self.lost_frames = 0  # sum of frames missing in skipped sequences
        self.consecutive_bad = 0

    def update(self, decoded: Decoded, now_ns: int) -> None:
        """Account one decoded frame of this message received at ``now_ns``."""
        status = decoded.status
        self.last_status = status
        if decoded.ok:
            self.last_good = decoded
            self.last_good_ns = now_ns
            self.good_frames += 1
            self.consecutive_bad = 0
            if status is DecodeStatus.SKIPPED:
                self.counter_jumps += 1
                self.lost_frames += decoded.lost
            return
        self.consecutive_bad += 1
        if status is DecodeStatus.BAD_CRC:
            self.crc_failures += 1
        elif status is DecodeStatus.BAD_DLC:
            self.dlc_errors += 1
        elif status is DecodeStatus.OUT_OF_RANGE:
            self.range_errors += 1
        elif status is DecodeStatus.REPEATED:
            self.counter_jumps += 1
        elif status is DecodeStatus.BAD_MAC:
            self.mac_failures += 1

    def age_ns(self, now_ns: int) -> int | None:
        """Time since the last good frame (None if never received)."""
        return None if self.last_good_ns is None else now_ns - self.last_good_ns

    def stale(self, now_ns: int) -> bool:
        """True when no good frame arrived within the timeout (or ever)."""
        age = self.age_ns(now_ns)
        return age is None or age > self.timeout_ns

    def valid(self, now_ns: int) -> bool:
        """Fresh and not in a run of ``max_consecutive_bad`` bad frames."""
        return not self.stale(now_ns) and self.consecutive_bad < self.config.max_consecutive_bad

    def value(self, signal: str, default: float = 0.0) -> float:
        """Signal of the last good frame (``default`` before the first one)."""
        if self.last_good is None:
            return default
        return float(self.last_good.signals[signal])
