"""Safety gates between CAN health and actuator force (pure, explicit time in ns).

* :class:`LocalSafetyGate` (local controller, per corner). Call once per control cycle
  *after* the controller computed its force request from the last valid target (held by
  :class:`~firmware_py.comm.freshness.MessageHealth.last_good`) and current sensors:

  - sensor invalid -> PASSIVE, zero force immediately (no rate limit);
  - target invalid -> HOLD (request passes, the controller keeps the last target) for
    ``hold_time_ns``, then DECAY: the request is scaled by an envelope falling from 1
    to 0 over ``decay_time_ns`` (linear, or exponential with time constant
    ``decay_time_ns / 5``) and never past the last force (the decay is monotone: its
    magnitude never grows, its sign never changes), then PASSIVE (zero) until the target
    is valid again;
  - otherwise ACTIVE. Output is clamped to ``force_limit_N`` and its change limited
    to ``force_rate_limit_N_per_s``.

* :class:`WheelGuard` (wheel ECU, actuator side, independent of the local's gate):
  rejects commands that do not answer the wheel's latest sensor frame, clamps force,
  force rate and the force each Mode allows (PASSIVE: zero); stale or invalid command
  (see :class:`~firmware_py.comm.freshness.FreshnessConfig`, 3 missed 20 ms cycles by
  default) -> zero force.

* :func:`missing_report_faults` (center): bit i set when LocalReport of wheel i
  (FR, FL, RR, RL) is missing; goes into ``Status_CENTER.Faults``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional  # noqa: F401 - type comments of the portable WheelGuard

from firmware_py.comm.codec import Mode
from firmware_py.comm.freshness import MessageHealth
from firmware_py.local_core import GateCore

NS_PER_S = 1_000_000_000


class DecayShape(enum.Enum):
    """Shape of the DECAY envelope."""

    LINEAR = "linear"
    EXPONENTIAL = "exponential"


@dataclass(frozen=True)
class LocalGateConfig:
    """Local controller safety gate (times in ns, forces in N)."""

    hold_time_ns: int = 100_000_000  # keep the last target this long
    decay_time_ns: int = 200_000_000  # then fade to zero force over this time
    decay_shape: DecayShape = DecayShape.LINEAR
    force_limit_N: float = 5000.0  # noqa: N815 - |force| clamp, N
    force_rate_limit_N_per_s: float = 250_000.0  # noqa: N815 - |d force / dt| limit, N/s
    nominal_cycle_ns: int = 20_000_000  # dt assumed for the first cycle after reset

    def __post_init__(self) -> None:
        if self.hold_time_ns < 0 or self.decay_time_ns <= 0:
            raise ValueError("hold_time_ns must be >= 0 and decay_time_ns > 0")
        if not self.force_limit_N > 0 or not self.force_rate_limit_N_per_s > 0:
            raise ValueError("force_limit_N and force_rate_limit_N_per_s must be > 0")
        if self.nominal_cycle_ns <= 0:
            raise ValueError("nominal_cycle_ns must be > 0")


@dataclass(frozen=True)
class GateOutput:
    """Result of one gate cycle: mode to report (Mode signal), force to command (N)."""

    mode: Mode
    force_N: float  # noqa: N815
    limited: bool  # force or rate limit acted on the request


class LocalSafetyGate:
    """HOLD / DECAY / PASSIVE state machine plus force and rate limits of one corner
    (the portable :class:`~firmware_py.local_core.GateCore`, which the MicroPython build
    runs too, with typed config and output)."""

    def __init__(self, config: LocalGateConfig | None = None) -> None:
        self.config = cfg = config or LocalGateConfig()
        self.core = GateCore(cfg.hold_time_ns, cfg.decay_time_ns,
                             cfg.decay_shape is DecayShape.EXPONENTIAL, cfg.force_limit_N,
                             cfg.force_rate_limit_N_per_s, cfg.nominal_cycle_ns)

    def reset(self) -> None:
        """Back to ACTIVE with zero force and no history."""
        self.core.reset()

    @property
    def mode(self) -> Mode:
        return Mode(self.core.mode)

    @property
    def force_N(self) -> float:  # noqa: N802 - N, as the signal
        """The last commanded force (N): where the next rate limit starts."""
        return float(self.core.force_N)

    @force_N.setter
    def force_N(self, value: float) -> None:  # noqa: N802
        self.core.force_N = float(value)

    def update(
        self, target_valid: bool, sensor_valid: bool, force_request_N: float, now_ns: int
    ) -> GateOutput:
        """One control cycle at ``now_ns``; returns mode and gated force."""
        try:
            mode, force, limited = self.core.update(target_valid, sensor_valid,
                                                    force_request_N, now_ns)
        except ValueError as exc:
            raise ValueError(f"{exc}: {now_ns} < {self.core.last_ns} ns") from None
        return GateOutput(Mode(mode), force, limited)


# WheelGuard verdicts (portable: plain ints)
APPLIED = 0  # within the limits, applied as commanded
CLAMPED = 1  # applied, clamped to the limits (a violation, counted)
REJECTED = 2  # not applied, the force stays (a violation, counted)


class WheelGuard:
    """The wheel ECU's own command gate, independent of the local's (actuator side).

    Portable (no dataclasses, enums or typing at runtime). Limits (N, N/s) come from
    the calibration; times are the wheel ECU's ns. :meth:`sensor` records the wheel's
    own sensor frame as it goes out (its CycleIndex and AliveCounter); a command is

    * **rejected** (not applied, force unchanged) when it does not answer the latest
      sensor frame (its ``CycleIndex`` and ``SensorCounter``), answers a frame another
      command already answered, answers a sensor frame whose time is not after the last
      applied command's (a clock that stepped back) or carries a non-finite force: it
      acts on a state that is gone (a late, replayed or foreign command) or is garbage;
    * **clamped** (applied within the limits) when it asks more than the actuator may do:
      ``|F| <= force_max_N``; ``|F - F_applied| <= force_rate_max_N_s * dt``, ``dt`` the
      time between the sensor frames the two commands answer (the first command after a
      reset: ``nominal_cycle_ns``); the force its ``Mode`` allows: ACTIVE and HOLD the
      full range, DECAY between zero and the applied force (a decay never grows),
      PASSIVE zero (at once, not rate limited: zero is the safe state); the band of the
      rate limit first, then the Mode's, then ``|F| <= force_max_N`` last. A command that
      asks too much is still a fresh, authentic request, so the nearest safe force is
      applied rather than the stale one.

    :meth:`tick` drops the force to zero when no command was accepted for
    ``timeout_ns`` (stale) or ``max_bad`` bad frames came in a row (invalid).
    """

    def __init__(self, force_max_N, force_rate_max_N_s, nominal_cycle_ns, timeout_ns,
                 max_bad):
        # type: (float, float, int, int, int) -> None
        if not (force_max_N > 0 and force_rate_max_N_s > 0 and nominal_cycle_ns > 0
                and timeout_ns > 0 and max_bad > 0):
            raise ValueError("wheel limits, cycle, timeout and max_bad must be > 0")
        self.force_max_N = float(force_max_N)
        self.force_rate_max_N_s = float(force_rate_max_N_s)
        self.nominal_cycle_ns = int(nominal_cycle_ns)
        self.timeout_ns = int(timeout_ns)
        self.max_bad = int(max_bad)
        self.reset()

    def reset(self):
        # type: () -> None
        self.force_N = 0.0  # applied force, N
        self.sensor_index = None  # type: Optional[int]
        self.sensor_counter = None  # type: Optional[int]
        self.sensor_ns = 0  # when the latest own sensor frame went out
        self.answered = False  # the latest sensor frame has its command
        self.applied_sensor_ns = None  # type: Optional[int]
        self.accepted_ns = None  # type: Optional[int]
        self.bad_in_row = 0

    def sensor(self, cycle_index, counter, now_ns):
        # type: (int, int, int) -> None
        """The wheel's own sensor frame (CycleIndex, AliveCounter) went out at ``now_ns``."""
        self.sensor_index = int(cycle_index)
        self.sensor_counter = int(counter)
        self.sensor_ns = now_ns
        self.answered = False

    def bad_frame(self):
        # type: () -> None
        """A command frame the codec rejected (CRC, DLC, range, repeated, MAC)."""
        self.bad_in_row += 1

    def allowed(self, mode):
        # type: (int) -> tuple
        """The force band ``(low, high)`` N that ``mode`` allows now."""
        if mode == 3:  # PASSIVE
            return 0.0, 0.0
        if mode == 2:  # DECAY: towards zero only
            f = self.force_N
            return (f, 0.0) if f < 0 else (0.0, f)
        return -self.force_max_N, self.force_max_N

    def command(self, force_N, mode, cycle_index, sensor_counter, now_ns):
        # type: (float, int, int, int, int) -> tuple
        """Judge one authentic command; returns ``(verdict, applied force N)``."""
        self.bad_in_row = 0
        if (self.sensor_index is None or self.answered or cycle_index != self.sensor_index
                or sensor_counter != self.sensor_counter or not math.isfinite(force_N)):
            return REJECTED, self.force_N
        last = self.applied_sensor_ns
        if last is not None and self.sensor_ns <= last:
            # its time is not after the last applied one's (a clock that stepped back):
            # no rate limit can be computed from it
            return REJECTED, self.force_N
        lo, hi = self.allowed(mode)
        if mode == 3:
            force = 0.0
        else:
            dt_ns = self.nominal_cycle_ns if last is None else self.sensor_ns - last
            step = self.force_rate_max_N_s * dt_ns / NS_PER_S
            f0 = self.force_N
            force = min(max(force_N, f0 - step), f0 + step)  # the rate band
            force = min(max(force, lo), hi)  # then what the mode allows
            fmax = self.force_max_N
            force = min(max(force, -fmax), fmax)  # and the force limit last, whatever
        verdict = APPLIED if force == force_N else CLAMPED
        self.force_N = force
        self.answered = True
        self.applied_sensor_ns = self.sensor_ns
        self.accepted_ns = now_ns
        return verdict, force

    def stale_at_ns(self):
        # type: () -> Optional[int]
        """The first time (ns) the applied nonzero force's command is stale (None: none)."""
        if self.force_N == 0.0 or self.accepted_ns is None:
            return None
        return self.accepted_ns + self.timeout_ns + 1

    def tick(self, now_ns):
        # type: (int) -> bool
        """Zero force when the command is stale or invalid; True if it dropped now."""
        if self.force_N == 0.0:
            return False
        age = None if self.accepted_ns is None else now_ns - self.accepted_ns
        # a clock that stepped back makes the command's age unknown: stale too
        stale = age is None or age < 0 or age > self.timeout_ns
        if stale or self.bad_in_row >= self.max_bad:
            self.force_N = 0.0
            return True
        return False


def missing_report_faults(report_valid: Sequence[bool]) -> int:
    """Status_CENTER.Faults: bit i set when LocalReport of wheel i (FR, FL, RR, RL) is missing."""
    if len(report_valid) != 4:
        raise ValueError(f"need 4 report flags (FR, FL, RR, RL), got {len(report_valid)}")
    return sum(1 << i for i, ok in enumerate(report_valid) if not ok)


def center_report_faults(reports: Sequence[MessageHealth], now_ns: int) -> int:
    """:func:`missing_report_faults` from the LocalReport_FR..RL health objects."""
    return missing_report_faults([h.valid(now_ns) for h in reports])
