"""Compiled codec plan: encode and decode CAN (FD) frames from precomputed integer tables.

Portable: this module runs unchanged on CPython and MicroPython (no dataclasses, enums,
typing or ``__future__`` at runtime, type comments only; ``struct`` only for IEEE float
signals). :mod:`firmware_py.comm.plan_build` turns a DBC (loaded by cantools) into a
plan and can emit it as a Python module of literals, so a MicroPython bundle ships the
plan without cantools. The results equal cantools' ``Message.encode(values,
scaling=True, padding=False, strict=False)`` and ``Message.decode_simple(data,
decode_choices=False)`` value for value (the property tests check every message).

A message plan is a tuple indexed by the ``M_*`` constants, a signal plan a tuple
indexed by the ``S_*`` constants. A signal's bits are a flat tuple of pieces
``(byte, shift, mask, raw_pos)``: ``raw |= ((data[byte] >> shift) & mask) << raw_pos``,
one piece per frame byte the signal touches, so Intel and Motorola byte orders and
frames up to 64 bytes (CAN FD) are the same loop over small ints. ``kind`` says how the
raw value maps to the physical one (the four cantools conversions).

Fast paths take and fill caller-provided containers and build no dicts:
:func:`decode_into` (values by signal index into a list), :func:`encode_into` (values by
signal index into a bytearray, E2E CRC filled in). :func:`decode` and :func:`encode`
are the dict convenience wrappers.
"""

import struct

try:  # noqa: SIM105 - type comments only; MicroPython has no typing (nor contextlib)
    from typing import Any, Optional  # noqa: F401
except ImportError:  # pragma: no cover
    pass

# mutation testing (pyproject [tool.mutmut]) covers the CRC only
# pragma: no mutate start
# message plan fields
M_NAME = 0  # message name
M_ID = 1  # frame id
M_LEN = 2  # data length in bytes (CAN FD: up to 64)
M_EXT = 3  # 1: 29-bit id
M_FD = 4  # 1: CAN FD frame
M_DATA_ID = 5  # E2E data id (-1: no E2E)
M_CRC = 6  # byte index of the E2E CRC (-1: none)
M_CRC_INIT = 7  # CRC register after the data id bytes
M_COVER = 8  # byte indices the CRC covers, in order
M_CRC_SIGNAL = 9  # signal index of the CRC (-1: none)
M_COUNTER = 10  # signal index of the alive counter (-1: none)
M_CYCLE_MS = 11  # cycle time (ms, 0: none)
M_SIGNALS = 12  # signal plans in DBC order

# signal plan fields
S_NAME = 0
S_LEN = 1  # bits
S_SIGNED = 2  # 1: two's complement (integer kinds)
S_KIND = 3  # K_* below
S_SCALE = 4
S_OFFSET = 5
S_MIN = 6  # physical range (the DBC's, or the raw range's when the DBC gives none)
S_MAX = 7
S_LO = 8  # decode accepts S_LO <= value <= S_HI (the range widened by a tolerance)
S_HI = 9
S_RAW_LO = 10  # the same acceptance in raw units (integer kinds; None for floats)
S_RAW_HI = 11
S_PIECES = 12  # (byte, shift, mask, raw_pos) * n
S_CHOICES = 13  # {raw: name} or None
S_CHECKED = 14  # 1: range-checked on decode (0: CRC and alive counter)
S_START = 15  # DBC start bit (documentation and emitted modules)
S_BIG_ENDIAN = 16  # 1: Motorola byte order

# signal kinds (the cantools conversion of the signal)
K_IDENTITY = 0  # scale 1, offset 0, integer: physical = raw (int)
K_INT_LINEAR = 1  # integer scale and offset: physical = raw * scale + offset (int)
K_LINEAR = 2  # physical = raw * scale + offset (float), raw = round((v - offset) / scale)
K_FLOAT32 = 3  # IEEE single in the raw bits, then scale and offset
K_FLOAT64 = 4  # IEEE double

COUNTER_MAX = 15  # the alive counter counts 0..15, then wraps

CRC8_POLY = 0x1D  # CRC-8 SAE J1850: init 0xFF, final XOR 0xFF, not reflected
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF


# pragma: no mutate end


def crc8_table(poly):
    # type: (int) -> tuple
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


CRC8_TABLE = crc8_table(CRC8_POLY)


def crc_init(data_id):
    # type: (int) -> int
    """The CRC register after the 16-bit data id (low byte, then high byte)."""
    t = CRC8_TABLE
    return t[t[CRC8_INIT ^ (data_id & 0xFF)] ^ ((data_id >> 8) & 0xFF)]


def e2e_crc(msg, data):
    # type: (tuple, Any) -> int
    """E2E CRC of a frame of message ``msg`` (the CRC byte itself is not covered)."""
    t = CRC8_TABLE
    crc = msg[M_CRC_INIT]
    for i in msg[M_COVER]:
        crc = t[crc ^ data[i]]
    return crc ^ CRC8_XOR_OUT


