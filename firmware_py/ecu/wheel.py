"""Wheel ECU: the actuator's own command gate and the ``WheelStatus_x`` content.

Obeys ``LocalCmd_x`` or ``CentralCmd_x`` (per the controller configuration) through
:class:`~firmware_py.comm.safety.WheelGuard`, which is independent of the sender's gate:
a command must answer the wheel's latest own ``WheelSensor_x`` frame (its CycleIndex and
AliveCounter = the command's SensorCounter), else it is rejected; force, force rate and
the force its Mode allows (PASSIVE: zero) are clamped to the calibration's limits.
Frames the codec rejects (CRC, DLC, range, repeated counter, MAC) are counted; stale or
invalid command -> zero force.

The wheel ECU takes its own sensor state only from its own transmit path
(:meth:`WheelEcu.own_sensor`: the decoded ``WheelSensor_x`` it sent; the offline runner,
the plant node and the frame-level ECU hand it over as it goes out), so every command
is checked against the measurement it claims to answer. A frame with its own sensor ID
that comes from the bus is an attack (someone else sends under its ID): counted
(:attr:`WheelEcu.spoofed_sensors`, ``WheelStatus_x.SpoofedSensor``,
``Status_WHEEL_x.SpoofedSensors``), never used.

Every applied command is answered at once with ``WheelStatus_x``: CmdCounter = the
command's AliveCounter, its CycleIndex, the applied force, the fault bits latched since
the previous WheelStatus and the violation counters (mod 64). ``Status_WHEEL_x.Faults``
(:meth:`WheelEcu.faults`) holds the same bits, each for one Status period after its
event. A step without frames re-checks staleness (:meth:`WheelEcu.stale_at_ns` says when
the force drops). The actuator's own sensed events (bump stop, lift-off) come in via
:attr:`event_faults`.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.calibration import ForceLimits
from firmware_py.comm.codec import Decoded, DecodeStatus, NodeState, WheelFault, get_database
from firmware_py.comm.freshness import FreshnessConfig
from firmware_py.comm.safety import APPLIED, CLAMPED, WheelGuard
from firmware_py.ecu.base import Ecu, Tx, cycle_index
from firmware_py.ecu.table import transmitting_dbc_nodes
from firmware_py.signals import WHEELS

STATUS_PERIOD_NS = get_database().spec("Status_WHEEL_FR").cycle_time_ns
COUNT_MOD = 64  # WheelStatus violation counters are 6 bits
_BAD_STATUS = {DecodeStatus.BAD_CRC: WheelFault.CRC_ERROR,
               DecodeStatus.BAD_DLC: WheelFault.CRC_ERROR,
               DecodeStatus.OUT_OF_RANGE: WheelFault.CRC_ERROR,
               DecodeStatus.REPEATED: WheelFault.COUNTER_ERROR,
               DecodeStatus.BAD_MAC: WheelFault.MAC_ERROR}


def command_message(wheel: str, controller: str) -> str | None:
    """The command frame wheel ``wheel`` obeys in ``controller``'s configuration: the
    (non-Status) message it receives from a DBC node that transmits in that
    configuration (node table); None for passive."""
    db = get_database()
    own = f"WHEEL_{wheel}"
    senders = transmitting_dbc_nodes(controller) - {own}
    found = sorted(n for n in db.rx_messages(own) if not n.startswith("Status_")
                   and set(db.spec(n).senders) & senders)
    if len(found) > 1:
        raise ValueError(f"{own} receives several commands in {controller!r}: {found}")
    return found[0] if found else None


class WheelEcu(Ecu):
    """Wheel ``wheel`` (FR, FL, RR, RL) commanded by ``controller`` (4wics, centralized,
    passive: no command, zero force), with the actuator ``limits`` of the controller's
    calibration (required unless passive) and its control period ``period_ns``."""

    def __init__(self, wheel: str, controller: str, limits: ForceLimits | None = None,
                 period_ns: int | None = None) -> None:
        w = wheel.upper()
        if w not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels: {', '.join(WHEELS)}")
        self.cmd_msg = command_message(w, controller)
        self.sensor_msg = f"WheelSensor_{w}"
        super().__init__(f"WHEEL_{w}", (self.cmd_msg, self.sensor_msg) if self.cmd_msg
                         else (self.sensor_msg,))
        if self.cmd_msg is not None and limits is None:
            raise ValueError(f"WHEEL_{w} under {controller!r} needs the calibration's "
                             "actuator limits")
        self.wheel = w
        cfg = FreshnessConfig()
        period = period_ns or get_database().spec(self.sensor_msg).cycle_time_ns
        # passive: no command ever comes, the guard's limits are never used
        lim = limits or ForceLimits(1.0, 1.0)
        self.guard = WheelGuard(lim.force_max_N, lim.force_rate_max_N_s, period,
                                cfg.timeout_ns(period), cfg.max_consecutive_bad)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.guard.reset()
        self.gate_faults = WheelFault(0)  # COMMAND_TIMEOUT while the command is stale
        self.event_faults = WheelFault(0)  # set by the actuator's sensing (plant)
        self._latched = WheelFault(0)  # events since the last WheelStatus
        self._last_event_ns: dict[WheelFault, int] = {}  # for Status_WHEEL_x.Faults
        self.applied = 0
        self.bad_commands = 0  # frames the codec rejected
        self.mac_rejects = 0
        self.cmd_rejects = 0
        self.limited = 0
        self.timeouts = 0
        self.spoofed_sensors = 0  # bus frames with the wheel's own sensor ID
        self._spoofed = False  # one since the last WheelStatus
        self.state = NodeState.RUNNING

    @property
    def force_N(self) -> float:  # noqa: N802 - N, as the signal
        """The applied force (N)."""
        return self.guard.force_N

    def _event(self, bit: WheelFault, now_ns: int) -> None:
        self._latched |= bit
        self._last_event_ns[bit] = now_ns

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        g = self.guard
        for d in rx:
            if not self.accept(d, now_ns):
                continue
            if d.name == self.sensor_msg:  # its own ID from the bus: an attack
                self.spoofed_sensors += 1
                self._spoofed = True
                continue
            if not d.ok:
                self.bad_commands += 1
                g.bad_frame()
                if d.status is DecodeStatus.BAD_MAC:
                    self.mac_rejects += 1
                self._event(_BAD_STATUS.get(d.status, WheelFault.CRC_ERROR), now_ns)
                continue
            if d.status is DecodeStatus.SKIPPED:
                self._event(WheelFault.COUNTER_ERROR, now_ns)
            s = d.signals
            verdict, force = g.command(float(s["ForceCmd"]), int(s["Mode"]),
                                       int(s["CycleIndex"]), int(s["SensorCounter"]), now_ns)
            if verdict not in (APPLIED, CLAMPED):
                self.cmd_rejects += 1
                self._event(WheelFault.COMMAND_REJECTED, now_ns)
                continue
            if verdict == CLAMPED:
                self.limited += 1
                self._event(WheelFault.FORCE_SATURATED, now_ns)
            self.gate_faults = WheelFault(0)
            self.applied += 1
            tx.append((f"WheelStatus_{self.wheel}", {
                "CmdCounter": d.counter or 0, "AppliedForce": force,
                "Faults": int(self._latched | self.event_faults),
                "CycleIndex": cycle_index(d) or 0,
                "MacRejects": self.mac_rejects % COUNT_MOD,
                "CmdRejects": self.cmd_rejects % COUNT_MOD,
                "LimitedCmds": self.limited % COUNT_MOD,
                "SpoofedSensor": int(self._spoofed)}))
            self._latched = WheelFault(0)
            self._spoofed = False
        if self.cmd_msg is not None and g.tick(now_ns):
            self.gate_faults = WheelFault.COMMAND_TIMEOUT
            self.timeouts += 1
        return tx

    def own_sensor(self, d: Decoded, now_ns: int) -> list[Tx]:
        """The wheel's own ``WheelSensor_x`` as it goes out at ``now_ns`` (its transmit
        path, the only source of its sensor state); then a staleness check."""
        if d.name != self.sensor_msg:
            raise ValueError(f"{self.dbc_node}: {d.name} is not its own sensor frame")
        self.health[self.sensor_msg].update(d, now_ns)
        if d.ok:
            self.guard.sensor(int(d.signals["CycleIndex"]), d.counter or 0, now_ns)
        return self.step([], now_ns)

    def status_extra(self) -> dict[str, int]:
        return {"SpoofedSensors": self.spoofed_sensors % 256}

    def stale_at_ns(self) -> int | None:
        """The first time (ns) the current nonzero force's command is stale (None: no force)."""
        return self.guard.stale_at_ns()

    def faults(self, now_ns: int) -> int:
        """``Status_WHEEL_x.Faults``: the timeout while stale, and every event bit
        (CRC, counter, clamp, MAC, rejected) for one Status period after it happened."""
        bits = self.gate_faults
        for bit, t in self._last_event_ns.items():
            if now_ns - t <= STATUS_PERIOD_NS:
                bits |= bit
        return int(bits)

    def counters(self) -> dict[str, int]:
        return {"applied": self.applied, "bad": self.bad_commands, "timeouts": self.timeouts,
                "mac_rejected": self.mac_rejects, "rejected": self.cmd_rejects,
                "limited": self.limited, "spoofed_sensors": self.spoofed_sensors}
