"""The codec's MAC step: fill MACs on encode, check them on decode (SecOC over the DBC).

Called from :class:`~firmware_py.comm.codec.Encoder` and
:class:`~firmware_py.comm.codec.Decoder` when they are given a
:class:`~firmware_py.comm.secoc.KeyRing`; the MAC and freshness arithmetic is
:mod:`firmware_py.comm.secoc` (portable, shared with the MicroPython frame layer). Which
signal authenticates a frame to which receiver is the DBC's: a signal with the
``SecOCReceiver`` attribute is a MAC (its length is the truncation), and the receiver
named there holds the key of the pair (message sender, receiver). The message attribute
``SecOCFreshness`` names the node whose trip counter and cycle the frame's freshness
value carries (default: the sender). The FV's cycle is the frame's ``CycleCount``
(``WheelSensor_x``, ``BodyPreview``), else rebuilt from its ``CycleIndex``; a
``TripSync_<NODE>`` frame's FV is its ``TripCounter``. Every MAC signal is byte aligned;
the authenticated payload is every byte but the CRC byte and the MAC bytes.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.secoc import (
    ACCEPT,
    ANSWER,
    COUNT,
    SYNC,
    Authenticator,
    Freshness,
    KeyRing,
)

RECEIVER_ATTRIBUTE = "SecOCReceiver"
FRESHNESS_ATTRIBUTE = "SecOCFreshness"
CYCLE_COUNT_SIGNAL = "CycleCount"
CYCLE_INDEX_SIGNAL = "CycleIndex"
TRIP_SIGNAL = "TripCounter"


class MacSlot:
    """One MAC signal: who verifies it, where it sits (bytes), how long it is."""

    __slots__ = ("n_bytes", "offset", "receiver", "signal")

    def __init__(self, signal: str, receiver: str, offset: int, n_bytes: int) -> None:
        self.signal = signal
        self.receiver = receiver
        self.offset = offset
        self.n_bytes = n_bytes


def window(receiver: str) -> tuple[int, int]:
    """A receiver's acceptance window for an answering frame: a wheel ECU's command,
    else targets."""
    return ACCEPT["command" if receiver.startswith("WHEEL_") else "targets"]


class MessageAuth:
    """The MAC layout of one message (None for messages without MACs: see
    :func:`message_auth`); :attr:`entry` is its portable form (``secoc.A_*``)."""

    def __init__(self, spec: Any, slots: list[MacSlot], field: tuple[int, int], kind: int,
                 source: str) -> None:
        self.name: str = spec.name
        self.sender: str = spec.senders[0]
        self.data_id: int = spec.data_id
        self.dlc: int = spec.dlc
        self.crc_index: int = spec.crc_byte_index
        self.slots = tuple(slots)
        self.kind = kind
        self.source = source
        skip = {self.crc_index}
        for s in slots:
            skip.update(range(s.offset, s.offset + s.n_bytes))
        self.skip = tuple(sorted(skip))
        self.field = field
        self.entry: list[Any] = [
            self.sender, self.data_id, self.crc_index, self.dlc,
            [[s.receiver, s.offset, s.n_bytes, *window(s.receiver)] for s in slots],
            self.skip, field[0], field[1], source, kind]


def _attribute(obj: Any, name: str) -> str:
    attrs = obj.dbc.attributes if obj.dbc is not None else {}
    return str(attrs[name].value) if name in attrs else ""


def message_auth(spec: Any) -> MessageAuth | None:
    """The MAC layout of ``spec`` (a codec MessageSpec), None without MAC signals.

    Raises ValueError when the DBC breaks a rule the MAC step relies on.
    """
    slots = []
    for sig in spec.message.signals:
        receiver = _attribute(sig, RECEIVER_ATTRIBUTE)
        if not receiver:
            continue
        if (sig.start % 8 or sig.length % 8 or sig.byte_order != "little_endian"
                or sig.is_signed or sig.scale != 1 or sig.offset != 0):
            raise ValueError(f"DBC {spec.name}.{sig.name}: a MAC signal must be a byte-aligned "
                             "unsigned little-endian raw field")
        if receiver not in spec.receivers:
            raise ValueError(f"DBC {spec.name}.{sig.name}: MAC receiver {receiver} does not "
                             "receive the message")
        slots.append(MacSlot(sig.name, receiver, sig.start // 8, sig.length // 8))
    if not slots:
        return None
    names = {s.name: s for s in spec.message.signals}
    found = [(n, k) for n, k in ((TRIP_SIGNAL, SYNC), (CYCLE_COUNT_SIGNAL, COUNT),
                                 (CYCLE_INDEX_SIGNAL, ANSWER)) if n in names]
    if not found:
        raise ValueError(f"DBC {spec.name}: an authenticated message needs a "
                         f"{TRIP_SIGNAL}, {CYCLE_COUNT_SIGNAL} or {CYCLE_INDEX_SIGNAL} "
                         "(its freshness value)")
    name, kind = found[0]
    sig = names[name]
    if sig.byte_order != "little_endian" or sig.is_signed:
        raise ValueError(f"DBC {spec.name}.{name}: must be unsigned little-endian")
    source = _attribute(spec.message, FRESHNESS_ATTRIBUTE) or spec.senders[0]
    if kind == SYNC and source != spec.senders[0]:
        raise ValueError(f"DBC {spec.name}: a trip synchronisation is its sender's")
    return MessageAuth(spec, slots, (sig.start, sig.length), kind, source)


_PLANS: dict[int, tuple[Any, dict[int, MessageAuth]]] = {}


def database_auth(db: Any) -> dict[int, MessageAuth]:
    """The MAC layouts by frame id of a compiled DBC (computed once per database)."""
    got = _PLANS.get(id(db))
    if got is None or got[0] is not db:
        plans = {s.frame_id: p for s in db.messages if (p := message_auth(s)) is not None}
        got = _PLANS[id(db)] = (db, plans)
    return got[1]


def trip_sources(db: Any) -> tuple[str, ...]:
    """The freshness sources of the DBC (the senders of ``TripSync_<NODE>``)."""
    return tuple(sorted(p.sender for p in database_auth(db).values() if p.kind == SYNC))


def sync_message(source: str) -> str:
    """The trip synchronisation message of freshness source ``source``."""
    return f"TripSync_{source}"


class Auth:
    """The MAC step of one node's codec: its keys and its freshness manager.

    ``keys``: the pair keys the node holds (None: fill MAC bytes with zeros, judge no
    MAC: tools, the logger, a spoofer that knows the codec but not the key);
    ``nodes``: the DBC nodes whose MACs this decoder checks (default: every receiver the
    key ring holds a key for); ``freshness``: shared by the node's encoder and decoder.
    """

    def __init__(self, db: Any, keys: KeyRing | None = None, nodes: Iterable[str] = (),
                 freshness: Freshness | None = None) -> None:
        self.keys = keys
        self.freshness = freshness if freshness is not None else Freshness()
        mine = set(nodes) or ({r for _s, r in keys.pairs()} if keys is not None else set())
        self.plans = database_auth(db)
        self.auth = Authenticator({f: p.entry for f, p in self.plans.items()},
                                  None if keys is None else dict(keys.keys), tuple(mine),
                                  self.freshness)
        self.verify = self.auth.verify

    @property
    def mac_failures(self) -> int:
        """Frames this decoder rejected for their MAC or freshness value."""
        return self.auth.mac_failures

    def protect(self, frame_id: int, data: bytes) -> bytes:
        """``data`` with its MAC bytes filled and the CRC redone (FreshnessError when the
        node holds the key but has no freshness value to give)."""
        p = self.plans.get(frame_id)
        if p is None:
            return data
        frame = self.auth.protect(frame_id, data)  # a new bytearray: the CRC goes in place
        frame[p.crc_index] = e2e_crc(p.data_id, frame, p.crc_index)
        return bytes(frame)

    def check(self, frame_id: int, data: bytes) -> tuple[int, int] | bool | None:
        """The FV when every MAC this node verifies passes, False when one fails (or
        its FV is not fresh), None when there is nothing to judge (no MAC for this
        node, or a frame the codec rejects anyway: length or CRC)."""
        if frame_id not in self.verify:
            return None
        p = self.plans[frame_id]
        if len(data) != p.dlc or e2e_crc(p.data_id, data, p.crc_index) != data[p.crc_index]:
            return None
        fv = self.auth.check(frame_id, data)
        return False if fv is None else fv

    def accept(self, frame_id: int, fv: tuple[int, int]) -> None:
        """A frame that passed its MAC and the codec: its FV counts as accepted."""
        self.auth.accept(frame_id, fv)

    def observe(self, frame_id: int, signals: Any) -> None:
        """Own frames: learn the cycle count from a just encoded ``CycleCount`` frame."""
        p = self.plans.get(frame_id)
        if p is not None and p.kind == COUNT:
            self.freshness.observe(int(signals[CYCLE_COUNT_SIGNAL]))
