"""SecOC-style authentication of fourwics frames (portable: CPython and MicroPython).

* MAC: HMAC-SHA256 (RFC 2104, written here over ``hashlib.sha256``: MicroPython has no
  ``hmac`` module) with the 16-byte key of the sender -> receiver node pair, over
  ``data ID (2 bytes, big-endian) || freshness value (8 bytes) || payload``. The payload
  is every byte of the frame except the CRC byte and the MAC bytes, in frame order. The
  MAC is truncated to its signal's length (32 bits, 24 bits per receiver in
  ``CenterTargetsZ/Y``): the frame's MAC bytes are the first bytes of the HMAC, in order.
  The E2E CRC is computed after the MAC and covers it.
* Freshness value (FV), after AUTOSAR SecOC's freshness value manager: ``(trip counter,
  cycle counter)``, 4 bytes each, big-endian. Each frame's FV belongs to one *freshness
  source* (a DBC node: the DBC message attribute ``SecOCFreshness``, default the
  sender): WHEEL_x for ``WheelSensor_x`` and the commands answering it, BODY for
  ``BodyPreview`` and the targets answering it. The trip counter is the source's: kept
  in non-volatile state (:meth:`Freshness.state`), +1 at every start-up
  (:meth:`Freshness.start_trip`) and announced by the authenticated ``TripSync_<NODE>``
  (FV ``(trip, 0)``) at start-up and every 500 ms. The cycle counter is the control
  cycle ``k`` of the source's frame (``CycleCount``, sent in clear and authenticated);
  an answering frame carries its low 4 bits as ``CycleIndex`` and the receiver rebuilds
  the rest from its latest authentic cycle (:func:`reconstruct`).
* A receiver accepts a frame only when its FV is inside its acceptance window
  (:data:`ACCEPT`: a wheel ECU exactly its latest own sensor frame's cycle, a local the
  targets of its latest sensor cycle +/- 1) and above the highest FV it has accepted for
  that message (:attr:`Freshness.highest`), which it keeps across restarts (the state
  holds a bound :data:`RESERVE_CYCLES` ahead, written before it is reached). A
  ``TripSync`` is accepted when its trip is at least the stored one (a higher one is
  adopted). So no FV repeats under one key: a frame recorded in any earlier run or trip
  fails.
* Counter ends: the cycle counter of a trip ends at :data:`CYCLE_MAX` (2^32 - 1 cycles,
  2.7 years at 50 Hz): a source sends no frame of a later cycle (no FV: nothing is
  authenticated), the receivers go to their safe states, and a restart begins the next
  trip. The trip counter saturates at :data:`TRIP_MAX`: a source whose stored trip is
  there cannot start (:class:`FreshnessError`; new keys start over at 0).
* Keys: :class:`KeyRing`, per node pair, with a key check value (KCV) each:
  :func:`key_check_value`. The key file format is in :mod:`firmware_py.comm.keys`.

Portable subset: no dataclasses, enums, f-strings or typing at runtime.
"""

import hashlib

try:  # noqa: SIM105 - only for the type comments; MicroPython has no typing (nor contextlib)
    from typing import Any, Dict, Optional, Tuple  # noqa: F401, UP035
except ImportError:  # pragma: no cover
    pass

