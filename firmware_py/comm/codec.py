"""The one CAN codec of fourwics: every frame is encoded and decoded here, from the DBC.

The schema is ``dbc/fourwics.dbc`` (loaded and compiled once per path, cached at module
level). Every message carries an 8-bit ``CRC`` and a 4-bit ``AliveCounter`` signal;
their bit positions come from the DBC, the E2E arithmetic from :mod:`firmware_py.comm.e2e`.

Frames are packed and unpacked by the compiled plan of :mod:`firmware_py.comm.plan`
(built from cantools' messages at load time, straight-line functions per message);
``get_database(engine="cantools")`` runs the same API on cantools' own encode/decode,
the reference the plan is tested against, byte for byte.

Sending::

    enc = Encoder(node="LOCAL_FR")           # own counters, TX allowlist of LOCAL_FR
    frame_id, data = enc.encode("LocalCmd_FR", {"ForceCmd": 120.0, "TargetCounter": 3,
                                                "SensorCounter": 7, "Mode": 0,
                                                "CycleIndex": 5})

Receiving (never raises; look at ``Decoded.status``)::

    dec = Decoder()                          # own per-message counter state
    d = dec.decode(frame_id, data)
    if d.ok: use(d.signals["ForceCmd"])

:func:`decode_strict` raises a :class:`CodecError` subclass instead, for tools.
"""

from __future__ import annotations

import enum
import functools
import importlib.resources
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database, Message

from firmware_py.comm import dbc_cache
from firmware_py.comm import plan as rt
from firmware_py.comm.auth import Auth
from firmware_py.comm.e2e import COUNTER_MODULO, e2e_crc
from firmware_py.comm.plan_build import (
    CODE,
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    DATA_ID_ATTRIBUTE,
    RANGE_TOLERANCE,
    CodecFunctions,
    MessagePlan,
    build_message,
)
from firmware_py.comm.secoc import COUNT, CYCLE_MAX, Freshness, FreshnessError, KeyRing

# package data of the ``dbc`` package (a real file in the source tree and in an installed wheel)
DBC_PATH: Path = Path(str(importlib.resources.files("dbc") / "fourwics.dbc"))
CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"
ENGINES = ("plan", "cantools")  # who packs the bits: the compiled plan, or cantools itself

SignalValue = float | int


# mutation testing (pyproject [tool.mutmut]) covers the decode verdicts only
# pragma: no mutate start
class Mode(enum.IntEnum):
    """``Mode`` signal of LocalCmd_x / CentralCmd_x (DBC value table)."""

    ACTIVE = 0
    HOLD = 1
    DECAY = 2
    PASSIVE = 3


class NodeState(enum.IntEnum):
    """``State`` signal of Status_<NODE> (DBC value table)."""

    INIT = 0
    READY = 1
    RUNNING = 2
    SAFE = 3
    FAULT = 4


class WheelFault(enum.IntFlag):
    """``Faults`` bits of WheelStatus_x (and Status_WHEEL_x)."""

    COMMAND_TIMEOUT = 0x01  # stale or invalid command: zero force
    CRC_ERROR = 0x02  # a command frame with a bad CRC, length or range
    COUNTER_ERROR = 0x04  # repeated or skipped alive counter
    FORCE_SATURATED = 0x08  # a command clamped by the wheel's limits
    BUMP_STOP = 0x10
    WHEEL_LIFT_OFF = 0x20
    MAC_ERROR = 0x40  # a command whose MAC (or freshness value) did not verify
    COMMAND_REJECTED = 0x80  # an authentic command the wheel's gate did not apply


class DecodeStatus(enum.Enum):
    """Outcome of decoding one frame, most severe first."""

    OK = "ok"
    UNKNOWN_ID = "unknown_id"  # frame id not in the DBC
    BAD_DLC = "bad_dlc"  # data length differs from the DBC length
    BAD_CRC = "bad_crc"  # E2E CRC mismatch: signals not trustworthy, not returned
    BAD_MAC = "bad_mac"  # CRC good, but a MAC this node verifies (or its FV) failed
    OUT_OF_RANGE = "out_of_range"  # CRC good but a physical value is outside [min, max]
    REPEATED = "repeated"  # same alive counter as the previous frame: no new data
    SKIPPED = "skipped"  # counter jumped: ``Decoded.lost`` frames were lost, data is new