def crc_ok(msg, data):
    # type: (tuple, Any) -> bool
    """True when the frame's E2E CRC byte is right (always True without E2E)."""
    index = msg[M_CRC]
    return index < 0 or e2e_crc(msg, data) == data[index]


# pragma: no mutate start
def unpack_raw(sig, data):
    # type: (tuple, Any) -> int
    """The raw integer of signal ``sig`` (two's complement applied for signed ints)."""
    p = sig[S_PIECES]
    raw = 0
    k = 0
    n = len(p)
    while k < n:
        raw |= ((data[p[k]] >> p[k + 1]) & p[k + 2]) << p[k + 3]
        k += 4
    if sig[S_SIGNED] and sig[S_KIND] < K_FLOAT32:
        top = 1 << (sig[S_LEN] - 1)
        if raw & top:
            raw -= top << 1
    return raw


def _float_of(bits, kind):
    # type: (int, int) -> float
    if kind == K_FLOAT32:
        return struct.unpack("<f", struct.pack("<I", bits))[0]
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def _float_bits(value, kind):
    # type: (float, int) -> int
    if kind == K_FLOAT32:
        try:
            packed = struct.pack("<f", value)
        except OverflowError:  # CPython refuses what C's float cast makes an infinity
            packed = struct.pack("<f", value * 1e300 * 1e300)
        return struct.unpack("<I", packed)[0]
    return struct.unpack("<Q", struct.pack("<d", value))[0]


def physical(sig, raw):
    # type: (tuple, int) -> Any
    """Physical value of a raw value (as cantools computes it: int for integer kinds)."""
    kind = sig[S_KIND]
    if kind == K_IDENTITY:
        return raw
    if kind >= K_FLOAT32:
        value = _float_of(raw & ((1 << sig[S_LEN]) - 1), kind)
        if sig[S_SCALE] == 1 and sig[S_OFFSET] == 0:
            return value
        return value * sig[S_SCALE] + sig[S_OFFSET]
    return raw * sig[S_SCALE] + sig[S_OFFSET]


def raw_of(sig, value):
    # type: (tuple, Any) -> Any
    """Raw value of a physical value (cantools' rounding: half to even); an int, or a
    float for float kinds (packed by :func:`encode_into`)."""
    kind = sig[S_KIND]
    if kind == K_IDENTITY:
        return round(value)
    scale = sig[S_SCALE]
    offset = sig[S_OFFSET]
    if kind == K_INT_LINEAR:
        # cantools keeps an exact integer quotient when there is one
        shifted = value - offset
        quotient, remainder = divmod(shifted, scale)
        return round(quotient if remainder == 0 else shifted / scale)
    if kind == K_LINEAR:
        return round((value - offset) / scale)
    if scale == 1 and offset == 0:
        return value
    return (value - offset) / scale


def bits_of(sig, value):
    # type: (tuple, Any) -> int
    # the unsigned bit pattern of a physical value
    raw = raw_of(sig, value)
    if sig[S_KIND] >= K_FLOAT32:
        return _float_bits(raw, sig[S_KIND])
    return _int_bits(sig, raw)


def _int_bits(sig, raw):
    # type: (tuple, int) -> int
    # two's complement bits of a raw integer; OverflowError (as cantools raises) when it
    # does not fit
    length = sig[S_LEN]
    if sig[S_SIGNED]:
        top = 1 << (length - 1)
        if not -top <= raw < top:
            raise OverflowError("signal " + sig[S_NAME] + ": signed integer value "
                                + str(raw) + " out of range")
        return raw & ((top << 1) - 1)
    if not 0 <= raw < (1 << length):
        raise OverflowError("signal " + sig[S_NAME] + ": unsigned integer value "
                            + str(raw) + " out of range")
    return raw


def decode_into(msg, data, out):
    # type: (tuple, Any, list) -> int
    """Physical values of every signal of ``msg`` into ``out[i]`` (signal order); returns
    how many range-checked signals are outside ``[S_LO, S_HI]``. No length or CRC check
    (see :func:`crc_ok`)."""
    bad = 0
    sigs = msg[M_SIGNALS]
    for i in range(len(sigs)):  # no enumerate: no tuple per signal on MicroPython
        sig = sigs[i]
        raw = unpack_raw(sig, data)
        value = physical(sig, raw)
        out[i] = value
        if sig[S_CHECKED]:
            lo = sig[S_RAW_LO]
            if lo is None:
                if not sig[S_LO] <= value <= sig[S_HI]:
                    bad += 1
            elif not lo <= raw <= sig[S_RAW_HI]:
                bad += 1
    return bad


def out_of_range(msg, values):
    # type: (tuple, Any) -> list
    """Names of the range-checked signals whose value (by signal index) is outside
    ``[S_LO, S_HI]``, in signal order (NaN is outside)."""
    names = []
    sigs = msg[M_SIGNALS]
    for i in range(len(sigs)):
        sig = sigs[i]
        if sig[S_CHECKED] and not sig[S_LO] <= values[i] <= sig[S_HI]:
            names.append(sig[S_NAME])
    return names


