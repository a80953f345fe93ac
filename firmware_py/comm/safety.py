"""Safety gates between CAN health and actuator force (pure, explicit time in ns).

* :class:`LocalSafetyGate` (local controller, per corner). Call once per control cycle
  *after* the controller computed its force request from the last valid target (held by
  :class:`~firmware_py.comm.freshness.MessageHealth.last_good`) and current sensors:

  - sensor invalid -> PASSIVE, zero force immediately (no rate limit);
  - target invalid -> HOLD (request passes, the controller keeps the last target) for
    ``hold_time_ns``, then DECAY: the request is scaled by an envelope falling from 1
    to 0 over ``decay_time_ns`` (linear, or exponential with time constant
    ``decay_time_ns / 5``), then PASSIVE (zero) until the target is valid again;
  - otherwise ACTIVE. Output is clamped to ``force_limit_N`` and its change limited
    to ``force_rate_limit_N_per_s``.

* :class:`WheelSafetyGate` (wheel ECU): applies the last valid command; stale or invalid
  command (see :class:`~firmware_py.comm.freshness.FreshnessConfig`, 3 missed 20 ms
  cycles by default) or Mode PASSIVE -> zero force.

* :func:`missing_report_faults` (center): bit i set when LocalReport of wheel i
  (FR, FL, RR, RL) is missing; goes into ``Status_CENTER.Faults``.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

from firmware_py.comm.codec import DecodeStatus, Mode, WheelFault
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


@dataclass(frozen=True)
class WheelGateOutput:
    """Wheel ECU gate result: force to apply (N) and the CAN-side fault bits."""

    force_N: float  # noqa: N815
    passive: bool
    faults: WheelFault
    cmd_counter: int | None  # AliveCounter of the applied command (None if passive)


class WheelSafetyGate:
    """Zero force unless the command message is valid and not PASSIVE."""

    def __init__(self, force_signal: str = "ForceCmd") -> None:
        self.force_signal = force_signal
        self.reset()

    def reset(self) -> None:
        """No state beyond the command health; present for a uniform interface."""

    def update(self, command: MessageHealth, now_ns: int) -> WheelGateOutput:
        """Gate for the command health ``command`` (LocalCmd_x or CentralCmd_x) at ``now_ns``."""
        faults = WheelFault(0)
        if command.stale(now_ns):
            faults |= WheelFault.COMMAND_TIMEOUT
        status = command.last_status
        if status in (DecodeStatus.BAD_CRC, DecodeStatus.BAD_DLC):
            faults |= WheelFault.CRC_ERROR
        elif status in (DecodeStatus.REPEATED, DecodeStatus.SKIPPED):
            faults |= WheelFault.COUNTER_ERROR
        last = command.last_good
        if not command.valid(now_ns) or last is None or last.signals["Mode"] == Mode.PASSIVE:
            return WheelGateOutput(0.0, True, faults, None)
        return WheelGateOutput(float(last.signals[self.force_signal]), False, faults, last.counter)


def missing_report_faults(report_valid: Sequence[bool]) -> int:
    """Status_CENTER.Faults: bit i set when LocalReport of wheel i (FR, FL, RR, RL) is missing."""
    if len(report_valid) != 4:
        raise ValueError(f"need 4 report flags (FR, FL, RR, RL), got {len(report_valid)}")
    return sum(1 << i for i, ok in enumerate(report_valid) if not ok)


def center_report_faults(reports: Sequence[MessageHealth], now_ns: int) -> int:
    """:func:`missing_report_faults` from the LocalReport_FR..RL health objects."""
    return missing_report_faults([h.valid(now_ns) for h in reports])