_OK = DecodeStatus.OK
_CYCLE_COUNT = "CycleCount"
_SKIPPED = DecodeStatus.SKIPPED
_REPEATED = DecodeStatus.REPEATED


@dataclass(frozen=True)
class Decoded:
    """One decoded frame. ``signals`` is empty unless the CRC and DLC were good.

    ``signals`` holds physical values (float for scaled signals, int for counters, enums
    and bit fields); treat it as read-only. ``lost`` is the number of frames missing
    before this one (``status`` SKIPPED); ``out_of_range`` names the offending signals.
    """

    name: str
    frame_id: int
    status: DecodeStatus
    signals: Mapping[str, SignalValue] = field(default_factory=dict)
    counter: int | None = None
    lost: int = 0
    out_of_range: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """True when the data is authentic, in range and new (OK or SKIPPED)."""
        status = self.status  # identity tests: no Enum.__hash__ on this hot path
        return status is _OK or status is _SKIPPED


_new_object = object.__new__
_set_attribute = object.__setattr__


def _decoded(name: str, frame_id: int, status: DecodeStatus, signals: dict[str, SignalValue],
             counter: int, lost: int, out_of_range: tuple[str, ...]) -> Decoded:
    # Decoded(...) of a good frame without the frozen dataclass __init__ (one
    # object.__setattr__ per field, a third of a decode); equal in every respect
    d = _new_object(Decoded)
    _set_attribute(d, "__dict__", {"name": name, "frame_id": frame_id, "status": status,
                                   "signals": signals, "counter": counter, "lost": lost,
                                   "out_of_range": out_of_range})
    return d


class CodecError(ValueError):
    """Base of the typed errors of the strict API and of encoding."""


class FreshnessExhaustedError(CodecError):
    """No freshness value for a frame (trip unknown, a counter at its end): not sent."""


class UnknownMessageError(CodecError):
    """A message name or frame id that the DBC does not define."""


class BadDlcError(CodecError):
    """Frame length differs from the DBC message length."""


class BadCrcError(CodecError):
    """E2E CRC mismatch."""


class BadMacError(CodecError):
    """A MAC (SecOC authenticator) or its freshness value did not verify."""


class CounterError(CodecError):
    """Alive counter repeated or skipped."""


class SignalRangeError(CodecError):
    """A physical value outside the DBC [min, max] range (or NaN)."""


class SignalSetError(CodecError):
    """Missing or unknown signal names given to encode."""


class NotSenderError(CodecError):
    """The encoding node is not a DBC sender of the message (TX allowlist)."""


@dataclass(frozen=True)
class SignalSpec:
    """Physical description of one signal, from the DBC."""

    name: str
    minimum: float
    maximum: float
    scale: float
    unit: str
    length_bits: int
    is_signed: bool
    comment: str


@dataclass(frozen=True)
class MessageSpec:
    """Everything the codec needs about one message, derived once from the DBC."""

    name: str
    frame_id: int
    dlc: int
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    cycle_time_ms: int
    data_id: int
    crc_byte_index: int
    signals: tuple[SignalSpec, ...]
    # Signals the application provides (all but CRC and AliveCounter).
    app_signals: frozenset[str]
    comment: str
    message: Message = field(repr=False, compare=False)
    # the compiled plan of the message (firmware_py.comm.plan layout)
    plan: MessagePlan = field(repr=False, compare=False, default=())

    @property
    def cycle_time_ns(self) -> int:
        """Nominal transmission period in ns."""
        return self.cycle_time_ms * 1_000_000


class _Fast:
    """Hot-path functions of one message: its straight-line plan functions, with the
    codec's range policy (strict or saturating) for encoding."""

    __slots__ = ("spec", "decode", "encode", "plan")

    def __init__(self, spec: MessageSpec) -> None:
        sigs = spec.plan[rt.M_SIGNALS]

        def limit(index: int, value: float, strict: bool) -> float:
            # called for a value outside [min - tol, max + tol] only
            lo, hi = sigs[index][rt.S_MIN], sigs[index][rt.S_MAX]
            if strict or math.isnan(value):
                raise SignalRangeError(
                    f"{spec.name}.{sigs[index][rt.S_NAME]} = {value} outside [{lo}, {hi}]")
            return lo if value < lo else hi

        fns = CodecFunctions(spec.plan, limit)
        self.spec = spec
        self.plan = spec.plan
        self.decode = fns.decode
        self.encode = fns.encode


