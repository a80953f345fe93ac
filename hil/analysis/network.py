"""What the timing analysis needs to know about a CAN network, from any DBC.

:class:`Network` loads a DBC with cantools (not the fourwics codec, which insists on
our E2E conventions) and keeps per message: frame id, 11/29-bit, length, CAN FD,
nominal period (``GenMsgCycleTime``; 0 or absent: not cyclic), its alive counter and
its CRC when the DBC names them. Bit rates: the database attribute ``Baudrate`` (the
nominal rate) and, for CAN FD, the first of :data:`DATA_BITRATE_ATTRIBUTES`.

Counters: ``AliveCounter`` in our DBC; in another DBC the one unsigned signal of 2 to
32 bits whose name matches :data:`COUNTER_NAME` (``AliveCounter``, ``RollingCounter``,
``MsgCntr``, ``Counter``, ``..._CNT``, ...). It counts modulo 2**bits.

CRCs: in our DBC (every message has ``CRC``, ``AliveCounter`` and an ``E2EDataID``
attribute) the fourwics E2E CRC is declared: CRC-8 SAE J1850 over the data ID (low,
high byte) and every payload byte but the CRC byte (the MAC bytes of CAN FD frames
included). In any other DBC an unsigned, byte-aligned 8-bit signal whose name matches
:data:`CRC_NAME` is a CRC candidate, and the algorithm is identified from the log
(:func:`identify_crc`): one of :data:`CRC_CANDIDATES` must match at least
``IDENTIFY_SHARE`` of the message's first frames, else its CRC is reported as not
identified and not checked. 16-bit CRCs (E2E profiles 4, 5, 7) are not checked.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm import e2e
from firmware_py.comm.plan import crc8_table

COUNTER_NAME = re.compile(
    r"(^|_)(alive|rolling|msg|message|seq|sequence|e2e)?_?(counter|cnt|cntr|ctr|alv)$",
    re.IGNORECASE)
CRC_NAME = re.compile(r"(^|_)(crc|crc8|checksum|chksum|chks|cs)$", re.IGNORECASE)
DATA_ID_ATTRIBUTE = "E2EDataID"
DATA_BITRATE_ATTRIBUTES = ("BaudrateCANFD", "DataBaudrate", "FDBaudrate", "BaudRateFD")
IDENTIFY_FRAMES = 32  # frames tried per candidate CRC algorithm
IDENTIFY_SHARE = 0.9  # share of them a candidate must match to be taken

FOURWICS_E2E = "fourwics E2E: CRC-8 SAE J1850 over data ID (low, high) + payload"


class NetworkError(ValueError):
    """A DBC that cannot be used; the message is one line."""


def _crc8(poly: int, init: int, xor_out: int) -> Callable[[bytes], int]:
    table = crc8_table(poly)

    def crc8(data: bytes) -> int:
        crc = init
        for b in data:
            crc = table[crc ^ b]
        return crc ^ xor_out

    return crc8


_J1850 = _crc8(0x1D, 0xFF, 0xFF)
_H2F = _crc8(0x2F, 0xFF, 0xFF)

# name -> (uses the data ID, CRC over the covered bytes)
CRC_CANDIDATES: dict[str, tuple[bool, Callable[[bytes], int]]] = {
    "CRC-8 SAE J1850 over data ID (low, high) + payload": (True, _J1850),
    "CRC-8 SAE J1850 over the payload": (False, _J1850),
    "CRC-8H2F (AUTOSAR) over the payload": (False, _H2F),
}


@dataclass(frozen=True)
class CrcCheck:
    """How to check the CRC byte of one message: ``crc(payload) == payload[byte_index]``."""

    algorithm: str
    byte_index: int
    length: int
    data_id: int | None
    declared: bool  # True: the DBC declares it; False: identified from the log

    def crc(self, payload: bytes) -> int:
        """The CRC of one frame (the byte at ``byte_index`` is not covered)."""
        if self.algorithm == FOURWICS_E2E:
            return e2e.e2e_crc(self.data_id or 0, payload, self.byte_index)
        uses_id, fn = CRC_CANDIDATES[self.algorithm]
        covered = payload[: self.byte_index] + payload[self.byte_index + 1 :]
        if uses_id:
            did = self.data_id or 0
            covered = bytes((did & 0xFF, (did >> 8) & 0xFF)) + covered
        return fn(covered)


@dataclass
class MessageDef:
    """One DBC message as the analysis sees it."""

    name: str
    frame_id: int
    is_extended: bool
    length: int
    is_fd: bool
    cycle_time_ms: float | None
    message: Any = field(repr=False)  # the cantools message
    counter: str | None = None
    counter_modulo: int = 16
    crc_signal: str | None = None
    crc: CrcCheck | None = None  # None: no CRC, or not identified (yet)
    crc_note: str | None = None  # why a named CRC is not checked

    @property
    def cycle_time_ns(self) -> int | None:
        """Nominal period in ns (None: not cyclic)."""
        return int(self.cycle_time_ms * 1e6) if self.cycle_time_ms else None

    def signal(self, name: str) -> Any:
        """The cantools signal ``name`` (KeyError if the message has none)."""
        for s in self.message.signals:
            if s.name == name:
                return s
        raise KeyError(f"{self.name} has no signal {name}")

    def has_signal(self, name: str) -> bool:
        """Whether the message has a signal ``name``."""
        return any(s.name == name for s in self.message.signals)


@dataclass
class Network:
    """The messages of one DBC, by (frame id, extended) and by name."""

    path: Path
    messages: dict[tuple[int, bool], MessageDef]
    bitrate_bps: int | None
    data_bitrate_bps: int | None
    fourwics: bool  # our DBC conventions (declared E2E, chains and slots apply)

    @property
    def by_name(self) -> dict[str, MessageDef]:
        """Messages by name."""
        return {m.name: m for m in self.messages.values()}

    @staticmethod
    def load(path: str | Path) -> Network:
        """Read a DBC (any cantools-readable database: .dbc, .arxml, .kcd, .sym).

        :raises NetworkError: missing, unreadable or without CAN messages.
        """
        import cantools

        p = Path(path)
        if not p.is_file():
            raise NetworkError(f"no such DBC file: {p}")
        try:
            db = cantools.database.load_file(str(p), strict=False)
        except Exception as exc:  # cantools raises parser-specific errors
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise NetworkError(f"{p} is not a readable CAN database "
                               f"({type(exc).__name__}{': ' + first if first else ''})") from exc
        if not hasattr(db, "messages") or not db.messages:
            raise NetworkError(f"{p} defines no CAN messages")
        dbc = getattr(db, "dbc", None)
        attrs = dbc.attributes if dbc is not None else {}
        fourwics = all(
            m.dbc is not None and DATA_ID_ATTRIBUTE in m.dbc.attributes
            and {"CRC", "AliveCounter"} <= {s.name for s in m.signals} for m in db.messages)
        messages: dict[tuple[int, bool], MessageDef] = {}
        for m in db.messages:
            md = _message_def(m, fourwics)
            messages[(md.frame_id, md.is_extended)] = md
        bitrate = _int_attr(attrs, ("Baudrate",))
        data_bitrate = _int_attr(attrs, DATA_BITRATE_ATTRIBUTES)
        return Network(p, messages, bitrate, data_bitrate, fourwics)


def _int_attr(attrs: dict[str, Any], names: tuple[str, ...]) -> int | None:
    for name in names:
        a = attrs.get(name)
        if a is not None:
            try:
                value = int(a.value)
            except (TypeError, ValueError):
                continue
            if value > 0:
                return value
    return None


def _message_def(m: Any, fourwics: bool) -> MessageDef:
    cycle = float(m.cycle_time) if m.cycle_time else None
    md = MessageDef(name=m.name, frame_id=int(m.frame_id),
                    is_extended=bool(m.is_extended_frame), length=int(m.length),
                    is_fd=bool(getattr(m, "is_fd", False)) or int(m.length) > 8,
                    cycle_time_ms=cycle, message=m)
    signals = {s.name: s for s in m.signals}
    if fourwics:
        counter = signals["AliveCounter"]
        md.counter, md.counter_modulo = counter.name, 1 << counter.length
        crc = signals["CRC"]
        md.crc_signal = crc.name
        data_id = int(m.dbc.attributes[DATA_ID_ATTRIBUTE].value)
        md.crc = CrcCheck(FOURWICS_E2E, crc.start // 8, md.length, data_id, True)
        return md
    counters = [s for s in m.signals if COUNTER_NAME.search(s.name) and not s.is_signed
                and 2 <= s.length <= 32 and not getattr(s, "multiplexer_ids", None)]
    if len(counters) == 1:
        md.counter, md.counter_modulo = counters[0].name, 1 << counters[0].length
    crcs = [s for s in m.signals if CRC_NAME.search(s.name)]
    if len(crcs) == 1:
        s = crcs[0]
        md.crc_signal = s.name
        if s.length != 8 or s.start % 8 or s.is_signed:
            md.crc_note = f"{s.name} is not an unsigned byte-aligned 8-bit CRC: not checked"
    return md


def identify_crc(md: MessageDef, data: np.ndarray, lengths: np.ndarray) -> CrcCheck | None:
    """Identify the CRC algorithm of ``md`` from its frames (``uint8[N, >=length]``).

    Sets ``md.crc`` (or ``md.crc_note``) and returns the check, None when no candidate
    of :data:`CRC_CANDIDATES` matches ``IDENTIFY_SHARE`` of the first frames.
    """
    if md.crc is not None or md.crc_signal is None or md.crc_note is not None:
        return md.crc
    sig = md.signal(md.crc_signal)
    index = sig.start // 8
    rows = data[lengths == md.length][:IDENTIFY_FRAMES, : md.length]
    if rows.shape[0] < 4:
        md.crc_note = f"{md.crc_signal}: too few frames to identify the CRC: not checked"
        return None
    attrs = md.message.dbc.attributes if md.message.dbc is not None else {}
    did_attr = attrs.get(DATA_ID_ATTRIBUTE)
    data_id = int(did_attr.value) if did_attr is not None else None
    best: tuple[float, str] | None = None
    for name, (uses_id, _fn) in CRC_CANDIDATES.items():
        if uses_id and data_id is None:
            continue
        check = CrcCheck(name, index, md.length, data_id, False)
        share = float(np.mean([check.crc(bytes(r)) == r[index] for r in rows]))
        if share >= IDENTIFY_SHARE and (best is None or share > best[0]):
            best = (share, name)
    if best is None:
        md.crc_note = (f"{md.crc_signal}: the CRC algorithm is not one of those supported "
                       "(CRC-8 SAE J1850 with or without data ID, CRC-8H2F): not checked")
        return None
    md.crc = CrcCheck(best[1], index, md.length, data_id, False)
    return md.crc
