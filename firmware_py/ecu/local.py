"""Local ECU of one corner: signal mapping, target/sensor pairing, local layer, safety gate.

Trigger: every ``WheelSensor_x`` frame. A good frame runs the local layer on this
cycle's ``CenterTargetsZ``, the one whose ``CycleIndex`` equals the sensor frame's.
When it is not there yet the sensor frame waits (``wait_ns``: that long in ECU time;
None: until the target, the next sensor frame or :meth:`LocalEcu.flush`, the lockstep
runner's wall-time timeout); then the latest target is used. After three waits in a row
that ended without the target, the timed wait is dropped (e.g. a center restart) until
a target arrives in time again.

Safety: :class:`~firmware_py.comm.safety.LocalSafetyGate` (stale/invalid target, stale
after 2 missed cycles, see :data:`TARGET_MISSED_CYCLES` ->
HOLD -> DECAY -> PASSIVE; the one magnitude and rate limiter, limits from the
calibration). A bad sensor frame is skipped while the sensor message is still valid;
once it is invalid (3 bad in a row, or stale) a PASSIVE zero-force command goes out.
Sends ``LocalReport_x`` then ``LocalCmd_x`` (report first: the center has it before the
plant can start the next cycle).
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import Calibration
from firmware_py.comm.codec import Decoded, DecodeStatus, Mode, NodeState, get_database
from firmware_py.comm.freshness import FreshnessConfig, MessageHealth
from firmware_py.comm.safety import LocalGateConfig, LocalSafetyGate
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.ecu.base import Ecu, Tx, cycle_index, wheel_sensors
from firmware_py.local_core import finite_signals
from firmware_py.signals import WHEELS
from fourwics_contract import CYCLE_MOD

TARGETS_Z = "CenterTargetsZ"
TARGETS_Y = "CenterTargetsY"
MAX_MISSES_IN_ROW = 3  # timed waits that ended without the target before waiting stops
# The targets go stale after 2 missed cycles (+ the jitter margin: 45 ms at 20 ms), not
# the default 3: the local runs on its sensor frames, so a stale target is seen at the
# next sensor cycle after the timeout. With 2 cycles that is the third cycle without a
# target, 40 ms after the first missing one (3 cycles would give 60 ms plus jitter: a
# killed center would miss the 60 ms safe-state target).
TARGET_MISSED_CYCLES = 2
STATUS_PERIOD_NS = get_database().spec("Status_LOCAL_FR").cycle_time_ns


class LocalEcu(Ecu):
    """The local ECU of ``wheel`` (FR, FL, RR, RL) with a ``4wics`` calibration."""

    def __init__(self, wheel: str, cal: Calibration, wait_ns: int | None = 0,
                 gate: LocalGateConfig | None = None) -> None:
        w = wheel.upper()
        if w not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels: {', '.join(WHEELS)}")
        if cal.kind != "4wics" or cal.locals is None:
            raise ValueError(f"a local needs a '4wics' calibration, got {cal.kind!r}")
        if wait_ns is not None and wait_ns < 0:
            raise ValueError(f"wait_ns must be >= 0 or None, got {wait_ns}")
        super().__init__(f"LOCAL_{w}")
        targets = FreshnessConfig(missed_cycles=TARGET_MISSED_CYCLES)
        for name in (TARGETS_Z, TARGETS_Y):
            self.health[name] = MessageHealth.for_message(name, targets)
        self.wheel = w
        self.index = WHEELS.index(w)
        self.wait_ns = wait_ns
        self.layer = LocalLayer(cal.locals[self.index])
        self.gate = LocalSafetyGate(gate or LocalGateConfig(
            force_limit_N=cal.limits.force_max_N,
            force_rate_limit_N_per_s=cal.limits.force_rate_max_N_s,
            nominal_cycle_ns=cal.control_period_ns))
        self.sensor_msg = f"WheelSensor_{w}"
        self.status_msg = f"WheelStatus_{w}"
        self.cmd_msg = f"LocalCmd_{w}"
        self.report_msg = f"LocalReport_{w}"
        self.trigger = self.sensor_msg
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.layer.reset()
        self.gate.reset()
        self._pending: Decoded | None = None  # good sensor frame waiting for its target
        self._pending_ns = 0
        self._last_cycle = -1
        self.misses_in_row = 0
        self.limited = False
        self.target_waits = 0
        self.target_wait_timeouts = 0
        self.passive_commands = 0
        self.bad_frames = 0  # frames the codec rejected (CRC, DLC, range, counter, MAC)
        self._bad_ns: int | None = None  # when the last one came

    # -- pairing -----------------------------------------------------------------------
    def _target_ready(self, sensor: Decoded) -> bool:
        last = self.health[TARGETS_Z].last_good
        return last is not None and cycle_index(last) == cycle_index(sensor)

    def _waiting(self) -> bool:
        return self.wait_ns is None or (self.wait_ns > 0
                                        and self.misses_in_row < MAX_MISSES_IN_ROW)

    def deadline_ns(self) -> int | None:
        """ECU time at which a waiting sensor frame runs without its target (None: none)."""
        if self._pending is None or self.wait_ns is None:
            return None
        return self._pending_ns + self.wait_ns

    @property
    def waiting(self) -> bool:
        """A sensor frame is waiting for its cycle's target."""
        return self._pending is not None

    def flush(self, now_ns: int) -> list[Tx]:
        """Stop waiting: run the waiting sensor frame with the latest target."""
        if self._pending is None:
            return []
        self.target_wait_timeouts += 1
        self.misses_in_row += 1
        sensor, self._pending = self._pending, None
        return self._run(sensor, now_ns)

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        for d in rx:
            if d.ok and not finite_signals(d.signals):
                # not from the codec (it cannot decode one); the law must never see it
                d = Decoded(d.name, d.frame_id, DecodeStatus.OUT_OF_RANGE)
            if not self.accept(d, now_ns):
                continue
            if not d.ok:
                self.bad_frames += 1
                self._bad_ns = now_ns
            if d.name == self.sensor_msg:
                if self._pending is not None:  # a new cycle before the old one's target
                    self.target_wait_timeouts += 1
                    tx += self._run(self._pending, now_ns)
                    self._pending = None
                if self._waiting() and d.ok and not self._target_ready(d):
                    self.target_waits += 1
                    self._pending, self._pending_ns = d, now_ns
                    continue
                tx += self._run(d, now_ns)
            elif (d.name == TARGETS_Z and d.ok and self._pending is not None
                  and self._target_ready(self._pending)):
                sensor, self._pending = self._pending, None
                self.misses_in_row = 0
                tx += self._run(sensor, now_ns)
        deadline = self.deadline_ns()
        if deadline is not None and now_ns >= deadline:
            tx += self.flush(now_ns)
        return tx

    # -- one control cycle ---------------------------------------------------------------
    def _run(self, sensor: Decoded, now_ns: int) -> list[Tx]:
        h = self.health
        cycle = cycle_index(sensor)
        if cycle is None:  # a bad frame: its cycle is the one after the last
            cycle = (self._last_cycle + 1) % CYCLE_MOD
        self._last_cycle = cycle
        if not sensor.ok:
            if h[self.sensor_msg].valid(now_ns):
                return []  # one bad frame: skip the cycle, the wheel holds the last command
            self.gate.update(False, False, 0.0, now_ns)
            self.passive_commands += 1
            self.state = NodeState.SAFE
            return [self._cmd(0.0, Mode.PASSIVE, 0, 0, cycle)]
        tz = h[TARGETS_Z]
        target_valid = tz.valid(now_ns)
        w = self.wheel
        # HOLD: an invalid target keeps the last good one (0 before the first)
        out = self.layer.update(LocalInputs(tz.value(f"AccZ_{w}"), h[TARGETS_Y].value(f"AccY_{w}"),
                                            wheel_sensors(sensor.signals)), now_ns)
        g = self.gate.update(target_valid, True, out.force_N, now_ns)
        self.cycles += 1
        self.limited = g.limited
        target_counter = tz.last_good.counter if tz.last_good is not None else 0
        rep = out.report
        self.state = NodeState.SAFE if g.mode is Mode.PASSIVE else NodeState.RUNNING
        return [(self.report_msg, {
            "TargetCounter": target_counter or 0,
            "ActualAccZ": rep.actual_acc_z_m_s2,
            "ActualAccY": rep.actual_acc_y_m_s2,
            "TrackingError": rep.tracking_error_m_s2,
            "CycleIndex": cycle,
        }), self._cmd(g.force_N, g.mode, sensor.counter or 0, target_counter or 0, cycle)]

    def _cmd(self, force_n: float, mode: Mode, sensor_counter: int, target_counter: int,
             cycle: int) -> Tx:
        return (self.cmd_msg, {"ForceCmd": force_n, "TargetCounter": target_counter,
                               "SensorCounter": sensor_counter, "Mode": int(mode),
                               "CycleIndex": cycle})

    def faults(self, now_ns: int) -> int:
        """Bit 0 target stale, 1 sensor stale, 2 wheel status stale, 3 force limited, 4 a
        bad frame received within the last Status period."""
        h = self.health
        bad = self._bad_ns is not None and now_ns - self._bad_ns <= STATUS_PERIOD_NS
        return (int(not h[TARGETS_Z].valid(now_ns)) | int(not h[self.sensor_msg].valid(now_ns)) << 1
                | int(not h[self.status_msg].valid(now_ns)) << 2 | int(self.limited) << 3
                | int(bad) << 4)

    def counters(self) -> dict[str, int]:
        return {"cycles": self.cycles, "target_waits": self.target_waits,
                "target_wait_timeouts": self.target_wait_timeouts,
                "passive_commands": self.passive_commands, "bad_frames": self.bad_frames}