class CanDatabase:
    """The compiled DBC: message specs by name and by frame id.

    ``engine``: ``"plan"`` (default) packs frames with the compiled plan, ``"cantools"``
    with cantools' ``Message.encode``/``decode_simple`` (the reference; same bytes).
    """

    def __init__(self, db: Database, path: Path, engine: str = "plan") -> None:
        if engine not in ENGINES:
            raise ValueError(f"unknown codec engine {engine!r}; choose from {', '.join(ENGINES)}")
        self.db = db
        self.path = path
        self.engine = engine
        specs = [_build_spec(m) for m in db.messages]
        self.by_name: dict[str, MessageSpec] = {s.name: s for s in specs}
        self.by_id: dict[int, MessageSpec] = {s.frame_id: s for s in specs}
        self.nodes: tuple[str, ...] = tuple(n.name for n in db.nodes)
        baud = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
        self.bitrate_bps: int = int(baud.value) if baud is not None else 500_000
        # Hot-path tables: (spec, min/max per app signal) keyed by name.
        self._ranges: dict[str, tuple[tuple[str, float, float, float], ...]] = {
            s.name: tuple(
                (g.name, g.minimum, g.maximum, g.scale * RANGE_TOLERANCE)
                for g in s.signals
                if g.name not in (CRC_SIGNAL, COUNTER_SIGNAL)
            )
            for s in specs
        }
        # plan engine: the fast paths by message name and frame id, compiled at first use
        # (a process compiles the messages it sends or receives only); cantools: none
        self._fast: dict[str | int, _Fast] = {}

    def _fast_path(self, spec: MessageSpec) -> _Fast | None:
        """The compiled fast path of ``spec`` (None on the cantools engine)."""
        if self.engine != "plan":
            return None
        fast = self._fast[spec.name] = self._fast[spec.frame_id] = _Fast(spec)
        return fast

    def warm(self, messages: Iterable[str | int]) -> None:
        """Compile the fast paths of ``messages`` now: a node calls this at start-up, so
        no frame of its first control cycle waits for a compilation (milliseconds)."""
        for m in messages:
            if m not in self._fast:
                self._fast_path(self.spec(m))

    def spec(self, message: str | int) -> MessageSpec:
        """The spec of a message given by name or frame id (UnknownMessageError if absent)."""
        found = self.by_id.get(message) if isinstance(message, int) else self.by_name.get(message)
        if found is None:
            shown = f"0x{message:03X}" if isinstance(message, int) else repr(message)
            raise UnknownMessageError(f"message {shown} is not in {self.path.name}")
        return found

    @property
    def messages(self) -> tuple[MessageSpec, ...]:
        """All messages sorted by frame id."""
        return tuple(sorted(self.by_id.values(), key=lambda s: s.frame_id))

    def tx_allowlist(self, node: str) -> frozenset[str]:
        """Names of the messages ``node`` may send (it is a DBC sender of them)."""
        self._check_node(node)
        return frozenset(s.name for s in self.by_name.values() if node in s.senders)

    def rx_messages(self, node: str) -> frozenset[str]:
        """Names of the messages the DBC lists ``node`` as receiver of."""
        self._check_node(node)
        return frozenset(s.name for s in self.by_name.values() if node in s.receivers)

    def can_filters(self, node: str) -> list[dict[str, int]]:
        """python-can ``can_filters`` accepting exactly the frames ``node`` receives."""
        return self.filters_for(self.rx_messages(node))

    def filters_for(self, messages: Iterable[str]) -> list[dict[str, int]]:
        """python-can ``can_filters`` accepting exactly ``messages`` (standard 11-bit ids);
        the one receive-filter builder (kernel-side on socketcan)."""
        return [{"can_id": self.spec(n).frame_id, "can_mask": 0x7FF, "extended": False}
                for n in sorted(set(messages))]

    def _check_node(self, node: str) -> None:
        if node not in self.nodes:
            raise ValueError(f"unknown node {node!r}; DBC nodes: {', '.join(self.nodes)}")

    def ranges(self, name: str) -> tuple[tuple[str, float, float, float], ...]:
        """(signal, min, max, tolerance) for the application signals of ``name``."""
        return self._ranges[name]


