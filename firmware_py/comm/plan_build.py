"""Build the codec plan of :mod:`firmware_py.comm.plan` from a DBC (CPython, cantools).

cantools stays the DBC loader and the reference: :func:`build_plan` reads its messages
once and turns every signal into integer pieces, its conversion kind, its ranges in
physical and raw units, and every message's E2E CRC position, data id and alive
counter. :func:`emit_module` writes a plan as a portable Python module of literals (what
a MicroPython bundle ships instead of cantools and the DBC); :class:`Specialized`
compiles one message into straight-line encode/decode functions (the codec's fast path;
the same source can be emitted for MicroPython with ``emit_module(...,
specialized=True)``).
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Callable, Iterable
from types import CodeType
from typing import Any

from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import (
    BaseConversion,
    IdentityConversion,
    LinearConversion,
    LinearIntegerConversion,
)

from firmware_py.comm import plan as rt
from firmware_py.comm.dbc_cache import source_key

CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"
DATA_ID_ATTRIBUTE = "E2EDataID"
# decode accepts values this far outside [min, max], in units of the signal's scale
# (float noise of a value right at the limit; the codec's tolerance)
RANGE_TOLERANCE = 1e-6

MessagePlan = tuple[Any, ...]
Plan = tuple[MessagePlan, ...]


def _kind(s: Signal) -> int:
    # the cantools conversion without its value table
    conv = BaseConversion.factory(scale=s.scale, offset=s.offset, choices=None,
                                  is_float=s.is_float)
    if s.is_float:
        if s.length not in (32, 64):
            raise ValueError(f"signal {s.name}: float signals are 32 or 64 bits")
        return rt.K_FLOAT32 if s.length == 32 else rt.K_FLOAT64
    if isinstance(conv, IdentityConversion):
        return rt.K_IDENTITY
    if isinstance(conv, LinearIntegerConversion):
        return rt.K_INT_LINEAR
    assert isinstance(conv, LinearConversion)
    return rt.K_LINEAR


def pieces(start: int, length: int, big_endian: bool) -> tuple[int, ...]:
    """The ``(byte, shift, mask, raw_pos)`` pieces of a signal, lowest raw bit first.

    Intel: raw bit ``j`` is frame bit ``start + j`` (bit ``b % 8`` of byte ``b // 8``).
    Motorola: ``start`` is the most significant bit (DBC sawtooth numbering); the bits
    run down to bit 0 of that byte, then on from bit 7 of the next byte.
    """
    places: list[tuple[int, int]] = []  # (byte, bit) of raw bit j
    for j in range(length):
        if big_endian:
            net = 8 * (start // 8) + (7 - start % 8) + (length - 1 - j)
            places.append((net // 8, 7 - net % 8))
        else:
            places.append(((start + j) // 8, (start + j) % 8))
    out: list[int] = []
    j = 0
    while j < length:
        byte, bit = places[j]
        width = 1
        while j + width < length and places[j + width] == (byte, bit + width):
            width += 1
        out += [byte, bit, (1 << width) - 1, j]
        j += width
    return tuple(out)


def _raw_bounds(sig: tuple[Any, ...], raw_min: int, raw_max: int, lo: float, hi: float
                ) -> tuple[int, int]:
    # the raws whose physical value lies in [lo, hi]: an interval, since the float
    # expression raw * scale + offset is monotone in raw
    def first(pred: Callable[[int], bool]) -> int:  # smallest raw with pred (monotone)
        a, b = raw_min, raw_max + 1
        while a < b:
            mid = (a + b) // 2
            if pred(mid):
                b = mid
            else:
                a = mid + 1
        return a

    def phys(raw: int) -> Any:  # int for integer conversions: compared exactly
        return rt.physical(sig, raw)

    if phys(raw_max) >= phys(raw_min):  # increasing (or constant)
        a = first(lambda r: phys(r) >= lo)
        b = first(lambda r: phys(r) > hi) - 1
    else:
        a = first(lambda r: phys(r) <= hi)
        b = first(lambda r: phys(r) < lo) - 1
    return (a, b) if a <= b else (1, 0)


def build_message(m: Message, *, tolerance: float = RANGE_TOLERANCE) -> MessagePlan:
    """The plan of one cantools message (see :mod:`firmware_py.comm.plan` for the layout).

    E2E: a message with an 8-bit unsigned byte-aligned ``CRC`` signal and an
    ``E2EDataID`` attribute gets its CRC computed; an ``AliveCounter`` signal is its
    counter. Neither is range-checked.
    """
    if m.is_container or m.is_multiplexed():
        raise ValueError(f"DBC message {m.name}: multiplexed and container messages "
                         "are not supported by the codec plan")
    attrs = m.dbc.attributes if m.dbc is not None else {}
    names = [s.name for s in m.signals]
    crc_signal = names.index(CRC_SIGNAL) if CRC_SIGNAL in names else -1
    data_id = int(attrs[DATA_ID_ATTRIBUTE].value) if DATA_ID_ATTRIBUTE in attrs else -1
    crc_byte = -1
    if crc_signal >= 0:
        crc = m.signals[crc_signal]
        big = crc.byte_order == "big_endian"
        if crc.length != 8 or crc.is_signed or crc.start % 8 != (7 if big else 0):
            raise ValueError(f"DBC message {m.name}: CRC must be an unsigned "
                             "byte-aligned 8-bit signal")
        if data_id < 0:
            crc_signal = -1  # a CRC signal without a data id is an ordinary signal
        else:
            crc_byte = crc.start // 8
    counter = names.index(COUNTER_SIGNAL) if COUNTER_SIGNAL in names else -1
    signals = []
    for index, s in enumerate(m.signals):
        kind = _kind(s)
        signed = bool(s.is_signed)
        raw_min = -(1 << (s.length - 1)) if signed else 0
        raw_max = (1 << (s.length - 1)) - 1 if signed else (1 << s.length) - 1
        lo = float(s.minimum) if s.minimum is not None else raw_min * s.scale + s.offset
        hi = float(s.maximum) if s.maximum is not None else raw_max * s.scale + s.offset
        tol = s.scale * tolerance
        checked = int(index not in (crc_signal, counter))
        choices = ({int(k): str(v) for k, v in s.choices.items()} if s.choices else None)
        sig: list[Any] = [s.name, s.length, int(signed), kind, s.scale, s.offset, lo, hi,
                          lo - tol, hi + tol, None, None,
                          pieces(s.start, s.length, s.byte_order == "big_endian"),
                          choices, checked, s.start, int(s.byte_order == "big_endian")]
        if kind < rt.K_FLOAT32:
            sig[rt.S_RAW_LO], sig[rt.S_RAW_HI] = _raw_bounds(
                tuple(sig), raw_min, raw_max, sig[rt.S_LO], sig[rt.S_HI])
        signals.append(tuple(sig))
    cover = tuple(i for i in range(m.length) if i != crc_byte) if crc_byte >= 0 else ()
    return (m.name, m.frame_id, m.length, int(m.is_extended_frame), int(m.is_fd), data_id,
            crc_byte, rt.crc_init(data_id) if crc_byte >= 0 else 0, cover, crc_signal,
            counter, int(m.cycle_time or 0), tuple(signals))


def build_plan(db: Database, *, tolerance: float = RANGE_TOLERANCE) -> Plan:
    """The plan of every message of ``db``, in DBC order."""
    return tuple(build_message(m, tolerance=tolerance) for m in db.messages)


# -- straight-line functions ------------------------------------------------------------
def _raw_expr(p: tuple[int, ...], src: str) -> str:
    terms = []
    for k in range(0, len(p), 4):
        byte, shift, mask, pos = p[k:k + 4]
        t = f"{src}[{byte}]"
        if shift:
            t = f"({t} >> {shift})"
        if mask != 0xFF >> shift:
            t = f"({t} & {mask})"
        if pos:
            t = f"({t} << {pos})"
        terms.append(t)
    return " | ".join(terms)


def _full_range(s: tuple[Any, ...]) -> bool:
    # the decode range check of an integer signal accepts every raw value of its bits
    length = s[rt.S_LEN]
    lo, hi = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if s[rt.S_SIGNED] else (
        0, (1 << length) - 1)
    return bool(s[rt.S_RAW_LO] <= lo and s[rt.S_RAW_HI] >= hi)


def _decode_lines(msg: MessagePlan, suffix: str) -> list[str]:
    # values v0..vn of a frame d and the out-of-range count bad
    lines = ["    bad = 0"]
    for i, s in enumerate(msg[rt.M_SIGNALS]):
        kind, scale, offset = s[rt.S_KIND], s[rt.S_SCALE], s[rt.S_OFFSET]
        raw = _raw_expr(s[rt.S_PIECES], "d")
        integer = kind < rt.K_FLOAT32
        check = s[rt.S_CHECKED] and not (integer and _full_range(s))
        if kind == rt.K_IDENTITY and not s[rt.S_SIGNED] and not check:
            lines.append(f"    v{i} = {raw}")
            continue
        lines.append(f"    r = {raw}")
        if s[rt.S_SIGNED] and integer:
            top = 1 << (s[rt.S_LEN] - 1)
            lines.append(f"    r = (r ^ {top}) - {top}")
        if kind == rt.K_IDENTITY:
            lines.append(f"    v{i} = r")
        elif integer:
            # "+ 0" changes nothing when scale > 0 (r * scale is never -0.0 then)
            tail = "" if offset == 0 and scale > 0 else f" + {offset!r}"
            lines.append(f"    v{i} = r * {scale!r}{tail}")
        else:
            lines.append(f"    v{i} = _physical(_S{suffix}[{i}], r)")
        if check:
            if integer:
                cond = f"{s[rt.S_RAW_LO]} <= r <= {s[rt.S_RAW_HI]}"
            else:
                cond = f"{s[rt.S_LO]!r} <= v{i} <= {s[rt.S_HI]!r}"
            lines += [f"    if not {cond}:", "        bad += 1"]
    return lines


def _fits(s: tuple[Any, ...], lo: float, hi: float) -> bool:
    # every value in [lo, hi] converts to a raw value inside the signal's bits (the
    # conversions of K_IDENTITY and K_LINEAR are monotone, so the ends decide)
    if s[rt.S_KIND] not in (rt.K_IDENTITY, rt.K_LINEAR):
        return False
    length = s[rt.S_LEN]
    bottom, top = (-(1 << (length - 1)), 1 << (length - 1)) if s[rt.S_SIGNED] else (
        0, 1 << length)
    return all(bottom <= rt.raw_of(s, v) < top for v in (lo, hi))


def _encode_lines(msg: MessagePlan, suffix: str, value: Callable[[int], str],
                  trusted: frozenset[int] = frozenset(), to_bytes: bool = False
                  ) -> list[str]:
    # frame bytes from the physical values value(i), E2E CRC filled in: into buf, or
    # (to_bytes) returned as bytes; ``trusted`` signals need no overflow check
    sigs = msg[rt.M_SIGNALS]
    crc_signal = msg[rt.M_CRC_SIGNAL]
    lines: list[str] = []
    contrib: dict[int, list[str]] = {}
    for i, s in enumerate(sigs):
        if i == crc_signal:
            continue
        kind, scale, offset, length = s[rt.S_KIND], s[rt.S_SCALE], s[rt.S_OFFSET], s[rt.S_LEN]
        r, x = f"r{i}", value(i)
        if kind == rt.K_IDENTITY:
            lines.append(f"    {r} = {x}" if x == "counter" else f"    {r} = round({x})")
        elif kind == rt.K_LINEAR:
            shifted = f"{x} - {offset!r}" if offset else x
            lines.append(f"    {r} = round(({shifted}) / {scale!r})")
        elif kind == rt.K_INT_LINEAR:
            lines.append(f"    {r} = _raw_of(_S{suffix}[{i}], {x})")
        else:
            lines.append(f"    {r} = _bits(_S{suffix}[{i}], {x})")
        if kind < rt.K_FLOAT32:
            check = i not in trusted
            if s[rt.S_SIGNED]:
                top = 1 << (length - 1)
                if check:
                    lines += [f"    if not {-top} <= {r} < {top}:",
                              f"        _overflow({s[rt.S_NAME]!r}, {r})"]
                lines.append(f"    {r} &= {(1 << length) - 1}")
            elif check:
                lines += [f"    if not 0 <= {r} < {1 << length}:",
                          f"        _overflow({s[rt.S_NAME]!r}, {r})"]
        p = s[rt.S_PIECES]
        for k in range(0, len(p), 4):
            byte, shift, mask, pos = p[k:k + 4]
            t = f"({r} >> {pos})" if pos else r
            if pos + mask.bit_length() != length:  # not the top piece: mask it
                t = f"({t} & {mask})"
            if shift:
                t = f"({t} << {shift})"
            contrib.setdefault(byte, []).append(t)
    crc_byte = msg[rt.M_CRC]
    target = "b{}" if to_bytes else "buf[{}]"
    for byte in range(msg[rt.M_LEN]):
        if byte != crc_byte:
            lines.append(f"    {target.format(byte)} = {' | '.join(contrib.get(byte, ['0']))}")
    if crc_signal >= 0:
        cover = msg[rt.M_COVER]
        lines.append(f"    c = {msg[rt.M_CRC_INIT]}")
        for k in range(0, len(cover), 8):  # nested 8 deep at most (parser limits)
            expr = "c"
            for i in cover[k:k + 8]:
                expr = f"_T[{expr} ^ {target.format(i)}]"
            lines.append(f"    c = {expr}")
        lines.append(f"    {target.format(crc_byte)} = c ^ 255")
    if to_bytes:
        lines.append(f"    return bytes(({''.join(f'b{k}, ' for k in range(msg[rt.M_LEN]))}))")
    else:
        lines.append("    return buf")
    return lines


def specialized_source(msg: MessagePlan, suffix: str, *, codec: bool = False) -> str:
    """Portable source of straight-line functions of one message, the plan runtime
    unrolled (same results): ``crc_<suffix>(d)`` (:func:`plan.e2e_crc`, -1 without E2E),
    ``decode_<suffix>(d, out) -> bad`` (:func:`plan.decode_into`) and
    ``encode_<suffix>(values, buf) -> buf`` (:func:`plan.encode_into`).

    ``codec``: the project codec's fast paths instead, ``decode_dict_<suffix>(d)`` (None
    on a bad CRC, else ``(signals dict, bad)``) and ``encode_dict_<suffix>(signals,
    counter, strict) -> bytes``, which applies the range policy of :func:`plan.limit`
    to the application signals through ``_limit(index, value, strict)`` (it raises or
    returns the saturated value) before packing; the counter is an int in its range. It
    reads every signal before it checks any, so a missing one raises KeyError first.
    They use ``_T`` (CRC table), ``_overflow``, ``_physical``, ``_raw_of``, ``_bits``
    (float and integer-scale signals) and ``_limit`` from the module they live in.
    """
    sigs = msg[rt.M_SIGNALS]
    crc_signal = msg[rt.M_CRC_SIGNAL]
    crc_lines = []
    if crc_signal >= 0:
        crc_lines = [f"    c = {msg[rt.M_CRC_INIT]}"]
        cover = msg[rt.M_COVER]
        for k in range(0, len(cover), 8):
            expr = "c"
            for i in cover[k:k + 8]:
                expr = f"_T[{expr} ^ d[{i}]]"
            crc_lines.append(f"    c = {expr}")
    body = _decode_lines(msg, suffix)
    if not codec:
        out = [f"def crc_{suffix}(d):"]
        out += crc_lines + ["    return c ^ 255"] if crc_signal >= 0 else ["    return -1"]
        out += ["", "", f"def decode_{suffix}(d, out):", *body]
        out += [f"    out[{i}] = v{i}" for i in range(len(sigs))] + ["    return bad"]
        out += ["", "", f"def encode_{suffix}(v, buf):"]
        out += _encode_lines(msg, suffix, lambda i: f"v[{i}]")
    else:
        out = [f"def decode_dict_{suffix}(d):"]
        if crc_signal >= 0:
            out += crc_lines + [f"    if c ^ 255 != d[{msg[rt.M_CRC]}]:", "        return None"]
        items = ", ".join(f"{s[rt.S_NAME]!r}: v{i}" for i, s in enumerate(sigs))
        out += [*body, f"    return {{{items}}}, bad"]
        out += ["", "", f"def encode_dict_{suffix}(s, counter, strict):"]
        counter = msg[rt.M_COUNTER]
        trusted = set()
        # every value is read before any is checked: a missing signal is a KeyError
        # whatever the values
        out += [f"    x{i} = s[{g[rt.S_NAME]!r}]" for i, g in enumerate(sigs)
                if i not in (counter, crc_signal)]
        for i, g in enumerate(sigs):
            if g[rt.S_CHECKED]:
                out += [f"    if not {g[rt.S_LO]!r} <= x{i} <= {g[rt.S_HI]!r}:",
                        f"        x{i} = _limit({i}, x{i}, strict)"]
                if _fits(g, g[rt.S_LO], g[rt.S_HI]):
                    trusted.add(i)
            elif i == counter and _fits(g, 0, rt.COUNTER_MAX):
                trusted.add(i)
        out += _encode_lines(msg, suffix,
                             lambda i: "counter" if i == counter else f"x{i}",
                             frozenset(trusted), to_bytes=True)
    return "\n".join(out) + "\n"


def _overflow(name: str, raw: int) -> None:
    raise OverflowError(f"signal {name}: integer value {raw} out of range")


# the code objects of the generated sources, by their SHA-256 (dbc_cache.source_key):
# compiled once per process, or read from the DBC cache
CODE: dict[str, CodeType] = {}


def _compile(msg: MessagePlan, source: str, **names: Any) -> dict[str, Any]:
    ns: dict[str, Any] = {"_T": rt.CRC8_TABLE, "_overflow": _overflow,
                          "_physical": rt.physical, "_raw_of": rt.raw_of, "_bits": rt.bits_of,
                          "_Sm": msg[rt.M_SIGNALS], **names}
    key = source_key(source)
    code = CODE.get(key)
    if code is None:
        code = CODE[key] = compile(source, f"<plan of {msg[rt.M_NAME]}>", "exec")
    exec(code, ns)
    return ns


class Specialized:
    """The compiled straight-line ``crc``, ``decode`` (into a list) and ``encode`` (into a
    bytearray) of one message (see :func:`specialized_source`)."""

    __slots__ = ("crc", "decode", "encode")

    def __init__(self, msg: MessagePlan) -> None:
        ns = _compile(msg, specialized_source(msg, "m"))
        self.crc: Callable[[Any], int] = ns["crc_m"]
        self.decode: Callable[[Any, list[Any]], int] = ns["decode_m"]
        self.encode: Callable[[Any, Any], Any] = ns["encode_m"]


class CodecFunctions:
    """The project codec's compiled ``decode`` (to a dict) and ``encode`` (from one, with
    the range policy ``limit(index, value, strict)``) of one message (see
    :func:`specialized_source` with ``codec=True``)."""

    __slots__ = ("decode", "encode")

    def __init__(self, msg: MessagePlan, limit: Callable[[int, float, bool], float]) -> None:
        ns = _compile(msg, specialized_source(msg, "m", codec=True), _limit=limit)
        self.decode: Callable[[Any], tuple[dict[str, Any], int] | None] = ns["decode_dict_m"]
        self.encode: Callable[[Any, int, bool], bytes] = ns["encode_dict_m"]


# -- portable module ---------------------------------------------------------------------
def _floats(x: Any) -> list[float]:
    if isinstance(x, float):
        return [x]
    if isinstance(x, tuple | list):
        return [f for item in x for f in _floats(item)]
    return []


def _float_check(msgs: tuple[MessagePlan, ...]) -> str:
    # every float literal with the bits CPython parsed it to: verify() catches an
    # interpreter whose float parser rounds a literal differently
    pairs = sorted({(repr(f), struct.unpack("<Q", struct.pack("<d", f))[0])
                    for f in _floats(msgs) if math.isfinite(f)})
    rows = "".join(f"    ({v}, {bits:#x}),\n" for v, bits in pairs)
    return (f"_FLOATS = (\n{rows})\n\n\n"
            "def verify():\n"
            '    """Raise ValueError unless every float literal here parsed to the double\n'
            '    it was written from (a check for interpreters with other float parsers)."""\n'
            "    import struct\n\n"
            "    for value, bits in _FLOATS:\n"
            '        if struct.unpack("<Q", struct.pack("<d", value))[0] != bits:\n'
            '            raise ValueError("float literal parsed inexactly: " + repr(value))\n\n')



