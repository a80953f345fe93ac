"""CAN load generator: valid DBC frames at a given rate, for logger and bus benchmarks.

Frames come from the codec (every DBC message in turn, AliveCounter rolling per
message, CRC valid, signal values mid-range): 16 frames per message are encoded up
front (one per counter value), then replayed. Scheduling is on absolute monotonic
deadlines in bursts: every ``burst_period_s`` the frames due since the start are sent
(``sent = floor(rate * elapsed)``), so a late burst catches up and the long-run rate is
exact. 9,000 frames/s is about a saturated 1 Mbit/s classic CAN bus (111 bits per
8-byte frame).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from firmware_py.comm import codec

SATURATED_1MBIT_FPS = 9000.0


@dataclass(frozen=True)
class LoadStats:
    """What the generator did. Rates in frames/s, times in s."""

    sent: int
    send_errors: int
    elapsed_s: float
    rate_fps: float
    target_fps: float
    bursts: int
    late_bursts: int  # bursts that started over one burst period late
    worst_lateness_s: float
    by_message: dict[str, int]

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


def frame_templates(names: Sequence[str] | None = None) -> list[tuple[str, list[can.Message]]]:
    """16 encoded frames (AliveCounter 0..15) of each DBC message in ``names`` (all: None)."""
    db = codec.get_database()
    specs = db.messages if names is None else tuple(db.spec(n) for n in names)
    out: list[tuple[str, list[can.Message]]] = []
    for spec in specs:
        base = codec.example_signals(spec.name, 0.5)
        frames = []
        for k in range(codec.COUNTER_MODULO):
            fid, data = codec.encode(spec.name, {**base, codec.COUNTER_SIGNAL: k}, db=db)
            frames.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                      is_fd=len(data) > 8, bitrate_switch=len(data) > 8))
        out.append((spec.name, frames))
    return out


class LoadGenerator:
    """Send frames of ``messages`` round-robin on ``bus`` at ``rate_fps``."""

    def __init__(self, bus: can.BusABC, rate_fps: float, *,
                 messages: Sequence[str] | None = None, burst_period_s: float = 0.001,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not rate_fps > 0:
            raise ValueError(f"rate must be > 0 frames/s, got {rate_fps}")
        if not burst_period_s > 0:
            raise ValueError(f"burst period must be > 0 s, got {burst_period_s}")
        self.bus = bus
        self.rate_fps = float(rate_fps)
        self.burst_period_s = float(burst_period_s)
        self.templates = frame_templates(messages)
        self._clock = clock
        self._sleep = sleep

    def run(self, duration_s: float | None = None, *, max_frames: int | None = None,
            should_stop: Callable[[], bool] | None = None) -> LoadStats:
        """Send until ``duration_s`` elapsed, ``max_frames`` sent or ``should_stop()``."""
        if duration_s is None and max_frames is None and should_stop is None:
            raise ValueError("give duration_s, max_frames or should_stop")
        total = None
        if duration_s is not None:
            if not duration_s > 0:
                raise ValueError(f"duration must be > 0 s, got {duration_s}")
            total = int(self.rate_fps * duration_s)
        if max_frames is not None:
            total = max_frames if total is None else min(total, max_frames)
        n_msg = len(self.templates)
        counts = [0] * n_msg
        sent = errors = bursts = late = 0
        worst = 0.0
        send = self.bus.send
        start = self._clock()
        next_t = start
        while total is None or sent < total:
            now = self._clock()
            lateness = now - next_t
            if lateness > self.burst_period_s:
                late += 1
            worst = max(worst, lateness)
            due = int(self.rate_fps * (now - start)) + 1
            if total is not None:
                due = min(due, total)
            while sent < due:
                m = sent % n_msg
                frame = self.templates[m][1][counts[m] % codec.COUNTER_MODULO]
                try:
                    send(frame)
                    counts[m] += 1
                except can.CanError:
                    errors += 1
                sent += 1
            bursts += 1
            if should_stop is not None and should_stop():
                break
            next_t += self.burst_period_s  # absolute deadlines: no drift
            delay = next_t - self._clock()
            if delay > 0:
                self._sleep(delay)
        elapsed = max(self._clock() - start, 1e-9)
        return LoadStats(
            sent=sent - errors, send_errors=errors, elapsed_s=elapsed,
            rate_fps=(sent - errors) / elapsed, target_fps=self.rate_fps, bursts=bursts,
            late_bursts=late, worst_lateness_s=worst,
            by_message={name: counts[i] for i, (name, _) in enumerate(self.templates)},
        )