def _build_spec(m: Message) -> MessageSpec:
    names = [s.name for s in m.signals]
    if CRC_SIGNAL not in names or COUNTER_SIGNAL not in names:
        raise ValueError(f"DBC message {m.name} lacks {CRC_SIGNAL} or {COUNTER_SIGNAL} signal")
    crc = m.get_signal_by_name(CRC_SIGNAL)
    if crc.length != 8 or crc.start % 8 != 0 or crc.is_signed:
        raise ValueError(f"DBC message {m.name}: CRC must be an unsigned byte-aligned 8-bit signal")
    # Little endian byte-aligned: start bit / 8 is the byte; big endian (Motorola) too.
    crc_byte_index = crc.start // 8
    counter = m.get_signal_by_name(COUNTER_SIGNAL)
    if counter.length != 4:
        raise ValueError(f"DBC message {m.name}: AliveCounter must be 4 bits")
    attrs = m.dbc.attributes if m.dbc is not None else {}
    if DATA_ID_ATTRIBUTE not in attrs:
        raise ValueError(f"DBC message {m.name} lacks the {DATA_ID_ATTRIBUTE} attribute")
    if m.cycle_time is None:
        raise ValueError(f"DBC message {m.name} lacks {CYCLE_TIME_ATTRIBUTE}")
    signals = []
    for s in m.signals:
        raw_min = -(1 << (s.length - 1)) if s.is_signed else 0
        raw_max = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        lo = float(s.minimum) if s.minimum is not None else raw_min * s.scale + s.offset
        hi = float(s.maximum) if s.maximum is not None else raw_max * s.scale + s.offset
        signals.append(
            SignalSpec(
                name=s.name,
                minimum=lo,
                maximum=hi,
                scale=float(s.scale),
                unit=s.unit or "",
                length_bits=s.length,
                is_signed=s.is_signed,
                comment=str(s.comment or ""),
            )
        )
    return MessageSpec(
        name=m.name,
        frame_id=m.frame_id,
        dlc=m.length,
        senders=tuple(m.senders),
        receivers=tuple(sorted(m.receivers)),
        cycle_time_ms=int(m.cycle_time),
        data_id=int(attrs[DATA_ID_ATTRIBUTE].value),
        crc_byte_index=crc_byte_index,
        signals=tuple(signals),
        app_signals=frozenset(n for n in names if n not in (CRC_SIGNAL, COUNTER_SIGNAL)),
        comment=str(m.comment or ""),
        message=m,
        plan=build_message(m, tolerance=RANGE_TOLERANCE),
    )


@functools.lru_cache(maxsize=8)
def _load(path: Path, engine: str = "plan") -> CanDatabase:
    # the package data may be inside a zip archive (a firmware bundle): read it from there
    packed = path == DBC_PATH and not path.is_file()
    raw = ((importlib.resources.files("dbc") / DBC_PATH.name).read_bytes() if packed
           else path.read_bytes())
    key = dbc_cache.entry_key(raw, cantools.__version__)
    hit = dbc_cache.load(key)
    if hit is not None:  # parsed and compiled by an earlier process (same DBC bytes)
        db, code = hit
        CODE.update(code)
    elif packed:
        db = cantools.database.load_string(raw.decode(), database_format="dbc", strict=True)
    else:
        db = cantools.database.load_file(str(path), strict=True)
    if not isinstance(db, Database):
        raise ValueError(f"{path} is not a CAN database")
    database = CanDatabase(db, path, engine)
    if hit is None and engine == "plan":
        try:  # every message compiled now, for the entry
            database.warm(s.frame_id for s in database.messages)
        except Exception:  # noqa: BLE001 - no entry; the error shows where the message is used
            return database
        dbc_cache.store(key, db, dict(CODE))
    return database


def get_database(path: str | Path | None = None, *, engine: str = "plan") -> CanDatabase:
    """The compiled DBC (``dbc/fourwics.dbc`` by default), loaded once per path and
    engine (see :class:`CanDatabase`)."""
    return _load(Path(path).resolve() if path is not None else DBC_PATH, engine)