_HEADER = '''\
"""Codec plan of {source} (generated by firmware_py.comm.plan_build; do not edit).

Layout: see firmware_py/comm/plan.py (M_* message and S_* signal fields).{sha}
"""
'''

_SPECIALIZED_HEADER = '''
from {runtime} import CRC8_TABLE as _T, physical as _physical, raw_of as _raw_of, \\
    bits_of as _bits


def _overflow(name, raw):
    raise OverflowError("signal " + name + ": integer value " + str(raw) + " out of range")

'''


def emit_module(plan: Iterable[MessagePlan], *, source: str = "a DBC",
                dbc_text: str | None = None, specialized: bool = False,
                runtime: str = "plan") -> str:
    """A portable Python module holding ``plan`` as literals: ``MESSAGES`` (the message
    plans in order) and ``verify()`` (checks the float literals parsed exactly; call it
    once on a new interpreter). ``specialized`` adds each message's straight-line functions
    (:func:`specialized_source`) and ``FUNCTIONS = {frame_id: (crc, decode, encode)}``;
    they import the CRC table and float helpers from the runtime module ``runtime``
    (:mod:`firmware_py.comm.plan`, named as the bundle ships it)."""
    msgs = tuple(plan)
    sha = ""
    if dbc_text is not None:
        sha = f"\nDBC SHA-256: {hashlib.sha256(dbc_text.encode()).hexdigest()}"
    parts = [_HEADER.format(source=source, sha=sha)]
    if specialized:
        parts.append(_SPECIALIZED_HEADER.format(runtime=runtime))
    parts.append(_float_check(msgs))
    parts.append("MESSAGES = (")
    for msg in msgs:
        head = ", ".join(repr(x) for x in msg[:rt.M_SIGNALS])
        parts.append(f"    ({head}, (")
        for s in msg[rt.M_SIGNALS]:
            parts.append(f"        {s!r},")
        parts.append("    )),")
    parts.append(")")
    if specialized:
        table = []
        for i, msg in enumerate(msgs):
            parts += ["", "", f"_S{i} = MESSAGES[{i}][{rt.M_SIGNALS}]", "", "",
                      specialized_source(msg, str(i)).rstrip("\n")]
            table.append(f"    {msg[rt.M_ID]}: (crc_{i}, decode_{i}, encode_{i}),")
        parts += ["", "", "FUNCTIONS = {", *table, "}"]
    return "\n".join(parts) + "\n"
