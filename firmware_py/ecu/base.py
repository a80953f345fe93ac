"""What every ECU application shares: receive health, the step contract, Status content.

Time (logical execution time, :mod:`firmware_py.comm.let`): a runner steps an ECU with
the frames of control cycle ``k`` at ``now_ns = t_k = k T`` (the cycle the frame's
``CycleIndex`` names, not its arrival time), so what an ECU computes depends on which
frames of a cycle it got, never on when; and with an empty ``rx`` at the instant it
gives a waiting cycle up (:meth:`Ecu.deadline_ns`). Frames without a cycle (``Status_*``,
undecodable ones) come at the runner's current time. A frame that arrives after its
give-up instant is dropped by the runner; the inputs an ECU gave up are its misses
(:meth:`Ecu.take_misses`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from firmware_py.comm.codec import Decoded, NodeState, SignalValue, get_database
from firmware_py.comm.freshness import MessageHealth
from firmware_py.signals import WheelSensors

Tx = tuple[str, dict[str, SignalValue]]  # (message name, physical signal values)
CYCLE_SIGNAL = "CycleIndex"


def cycle_index(d: Decoded) -> int | None:
    """The ``CycleIndex`` of a good frame (None for a frame without usable signals)."""
    v = d.signals.get(CYCLE_SIGNAL) if d.ok else None
    return None if v is None else int(v)


def wheel_sensors(s: Mapping[str, SignalValue]) -> WheelSensors:
    """``WheelSensor_x`` signals -> typed sensors (SI units)."""
    return WheelSensors(float(s["SprungAcc"]), float(s["UnsprungAcc"]), float(s["SuspDefl"]),
                        float(s["SuspDeflRate"]), float(s["SprungAccY"]))


class Ecu:
    """Base of the ECU applications: one :class:`MessageHealth` per received message.

    ``dbc_node``: the DBC node this ECU is (its TX allowlist and Status message);
    ``rx_messages``: the messages it monitors (default: the DBC's receive list).
    """

    def __init__(self, dbc_node: str, rx_messages: Iterable[str] | None = None) -> None:
        self.dbc_node = dbc_node
        names = get_database().rx_messages(dbc_node) if rx_messages is None else rx_messages
        self.health = {n: MessageHealth.for_message(n) for n in sorted(set(names))}
        self.state = NodeState.INIT
        self.cycles = 0  # control cycles computed since reset
        self.misses: list[tuple[int, str]] = []  # (cycle, message) given up, not yet taken

    @property
    def rx_messages(self) -> tuple[str, ...]:
        return tuple(self.health)

    def reset(self) -> None:
        """Back to power-on: no frames seen, controller state cleared."""
        for h in self.health.values():
            h.reset()
        self.state = NodeState.INIT
        self.cycles = 0
        self.misses = []

    def accept(self, d: Decoded, now_ns: int) -> bool:
        """Account ``d`` in its message health; False for a message this ECU ignores."""
        h = self.health.get(d.name)
        if h is None:
            return False
        h.update(d, now_ns)
        return True

    def step(self, rx: Sequence[Decoded], now_ns: int) -> list[Tx]:
        """Handle the frames received since the last step; the frames to send."""
        raise NotImplementedError

    # an ECU that gathers a cycle's inputs sets ``_open_ns`` (t_k of the cycle gathering,
    # None: none) and ``give_up_ns`` (its give-up delay after t_k, ns)
    _open_ns: int | None = None
    give_up_ns = 0

    @property
    def waiting(self) -> bool:
        """A cycle waits for more of its inputs (see :meth:`flush`)."""
        return self._open_ns is not None

    def deadline_ns(self) -> int | None:
        """The give-up instant of the cycle this ECU waits to complete (None: none); the
        runner steps it with ``rx = []`` at that instant."""
        return None if self._open_ns is None else self._open_ns + self.give_up_ns

    def flush(self, now_ns: int) -> list[Tx]:
        """Stop waiting: give the waiting cycle up now (what its give-up instant does)."""
        return []

    def take_misses(self) -> list[tuple[int, str]]:
        """The ``(cycle, message)`` inputs given up since the last call (and forget them)."""
        out, self.misses = self.misses, []
        return out

    def faults(self, now_ns: int) -> int:
        """``Status_<NODE>.Faults`` bits at ``now_ns``."""
        return 0

    def status(self, now_ns: int) -> dict[str, int]:
        """The ECU's part of ``Status_<NODE>``: ``State`` and ``Faults``."""
        return {"State": int(self.state), "Faults": self.faults(now_ns) & 0xFF,
                **self.status_extra()}

    def status_extra(self) -> dict[str, int]:
        """``Status_<NODE>`` signals of this ECU beyond State and Faults (none here)."""
        return {}

    def counters(self) -> dict[str, int]:
        """Event counts for the run statistics."""
        return {"cycles": self.cycles}