# pragma: no mutate end


def counter_status(delta: int | None) -> str:
    """The E2E counter vocabulary (:class:`DecodeStatus` values) for a counter increment:
    None (first frame) ``"first"``, 0 ``"repeated"``, 1 ``"ok"``, more ``"skipped"``."""
    if delta is None:
        return "first"
    if delta == 0:
        return DecodeStatus.REPEATED.value
    return DecodeStatus.OK.value if delta == 1 else DecodeStatus.SKIPPED.value


# pragma: no mutate start
class TxCounters:
    """Alive counter state of one sender: the next counter value per message name."""

    def __init__(self) -> None:
        self._next: dict[str, int] = {}

    def reset(self) -> None:
        """Restart every message at counter 0."""
        self._next.clear()

    def peek(self, name: str) -> int:
        """The counter the next frame of ``name`` will carry."""
        return self._next.get(name, 0)

    def rewind(self, name: str, counter: int) -> None:
        """``name``'s next frame carries ``counter`` again (a frame that was not sent)."""
        self._next[name] = counter

    def advance(self, name: str) -> None:
        """Count one transmitted frame of ``name``."""
        self._next[name] = (self._next.get(name, 0) + 1) % COUNTER_MODULO  # next_counter


# pragma: no mutate end


class RxCounters:
    """Alive counter state of one receiver: the last authentic counter per frame id."""

    def __init__(self) -> None:
        self._last: dict[int, int] = {}

    def reset(self) -> None:
        """Forget all counters (the next frame of every message is accepted as first)."""
        self._last.clear()

    def last(self, frame_id: int) -> int | None:
        """Last counter seen for ``frame_id`` (None before the first good frame)."""
        return self._last.get(frame_id)

    def check(self, frame_id: int, counter: int) -> int | None:
        """Record ``counter`` and return the increment mod 16 (None for the first frame)."""
        last = self._last.get(frame_id)
        self._last[frame_id] = counter
        return None if last is None else (counter - last) % COUNTER_MODULO


# pragma: no mutate start
def encode(
    message: str | int,
    signals: Mapping[str, SignalValue],
    counters: TxCounters | None = None,
    *,
    node: str | None = None,
    strict: bool = True,
    db: CanDatabase | None = None,
) -> tuple[int, bytes]:
    """Encode one frame: returns ``(frame_id, data)`` with AliveCounter and CRC filled in.

    ``signals`` gives every application signal in physical units (not CRC). With
    ``counters`` the AliveCounter comes from (and advances) that state and must not be
    in ``signals``; without it ``signals`` must give ``AliveCounter`` explicitly.
    ``node``: raise :class:`NotSenderError` unless it is a DBC sender of the message.
    ``strict``: out-of-range values raise :class:`SignalRangeError`; otherwise they are
    saturated to the DBC [min, max]. NaN always raises. Raises :class:`CodecError`
    subclasses (ValueError) on misuse; never returns a partly filled frame.
    """
    return _encode(db if db is not None else get_database(), message, signals, counters,
                   node, strict)


def _encode(database: CanDatabase, message: str | int, signals: Mapping[str, SignalValue],
            counters: TxCounters | None, node: str | None, strict: bool) -> tuple[int, bytes]:
    fast = database._fast.get(message)
    if fast is None:
        spec = database.spec(message)
        fast = database._fast_path(spec)
    else:
        spec = fast.spec
    if node is not None and node not in spec.senders:
        raise NotSenderError(
            f"node {node} may not send {spec.name} (DBC sender: {', '.join(spec.senders)})"
        )
    given = signals.keys()
    if counters is not None:
        if COUNTER_SIGNAL in given:
            raise SignalSetError(f"{spec.name}: AliveCounter is filled from TxCounters")
        counter = counters.peek(spec.name)
    else:
        if COUNTER_SIGNAL not in given:
            raise SignalSetError(f"{spec.name}: give AliveCounter or pass TxCounters")
        counter = int(signals[COUNTER_SIGNAL])
        if not 0 <= counter < COUNTER_MODULO:
            raise SignalRangeError(f"{spec.name}: AliveCounter {counter} not in 0..15")
    app = spec.app_signals
    if fast is not None and counters is not None and len(given) == len(app):
        # same size: the signal set is right unless a name is missing, which the fast
        # path reads (KeyError) before it checks any value
        try:
            data = fast.encode(signals, counter, strict)
        except KeyError:
            if set(given) != app:
                raise _signal_set_error(spec, given, app) from None
            raise
    elif (given != app) if counters is not None else (given - {COUNTER_SIGNAL} != app):
        raise _signal_set_error(spec, given, app)
    elif fast is not None:
        data = fast.encode(signals, counter, strict)
    else:
        data = _encode_reference(spec, database, signals, counter, strict)
    if counters is not None:
        counters.advance(spec.name)
    return spec.frame_id, data