def limit(msg, values, saturate):
    # type: (tuple, list, bool) -> int
    """Range policy before encoding, on physical values by signal index: returns the
    index of the first range-checked signal outside ``[S_LO, S_HI]`` (or NaN), -1 when
    all are inside. With ``saturate`` an out-of-range (not NaN) value is set to the
    nearer of ``S_MIN``/``S_MAX`` in place and does not count."""
    sigs = msg[M_SIGNALS]
    for i in range(len(sigs)):
        sig = sigs[i]
        if sig[S_CHECKED]:
            value = values[i]
            if not sig[S_LO] <= value <= sig[S_HI]:
                if not saturate or value != value:
                    return i
                values[i] = sig[S_MIN] if value < sig[S_MIN] else sig[S_MAX]
    return -1


def _put(sig, bits, buf):
    # type: (tuple, int, Any) -> None
    p = sig[S_PIECES]
    k = 0
    n = len(p)
    while k < n:
        buf[p[k]] |= ((bits >> p[k + 3]) & p[k + 2]) << p[k + 1]
        k += 4


def encode_into(msg, values, buf):
    # type: (tuple, Any, Any) -> Any
    """Encode physical values by signal index into ``buf`` (``M_LEN`` bytes; unused bits
    0) and fill the E2E CRC byte (the CRC signal's value is ignored). Returns ``buf``.
    Raw values outside the signal's bits raise OverflowError, nothing is range-checked
    (see :func:`limit`)."""
    for k in range(msg[M_LEN]):
        buf[k] = 0
    crc_signal = msg[M_CRC_SIGNAL]
    sigs = msg[M_SIGNALS]
    for i in range(len(sigs)):
        if i != crc_signal:
            _put(sigs[i], bits_of(sigs[i], values[i]), buf)
    if crc_signal >= 0:
        buf[msg[M_CRC]] = e2e_crc(msg, buf)
    return buf


def signal_index(msg, name):
    # type: (tuple, str) -> int
    """Index of signal ``name`` in ``msg`` (ValueError if absent)."""
    sigs = msg[M_SIGNALS]
    for i in range(len(sigs)):
        if sigs[i][S_NAME] == name:
            return i
    raise ValueError("message " + msg[M_NAME] + " has no signal " + name)


def decode(msg, data, choices=False):
    # type: (tuple, Any, bool) -> dict
    """Signal name -> physical value of one frame (no checks; ``choices``: value-table
    names instead of numbers where the DBC has them)."""
    sigs = msg[M_SIGNALS]
    out = [0] * len(sigs)
    decode_into(msg, data, out)
    result = {}
    for i in range(len(sigs)):
        sig = sigs[i]
        table = sig[S_CHOICES]
        value = out[i]
        if choices and table is not None:
            name = table.get(unpack_raw(sig, data))
            if name is not None:
                value = name
        result[sig[S_NAME]] = value
    return result


def encode(msg, signals):
    # type: (tuple, Any) -> bytes
    """Frame bytes of signal name -> physical value (or value-table name); every signal
    but the CRC must be given. The E2E CRC is filled in."""
    sigs = msg[M_SIGNALS]
    values = [0] * len(sigs)
    named = []
    for i in range(len(sigs)):
        sig = sigs[i]
        name = sig[S_NAME]
        if name in signals:
            value = signals[name]
            if isinstance(value, str):  # a value-table name is a raw value
                named.append((sig, _choice_raw(sig, value)))
                value = physical(sig, 0)  # packs as zero bits
            values[i] = value
        elif i != msg[M_CRC_SIGNAL]:
            raise ValueError("message " + msg[M_NAME] + ": signal " + name + " not given")
    buf = encode_into(msg, values, bytearray(msg[M_LEN]))
    if named:
        for sig, raw in named:
            kind = sig[S_KIND]
            bits = _float_bits(raw, kind) if kind >= K_FLOAT32 else _int_bits(sig, raw)
            _put(sig, bits, buf)
        if msg[M_CRC_SIGNAL] >= 0:
            buf[msg[M_CRC]] = e2e_crc(msg, buf)
    return bytes(buf)


def _choice_raw(sig, label):
    # type: (tuple, str) -> int
    table = sig[S_CHOICES]
    if table is not None:
        for raw in table:
            if table[raw] == label:
                return raw
    raise ValueError("signal " + sig[S_NAME] + " has no value named " + label)


def by_id(plan):
    # type: (tuple) -> dict
    """Frame id -> message plan."""
    return {msg[M_ID]: msg for msg in plan}


def by_name(plan):
    # type: (tuple) -> dict
    """Message name -> message plan."""
    return {msg[M_NAME]: msg for msg in plan}
# pragma: no mutate end
