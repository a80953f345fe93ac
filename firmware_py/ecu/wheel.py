"""Wheel ECU: the actuator's command gate and the ``WheelStatus_x`` content.

Applies the last valid command (``LocalCmd_x`` or ``CentralCmd_x``, per the controller
configuration) through :class:`~firmware_py.comm.safety.WheelSafetyGate`: stale or
invalid, or Mode PASSIVE -> zero force. Every good command is answered at once with
``WheelStatus_x`` (CmdCounter = the command's AliveCounter, its CycleIndex, the applied
force, the fault bits). A step without frames re-checks staleness: the force drops to
zero the first time the command is stale (:meth:`WheelEcu.stale_at_ns` says when).
The actuator's own sensed events (bump stop, lift-off) come in via :attr:`event_faults`.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.comm.codec import Decoded, NodeState, WheelFault, get_database
from firmware_py.comm.safety import WheelSafetyGate
from firmware_py.ecu.base import Ecu, Tx, cycle_index
from firmware_py.ecu.table import transmitting_dbc_nodes
from firmware_py.signals import WHEELS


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
    passive: no command, zero force)."""

    def __init__(self, wheel: str, controller: str) -> None:
        w = wheel.upper()
        if w not in WHEELS:
            raise ValueError(f"unknown wheel {wheel!r}; wheels: {', '.join(WHEELS)}")
        self.cmd_msg = command_message(w, controller)
        super().__init__(f"WHEEL_{w}", (self.cmd_msg,) if self.cmd_msg else ())
        self.wheel = w
        self.gate = WheelSafetyGate()
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.gate.reset()
        self.force_N = 0.0  # applied force, N
        self.gate_faults = WheelFault(0)
        self.event_faults = WheelFault(0)  # set by the actuator's sensing (plant)
        self.applied = 0
        self.bad_commands = 0
        self.timeouts = 0
        self.state = NodeState.RUNNING

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        tx: list[Tx] = []
        for d in rx:
            if d.name != self.cmd_msg or not self.accept(d, now_ns):
                continue
            if not d.ok:
                self.bad_commands += 1
                continue
            g = self.gate.update(self.health[d.name], now_ns)
            self.gate_faults = g.faults
            self.force_N = g.force_N
            self.applied += 1
            tx.append((f"WheelStatus_{self.wheel}", {
                "CmdCounter": d.counter or 0, "AppliedForce": g.force_N,
                "Faults": int(g.faults | self.event_faults),
                "CycleIndex": cycle_index(d) or 0}))
        if self.cmd_msg is not None and self.force_N != 0.0:
            h = self.health[self.cmd_msg]
            if h.stale(now_ns):
                g = self.gate.update(h, now_ns)
                self.force_N = g.force_N
                self.gate_faults = g.faults
                self.timeouts += 1
        return tx

    def stale_at_ns(self) -> int | None:
        """The first time (ns) the current nonzero force's command is stale (None: no force)."""
        if self.cmd_msg is None or self.force_N == 0.0:
            return None
        h = self.health[self.cmd_msg]
        return None if h.last_good_ns is None else h.last_good_ns + h.timeout_ns + 1

    def faults(self, now_ns: int) -> int:
        return int(self.gate_faults)

    def counters(self) -> dict[str, int]:
        return {"applied": self.applied, "bad": self.bad_commands, "timeouts": self.timeouts}