def _signal_set_error(spec: MessageSpec, given: Iterable[str], app: frozenset[str]
                      ) -> SignalSetError:
    names = set(given)
    missing = sorted(app - names)
    unknown = sorted(names - app - {COUNTER_SIGNAL})
    return SignalSetError(f"{spec.name}: missing signals {missing}, unknown signals {unknown}")


def _encode_reference(spec: MessageSpec, database: CanDatabase,
                      signals: Mapping[str, SignalValue], counter: int, strict: bool) -> bytes:
    # the cantools engine: what the plan is checked against
    values: dict[str, SignalValue] = {CRC_SIGNAL: 0, COUNTER_SIGNAL: counter}
    for sig, lo, hi, tol in database.ranges(spec.name):
        value = signals[sig]
        if not lo - tol <= value <= hi + tol:
            if strict or math.isnan(value):
                raise SignalRangeError(f"{spec.name}.{sig} = {value} outside [{lo}, {hi}]")
            value = lo if value < lo else hi
        values[sig] = value
    raw = spec.message.encode(values, scaling=True, padding=False, strict=False)
    index = spec.crc_byte_index
    crc = e2e_crc(spec.data_id, raw, index)
    return raw[:index] + bytes((crc,)) + raw[index + 1 :]


# pragma: no mutate end


def _decode_signals(msg: Message, data: bytes) -> dict[str, SignalValue]:
    # decode_simple skips container handling (cantools >= 39); same result, faster.
    return msg.decode_simple(data, decode_choices=False)  # type: ignore[return-value]


def decode(
    frame_id: int,
    data: bytes | bytearray,
    rx: RxCounters | None = None,
    *,
    db: CanDatabase | None = None,
) -> Decoded:
    """Decode one received frame; never raises for bad input (see ``Decoded.status``).

    Checks in order: known id, DLC, CRC, physical ranges, then (with ``rx``) the alive
    counter sequence. ``rx`` is only updated by frames whose CRC is good.
    """
    return _decode(db if db is not None else get_database(), frame_id, data, rx)


def _decode(database: CanDatabase, frame_id: int, data: bytes | bytearray,
            rx: RxCounters | None) -> Decoded:
    c = database._fast.get(frame_id)
    if c is None:
        found = database.by_id.get(frame_id)
        if found is None:
            return Decoded("", frame_id, DecodeStatus.UNKNOWN_ID)
        spec = found
        c = database._fast_path(spec)
    else:
        spec = c.spec
    if len(data) != spec.dlc:
        return Decoded(spec.name, frame_id, DecodeStatus.BAD_DLC)
    if c is not None:
        try:
            got = c.decode(data)
        except Exception:  # defensive: never raise into a control loop
            return Decoded(spec.name, frame_id, DecodeStatus.BAD_DLC)
        if got is None:
            return Decoded(spec.name, frame_id, DecodeStatus.BAD_CRC)
        signals, n_bad = got
        counter = signals[COUNTER_SIGNAL]
        bad = rt.out_of_range(c.plan, list(signals.values())) if n_bad else []
    else:
        data = bytes(data)
        if e2e_crc(spec.data_id, data, spec.crc_byte_index) != data[spec.crc_byte_index]:
            return Decoded(spec.name, frame_id, DecodeStatus.BAD_CRC)
        try:
            signals = _decode_signals(spec.message, data)
        except Exception:  # defensive: never raise into a control loop
            return Decoded(spec.name, frame_id, DecodeStatus.BAD_DLC)
        counter = int(signals[COUNTER_SIGNAL])
        bad = [sig for sig, lo, hi, tol in database.ranges(spec.name)
               if not lo - tol <= signals[sig] <= hi + tol]
    if rx is None:
        delta = None
    else:  # rx.check(frame_id, counter), inlined: one call less per frame
        last = rx._last.get(frame_id)
        rx._last[frame_id] = counter
        delta = None if last is None else (counter - last) % COUNTER_MODULO
    # counter_status(delta) as a status, without the Enum lookup by value
    lost = 0
    if delta is None or delta == 1:
        status = _OK
    elif delta == 0:
        status = _REPEATED
    else:
        status, lost = _SKIPPED, delta - 1
    if bad:
        return _decoded(spec.name, frame_id, DecodeStatus.OUT_OF_RANGE, signals, counter, lost,
                        tuple(bad))
    return _decoded(spec.name, frame_id, status, signals, counter, lost, ())


