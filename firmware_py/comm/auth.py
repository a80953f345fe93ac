"""The codec's MAC step: fill MACs on encode, check them on decode (SecOC over the DBC).

Called from :class:`~firmware_py.comm.codec.Encoder` and
:class:`~firmware_py.comm.codec.Decoder` when they are given a
:class:`~firmware_py.comm.secoc.KeyRing`; the MAC arithmetic is
:mod:`firmware_py.comm.secoc`. Which signal authenticates a frame to which receiver is
the DBC's: a signal with the ``SecOCReceiver`` attribute is a MAC (its length is the
truncation), and the receiver named there holds the key of the pair (message sender,
receiver). Every MAC signal is byte aligned; the authenticated payload is every byte but
the CRC byte and the MAC bytes. ``CycleCount`` signals (``BodyPreview``,
``WheelSensor_x``) teach a node's :class:`~firmware_py.comm.secoc.Freshness` the
current cycle; the FV of an authenticated frame is rebuilt from its ``CycleIndex``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.secoc import ACCEPT, Freshness, KeyRing, authenticated_data

RECEIVER_ATTRIBUTE = "SecOCReceiver"
CYCLE_COUNT_SIGNAL = "CycleCount"
CYCLE_INDEX_SIGNAL = "CycleIndex"


class MacSlot:
    """One MAC signal: who verifies it, where it sits (bytes), how long it is."""

    __slots__ = ("n_bytes", "offset", "receiver", "signal")

    def __init__(self, signal: str, receiver: str, offset: int, n_bytes: int) -> None:
        self.signal = signal
        self.receiver = receiver
        self.offset = offset
        self.n_bytes = n_bytes


class MessageAuth:
    """The MAC layout of one message (None for messages without MACs: see :func:`plan`)."""

    def __init__(self, spec: Any, slots: list[MacSlot], cycle_index: tuple[int, int]) -> None:
        self.name: str = spec.name
        self.sender: str = spec.senders[0]
        self.data_id: int = spec.data_id
        self.dlc: int = spec.dlc
        self.crc_index: int = spec.crc_byte_index
        self.slots = tuple(slots)
        skip = {self.crc_index}
        for s in slots:
            skip.update(range(s.offset, s.offset + s.n_bytes))
        self.skip = tuple(sorted(skip))
        self._ci_start, self._ci_bits = cycle_index

    def cycle_index(self, frame: bytes) -> int:
        """The frame's ``CycleIndex`` (little-endian signal, read from the bytes)."""
        return (int.from_bytes(frame, "little") >> self._ci_start) & ((1 << self._ci_bits) - 1)

    def window(self, slot: MacSlot) -> tuple[int, int]:
        """The receiver's acceptance window: a wheel ECU's command, else targets."""
        return ACCEPT["command" if slot.receiver.startswith("WHEEL_") else "targets"]


def _signal_attribute(signal: Any, name: str) -> str:
    attrs = signal.dbc.attributes if signal.dbc is not None else {}
    return str(attrs[name].value) if name in attrs else ""


def message_auth(spec: Any) -> MessageAuth | None:
    """The MAC layout of ``spec`` (a codec MessageSpec), None without MAC signals.

    Raises ValueError when the DBC breaks a rule the MAC step relies on.
    """
    slots = []
    for sig in spec.message.signals:
        receiver = _signal_attribute(sig, RECEIVER_ATTRIBUTE)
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
    ci = names.get(CYCLE_INDEX_SIGNAL)
    if ci is None or ci.byte_order != "little_endian":
        raise ValueError(f"DBC {spec.name}: an authenticated message needs a little-endian "
                         f"{CYCLE_INDEX_SIGNAL} (the freshness value's low bits)")
    return MessageAuth(spec, slots, (ci.start, ci.length))


_PLANS: dict[int, tuple[Any, dict[int, MessageAuth], frozenset[int]]] = {}


def database_auth(db: Any) -> tuple[dict[int, MessageAuth], frozenset[int]]:
    """The MAC layouts by frame id and the ids of ``CycleCount`` frames of a compiled
    DBC (computed once per database)."""
    got = _PLANS.get(id(db))
    if got is None or got[0] is not db:
        plans = {s.frame_id: p for s in db.messages if (p := message_auth(s)) is not None}
        counting = frozenset(s.frame_id for s in db.messages
                             if CYCLE_COUNT_SIGNAL in {g.name for g in s.signals})
        got = _PLANS[id(db)] = (db, plans, counting)
    return got[1], got[2]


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
        self.plans, self.counting = database_auth(db)
        self.verify: dict[int, tuple[MacSlot, ...]] = {}
        for frame_id, p in self.plans.items():
            checked = tuple(s for s in p.slots if s.receiver in mine)
            if keys is not None and checked:
                self.verify[frame_id] = checked
        self.mac_failures = 0  # frames this decoder rejected for their MAC or FV

    def protect(self, frame_id: int, data: bytes) -> bytes:
        """``data`` with its MAC bytes filled (zeros without a key) and the CRC redone."""
        p = self.plans.get(frame_id)
        if p is None:
            return data
        out = bytearray(data)
        fv = self.freshness.sender_fv(p.cycle_index(data))
        for s in p.slots:
            key = self.keys.get(p.sender, s.receiver) if self.keys is not None else None
            if key is None or fv is None:
                mac = bytes(s.n_bytes)
            else:
                mac = key.mac(authenticated_data(p.data_id, fv, data, p.skip), s.n_bytes)
            out[s.offset:s.offset + s.n_bytes] = mac
        frame = bytes(out)
        crc = e2e_crc(p.data_id, frame, p.crc_index)
        return frame[:p.crc_index] + bytes((crc,)) + frame[p.crc_index + 1:]

    def check(self, frame_id: int, data: bytes) -> bool | None:
        """False when a MAC this node verifies fails (or its FV is outside the window),
        True when all pass, None when there is nothing to judge (no MAC for this node,
        or a frame the codec rejects anyway: length or CRC)."""
        slots = self.verify.get(frame_id)
        if slots is None:
            return None
        p = self.plans[frame_id]
        if len(data) != p.dlc or e2e_crc(p.data_id, data, p.crc_index) != data[p.crc_index]:
            return None
        assert self.keys is not None
        ci = p.cycle_index(data)
        for s in slots:
            fv = self.freshness.receiver_fv(ci, p.window(s))
            key = self.keys.get(p.sender, s.receiver)
            if (fv is None or key is None or key.mac(authenticated_data(
                    p.data_id, fv, data, p.skip), s.n_bytes)
                    != data[s.offset:s.offset + s.n_bytes]):
                self.mac_failures += 1
                return False
        return True

    def observe(self, frame_id: int, signals: Any) -> None:
        """Learn the cycle count from a good (or a just encoded) ``CycleCount`` frame."""
        if frame_id in self.counting:
            self.freshness.observe(int(signals[CYCLE_COUNT_SIGNAL]))