BLOCK = 64  # SHA-256 block size, bytes
KEY_BYTES = 16  # key length, bytes (128 bits)
KCV_BYTES = 3  # key check value: the first 3 bytes of HMAC(key, 16 zero bytes)
FV_BYTES = 8  # trip counter (4 bytes) || cycle counter (4 bytes), big-endian
CYCLE_MOD = 16  # CycleIndex is the low 4 bits of the cycle counter
CYCLE_MAX = 0xFFFFFFFF  # the last cycle of a trip (CycleCount is 32 bits)
TRIP_MAX = 0xFFFFFFFF  # the last trip under one key set (TripCounter is 32 bits)
RESERVE_CYCLES = 25  # the stored highest FV runs this far ahead (500 ms at 20 ms)
# acceptance window of a receiver, in cycles relative to its own latest cycle count:
# (past, future). A wheel ECU accepts only a command answering its latest sensor frame;
# a local accepts the targets of its latest sensor frame's cycle and of one cycle
# either side (targets may arrive before or after that sensor frame).
ACCEPT = {"command": (0, 0), "targets": (1, 1)}
# how a message's FV cycle is found
ANSWER = 0  # rebuilt from the frame's CycleIndex and the receiver's latest cycle
COUNT = 1  # the frame's own CycleCount (a freshness source's frame)
SYNC = 2  # a TripSync: FV (announced trip, 0)
# an authenticated message's layout (portable list, by index): see MessageAuth
A_SENDER = 0
A_DATA_ID = 1
A_CRC = 2  # CRC byte index
A_DLC = 3
A_SLOTS = 4  # [[receiver, offset, n_bytes, past, future], ...]
A_SKIP = 5  # byte indices outside the authenticated payload (CRC, MACs)
A_START = 6  # the FV field: CycleIndex (ANSWER), CycleCount (COUNT), TripCounter (SYNC)
A_BITS = 7
A_SOURCE = 8  # the freshness source node
A_KIND = 9
_IPAD = bytes([0x36] * BLOCK)
_OPAD = bytes([0x5C] * BLOCK)


class FreshnessError(ValueError):
    """No freshness value: the trip is unknown or a counter is at its end."""


def _xor(a, b):
    # type: (bytes, bytes) -> bytes
    return bytes([x ^ y for x, y in zip(a, b)])  # noqa: B905 - MicroPython's zip has no strict


def hmac_sha256(key, message):
    # type: (bytes, bytes) -> bytes
    """HMAC-SHA256 of ``message`` under ``key`` (RFC 2104)."""
    if len(key) > BLOCK:
        key = hashlib.sha256(key).digest()
    key = key + bytes(BLOCK - len(key))
    inner = hashlib.sha256(_xor(key, _IPAD) + message).digest()
    return hashlib.sha256(_xor(key, _OPAD) + inner).digest()


class MacKey:
    """One pair key with its HMAC keyed states computed once.

    Where ``hashlib`` objects can be copied (CPython), the SHA-256 states after the
    inner and the outer key block are kept, so a MAC hashes only the message and the
    inner digest (one block each); elsewhere (MicroPython: no ``copy``) the padded key
    blocks are kept and each MAC hashes them again (two blocks more)."""

    def __init__(self, key):
        # type: (bytes) -> None
        if len(key) != KEY_BYTES:
            raise ValueError("a key must be 16 bytes, got " + str(len(key)))
        padded = key + bytes(BLOCK - len(key))
        self.key = key
        self._inner = _xor(padded, _IPAD)
        self._outer = _xor(padded, _OPAD)
        self._inner_state = None  # type: Optional[Any]
        self._outer_state = None  # type: Optional[Any]
        inner = hashlib.sha256(self._inner)
        if hasattr(inner, "copy"):
            self._inner_state = inner
            self._outer_state = hashlib.sha256(self._outer)

    def mac(self, message, n_bytes):
        # type: (Any, int) -> bytes
        """The first ``n_bytes`` of HMAC-SHA256(key, message) (``message``: bytes-like)."""
        inner_state = self._inner_state
        outer_state = self._outer_state
        if inner_state is None or outer_state is None:
            inner = hashlib.sha256(self._inner + bytes(message)).digest()
            return hashlib.sha256(self._outer + inner).digest()[:n_bytes]
        h = inner_state.copy()
        h.update(message)
        o = outer_state.copy()
        o.update(h.digest())
        return o.digest()[:n_bytes]