_STRICT_ERRORS: dict[DecodeStatus, type[CodecError]] = {
    DecodeStatus.UNKNOWN_ID: UnknownMessageError,
    DecodeStatus.BAD_DLC: BadDlcError,
    DecodeStatus.BAD_CRC: BadCrcError,
    DecodeStatus.BAD_MAC: BadMacError,
    DecodeStatus.OUT_OF_RANGE: SignalRangeError,
    DecodeStatus.REPEATED: CounterError,
    DecodeStatus.SKIPPED: CounterError,
}


def decode_strict(
    frame_id: int,
    data: bytes | bytearray,
    rx: RxCounters | None = None,
    *,
    db: CanDatabase | None = None,
) -> Decoded:
    """Like :func:`decode` but raise the matching :class:`CodecError` unless status is OK."""
    result = decode(frame_id, data, rx, db=db)
    if result.status is not DecodeStatus.OK:
        detail = f" ({', '.join(result.out_of_range)})" if result.out_of_range else ""
        if result.status is DecodeStatus.SKIPPED:
            detail = f" ({result.lost} lost)"
        raise _STRICT_ERRORS[result.status](
            f"frame 0x{frame_id:03X} {result.name or '?'}: {result.status.value}{detail}"
        )
    return result


# pragma: no mutate start
class Encoder:
    """Sender-side codec state of one node: its alive counters and TX allowlist.

    ``keys``: the node's pair keys (:class:`~firmware_py.comm.secoc.KeyRing`); MAC
    signals are then filled (zeros without keys), see :mod:`firmware_py.comm.auth`.
    ``freshness``: the node's freshness manager, shared with its :class:`Decoder`.
    """

    def __init__(self, node: str | None = None, *, db: CanDatabase | None = None,
                 keys: KeyRing | None = None, freshness: Freshness | None = None) -> None:
        self.db = db if db is not None else get_database()
        self.node = node
        self.counters = TxCounters()
        if node is not None:
            self.db.tx_allowlist(node)  # validates the node name early
        self.auth = Auth(self.db, keys, (), freshness)
        self._mac_signals = {p.name: tuple(m.signal for m in p.slots)
                             for p in self.auth.plans.values()}
        # per message (by name and by frame id): its name, its MAC signals at zero (None
        # without), whether an encoded frame teaches the freshness manager its cycle
        # count, whether the MACs must be computed (keys held)
        self._tx: dict[str | int, tuple[str, dict[str, int] | None, bool, bool]] = {}

    def _tx_entry(self, message: str | int) -> tuple[str, dict[str, int] | None, bool, bool]:
        spec = self.db.spec(message)
        plan = self.auth.plans.get(spec.frame_id)
        macs = self._mac_signals.get(spec.name)
        entry = (spec.name, {m: 0 for m in macs} if macs else None,
                 plan is not None and plan.kind == COUNT,
                 plan is not None and self.auth.keys is not None)
        self._tx[spec.name] = self._tx[spec.frame_id] = entry
        return entry

    def reset(self) -> None:
        """Restart all alive counters at 0 (and forget the cycle count)."""
        self.counters.reset()
        self.auth.freshness.reset()

    def encode(
        self, message: str | int, signals: Mapping[str, SignalValue], *, strict: bool = True
    ) -> tuple[int, bytes]:
        """See :func:`encode`; the AliveCounter comes from this encoder's counters, the
        MACs from its keys (the application gives no MAC signal)."""
        tx = self._tx.get(message)
        if tx is None:
            tx = self._tx_entry(message)
        name, zeros, counts, protects = tx
        if zeros is not None:
            # the MAC signals are the codec's: zeros, then (with keys) the MACs; so a
            # frame without keys is final as packed (what protect would give)
            signals = {**signals, **zeros}
        count = signals.get(_CYCLE_COUNT)
        if count is not None and not 0 <= count <= CYCLE_MAX:
            # the trip's cycle counter is at its end: no frame (a saturated count repeats)
            raise FreshnessExhaustedError(f"{message}: CycleCount {count} beyond the "
                                          f"trip's last cycle {CYCLE_MAX}")
        counters = self.counters
        counter = counters.peek(name) if protects else 0
        frame_id, data = _encode(self.db, message, signals, counters, self.node, strict)
        if counts:
            self.auth.freshness.observe(int(signals[_CYCLE_COUNT]))
        if not protects:
            return frame_id, data
        try:
            protected = self.auth.protect(frame_id, data)
        except FreshnessError as exc:  # no freshness value: not sent, its counter unused
            counters.rewind(name, counter)
            raise FreshnessExhaustedError(f"{name}: {exc}") from None
        return frame_id, protected