def key_check_value(key):
    # type: (bytes) -> str
    """The key's check value: the first 3 bytes of HMAC-SHA256(key, 16 zero bytes), hex."""
    return hmac_sha256(key, bytes(16))[:KCV_BYTES].hex()


def _be32(v):
    # type: (int) -> bytes
    return bytes([(v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF])


def authenticated_data(data_id, fv, frame, skip):
    # type: (int, tuple, bytes, tuple) -> bytes
    """``data ID || trip || cycle || the frame's bytes except those at ``skip``
    (CRC, MACs)``; ``fv`` is ``(trip, cycle)``."""
    head = bytes([(data_id >> 8) & 0xFF, data_id & 0xFF]) + _be32(fv[0]) + _be32(fv[1])
    return head + bytes([b for i, b in enumerate(frame) if i not in skip])


class AuthBuffer:
    """The authenticated data of one message in a buffer allocated once: what
    :func:`authenticated_data` builds, filled in place by :meth:`fill` (the data ID
    written at construction, the FV and the payload's runs of kept bytes per frame)."""

    def __init__(self, data_id, dlc, skip):
        # type: (int, int, tuple) -> None
        runs = []  # type: list
        i = 0
        at = 10
        while i < dlc:
            if i in skip:
                i += 1
                continue
            j = i
            while j < dlc and j not in skip:
                j += 1
            runs.append((i, j, at))
            at += j - i
            i = j
        self.runs = tuple(runs)
        self.buf = bytearray(at)
        self.buf[0] = (data_id >> 8) & 0xFF
        self.buf[1] = data_id & 0xFF

    def fill(self, fv, frame):
        # type: (tuple, Any) -> bytearray
        """The authenticated data of ``frame`` under ``fv`` (``(trip, cycle)``), in the
        buffer (valid until the next call)."""
        buf = self.buf
        trip = fv[0]
        cycle = fv[1]
        buf[2] = (trip >> 24) & 0xFF
        buf[3] = (trip >> 16) & 0xFF
        buf[4] = (trip >> 8) & 0xFF
        buf[5] = trip & 0xFF
        buf[6] = (cycle >> 24) & 0xFF
        buf[7] = (cycle >> 16) & 0xFF
        buf[8] = (cycle >> 8) & 0xFF
        buf[9] = cycle & 0xFF
        for start, end, at in self.runs:
            buf[at:at + end - start] = frame[start:end]
        return buf


def reconstruct(latest, cycle_index):
    # type: (int, int) -> int
    """The cycle count with low 4 bits ``cycle_index`` nearest to ``latest`` (-8..+7)."""
    delta = (cycle_index - latest + 8) % CYCLE_MOD - 8
    return latest + delta


def field_value(entry, data):
    # type: (list, bytes) -> int
    """The FV field (CycleIndex, CycleCount or TripCounter) of a frame, little-endian."""
    return (int.from_bytes(data, "little") >> entry[A_START]) & ((1 << entry[A_BITS]) - 1)


class Freshness:
    """A node's freshness value manager (see the module doc).

    Non-volatile (:meth:`state`, :meth:`load`): ``trips`` (source node -> trip counter:
    a source's own, a receiver's adopted) and the bound on the highest accepted FV per
    message. Volatile (cleared by :meth:`reset`, a power-on): the latest authentic cycle
    count. ``persist_due`` is set when the state changed in a way that must reach
    non-volatile memory before the node goes on (a new trip, a bound reached): the
    runner writes it and calls :meth:`persisted`.
    """

    def __init__(self):
        # type: () -> None
        self.trips = {}  # type: Dict[str, int]
        self.highest = {}  # type: Dict[int, tuple]
        self.bound = {}  # type: Dict[int, tuple]
        self.persist_due = False
        self.latest = None  # type: Optional[int]

    def reset(self):
        # type: () -> None
        """Power-on: forget the latest cycle; the non-volatile state stays."""
        self.latest = None
        for fid in self.bound:
            if self.highest.get(fid, (-1, -1)) < self.bound[fid]:
                self.highest[fid] = self.bound[fid]

    def observe(self, cycle_count):
        # type: (int) -> None
        """The latest authentic (or own) frame's cycle count."""
        self.latest = int(cycle_count)

    def start_trip(self, source):
        # type: (str) -> int
        """A source's start-up: its next trip (stored before any frame uses it)."""
        t = self.trips.get(source, 0)
        if t >= TRIP_MAX:
            raise FreshnessError("trip counter of " + source + " is exhausted ("
                                 + str(TRIP_MAX) + "): provision new keys")
        self.trips[source] = t + 1
        self.persist_due = True
        return t + 1

    def sender_fv(self, entry, value):
        # type: (list, int) -> tuple
        """The FV a sender authenticates a frame with (``value``: its FV field);
        FreshnessError when it has none."""
        kind = entry[A_KIND]
        if kind == SYNC:
            return (value, 0)
        trip = self.trips.get(entry[A_SOURCE])
        if trip is None:
            raise FreshnessError("no trip counter of " + entry[A_SOURCE] + " yet")
        if kind == COUNT:
            cycle = value
        elif self.latest is None:
            raise FreshnessError("no cycle count yet")
        else:
            cycle = reconstruct(self.latest, value)
        if cycle < 0 or cycle > CYCLE_MAX:
            raise FreshnessError("cycle " + str(cycle) + " outside the trip's counter")
        return (trip, cycle)

    def receiver_fv(self, fid, entry, value, window):
        # type: (int, list, int, tuple) -> Optional[tuple]
        """The FV a receiver verifies with, None when the frame cannot be fresh."""
        kind = entry[A_KIND]
        stored = self.trips.get(entry[A_SOURCE])
        if kind == SYNC:
            return None if stored is not None and value < stored else (value, 0)
        if stored is None:
            return None
        if kind == COUNT:
            cycle = value
        else:
            if self.latest is None:
                return None
            cycle = reconstruct(self.latest, value)
            if cycle < self.latest - window[0] or cycle > self.latest + window[1]:
                return None
        if cycle < 0 or cycle > CYCLE_MAX:
            return None
        fv = (stored, cycle)
        top = self.highest.get(fid)
        if top is not None and fv <= top:
            return None
        return fv

    def accept(self, fid, entry, fv):
        # type: (int, list, tuple) -> None
        """A frame with FV ``fv`` passed every check: adopt a trip, raise the highest."""
        if entry[A_KIND] == SYNC:
            source = entry[A_SOURCE]
            if fv[0] > self.trips.get(source, -1):
                self.trips[source] = fv[0]
                self.persist_due = True
            return
        self.highest[fid] = fv
        b = self.bound.get(fid)
        if b is None or fv >= b:
            self.bound[fid] = (fv[0], fv[1] + RESERVE_CYCLES)
            self.persist_due = True
        if entry[A_KIND] == COUNT:
            self.latest = fv[1]

    def state(self):
        # type: () -> dict
        """The non-volatile state (JSON-ready)."""
        bound = {}
        for fid, b in self.bound.items():
            bound[str(fid)] = [b[0], b[1]]
        trips = {}
        for source, t in self.trips.items():
            trips[source] = t
        return {"trips": trips, "highest": bound}

    def load(self, state):
        # type: (dict) -> None
        """Restore :meth:`state` (a restart: nothing at or below a stored bound passes)."""
        self.trips = {}
        for source, t in state.get("trips", {}).items():
            self.trips[str(source)] = int(t)
        self.bound = {}
        self.highest = {}
        for fid, b in state.get("highest", {}).items():
            self.bound[int(fid)] = (int(b[0]), int(b[1]))
            self.highest[int(fid)] = (int(b[0]), int(b[1]))
        self.persist_due = False

    def persisted(self):
        # type: () -> None
        self.persist_due = False


class Authenticator:
    """The MAC step of one node over the layouts ``entries`` (frame id -> portable list,
    see ``A_*``): ``keys`` ``{(sender, receiver): MacKey}`` (None: MACs zero, none
    judged), ``nodes`` the receivers whose MACs it checks, ``fvm`` its
    :class:`Freshness`. The caller checks length and CRC first and redoes the CRC after
    :meth:`protect`."""

    def __init__(self, entries, keys, nodes, fvm):
        # type: (dict, Optional[dict], tuple, Freshness) -> None
        self.entries = entries
        self.keys = keys
        self.fvm = fvm
        self.verify = {}  # type: dict
        if keys is not None:
            for fid, e in entries.items():
                mine = [s for s in e[A_SLOTS] if s[0] in nodes]
                if mine:
                    self.verify[fid] = mine
        self.mac_failures = 0
        self._buffers = {}  # type: dict

    def _data(self, fid, e, fv, frame):
        # type: (int, list, tuple, Any) -> bytearray
        # the authenticated data of a frame of ``fid`` in its preallocated buffer
        b = self._buffers.get(fid)
        if b is None:
            b = self._buffers[fid] = AuthBuffer(e[A_DATA_ID], e[A_DLC], e[A_SKIP])
        return b.fill(fv, frame)

    def protect(self, fid, frame):
        # type: (int, bytes) -> bytearray
        """``frame`` with its MAC bytes filled (zeros for a receiver without a key);
        FreshnessError when a key is held but no FV can be given."""
        e = self.entries[fid]
        out = bytearray(frame)
        data = None  # type: Optional[bytearray]
        keys = self.keys
        sender = e[A_SENDER]
        for receiver, offset, n, _past, _future in e[A_SLOTS]:
            key = None if keys is None else keys.get((sender, receiver))
            if key is None:
                out[offset:offset + n] = bytes(n)
                continue
            if data is None:  # one FV and payload for every receiver's MAC
                fv = self.fvm.sender_fv(e, field_value(e, frame))
                data = self._data(fid, e, fv, frame)
            out[offset:offset + n] = key.mac(data, n)
        return out

    def check(self, fid, data):
        # type: (int, bytes) -> Optional[tuple]
        """The FV of a frame whose MACs to this node all verify, None when one fails (or
        its FV is not fresh); only for ids in :attr:`verify`, length and CRC good."""
        e = self.entries[fid]
        value = field_value(e, data)
        for receiver, offset, n, past, future in self.verify[fid]:
            fv = self.fvm.receiver_fv(fid, e, value, (past, future))
            key = self.keys.get((e[A_SENDER], receiver)) if self.keys is not None else None
            if fv is None or key is None or key.mac(self._data(fid, e, fv, data),
                                                    n) != data[offset:offset + n]:
                self.mac_failures += 1
                return None
        return fv

    def accept(self, fid, fv):
        # type: (int, tuple) -> None
        self.fvm.accept(fid, self.entries[fid], fv)


class KeyRing:
    """The pair keys one node holds: ``{(sender, receiver): MacKey}``."""

    def __init__(self, keys, name=""):
        # type: (Dict[Tuple[str, str], bytes], str) -> None
        self.name = name
        self.keys = {}  # type: Dict[Tuple[str, str], MacKey]
        for pair, key in keys.items():
            self.keys[pair] = MacKey(key)

    def get(self, sender, receiver):
        # type: (str, str) -> Optional[MacKey]
        return self.keys.get((sender, receiver))

    def pairs(self):
        # type: () -> list
        return sorted(self.keys)

    def for_nodes(self, nodes):
        # type: (tuple) -> KeyRing
        """The keys of the pairs one of ``nodes`` belongs to (what those nodes hold)."""
        ring = KeyRing({}, self.name)
        for pair, key in self.keys.items():
            if pair[0] in nodes or pair[1] in nodes:
                ring.keys[pair] = key
        return ring