# pragma: no mutate end


class Decoder:
    """Receiver-side codec state of one node: the per-message alive counters.

    ``keys``: check the MACs addressed to ``nodes`` (default: every receiver the ring
    holds keys for); a failure is :attr:`DecodeStatus.BAD_MAC`, counted in
    ``auth.mac_failures``, and leaves the counters alone. Without keys MACs are not
    judged (tools, the logger, ``analyze``). ``freshness``: shared with the node's
    :class:`Encoder` (the cycle count it sends or receives).
    """

    def __init__(self, *, db: CanDatabase | None = None, keys: KeyRing | None = None,
                 nodes: Iterable[str] = (), freshness: Freshness | None = None) -> None:
        self.db = db if db is not None else get_database()
        self.counters = RxCounters()
        self.auth = Auth(self.db, keys, nodes, freshness)
        # a decoder that judges no MAC follows the cycle count of these frames
        self._observed = frozenset() if self.auth.verify else frozenset(
            f for f, p in self.auth.plans.items() if p.kind == COUNT)

    def reset(self) -> None:
        """Forget all counters and the cycle count."""
        self.counters.reset()
        self.auth.freshness.reset()

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded:
        """See :func:`decode` (never raises); MACs first when this node verifies them."""
        auth = self.auth
        if frame_id not in auth.verify:
            d = _decode(self.db, frame_id, data, self.counters)
            if frame_id in self._observed and d.ok:  # a tool without keys follows the count
                auth.freshness.observe(int(d.signals[_CYCLE_COUNT]))
            return d
        fv = auth.check(frame_id, bytes(data))
        if fv is False:
            return Decoded(self.db.by_id[frame_id].name, frame_id, DecodeStatus.BAD_MAC)
        d = _decode(self.db, frame_id, data, self.counters)
        if fv is not None and d.ok:
            auth.accept(frame_id, fv)  # type: ignore[arg-type]
        return d


# pragma: no mutate start
def message_names(db: CanDatabase | None = None) -> tuple[str, ...]:
    """All DBC message names sorted by frame id."""
    return tuple(s.name for s in (db or get_database()).messages)


def frame_id_of(name: str) -> int:
    """Frame id of message ``name``."""
    return get_database().spec(name).frame_id


def name_of(frame_id: int) -> str:
    """Message name of ``frame_id``."""
    return get_database().spec(frame_id).name


def example_signals(message: str | int, fraction: float = 0.5) -> dict[str, Any]:
    """A valid application-signal dict for ``message``: each value at ``fraction`` of its range.

    Integer-coded signals (scale 1) are rounded. Handy for tests and tools.
    """
    spec = get_database().spec(message)
    out: dict[str, Any] = {}
    for s in spec.signals:
        if s.name in spec.app_signals:
            value = s.minimum + fraction * (s.maximum - s.minimum)
            out[s.name] = round(value) if s.scale == 1 else value
    return out
# pragma: no mutate end
