"""SecOC-style authentication of fourwics frames (portable: CPython and MicroPython).

* MAC: HMAC-SHA256 (RFC 2104, written here over ``hashlib.sha256``: MicroPython has no
  ``hmac`` module) with the 16-byte key of the sender -> receiver node pair, over
  ``data ID (2 bytes, big-endian) || freshness value (4 bytes, big-endian) || payload``.
  The payload is every byte of the frame except the CRC byte and the MAC bytes, in frame
  order. The MAC is truncated to its signal's length (32 bits in ``LocalCmd_x`` and
  ``CentralCmd_x``, 24 bits per receiver in ``CenterTargetsZ/Y``): the frame's MAC bytes
  are the first bytes of the HMAC, in order. The E2E CRC is computed after the MAC and
  covers it.
* Freshness value (FV): the full control cycle number ``k`` (``CycleCount`` of
  ``BodyPreview`` and ``WheelSensor_x``, sent in clear) of the sensor or preview frame
  the authenticated frame answers. Its low 4 bits travel in clear as ``CycleIndex``;
  :func:`reconstruct` rebuilds the rest from the node's latest known cycle count
  (:class:`Freshness`), as SecOC rebuilds a truncated FV. A receiver accepts only FVs
  inside its acceptance window around its own latest cycle count (:data:`ACCEPT`):
  a replayed frame answers an older cycle and fails, whatever its age, and a restarted
  sender needs no counter synchronisation (it learns ``k`` from the next sensor frame).
* Keys: :class:`KeyRing`, per node pair, with a key check value (KCV) each:
  :func:`key_check_value`. The key file format is in :mod:`firmware_py.comm.keys`.

Portable subset: no dataclasses, enums, f-strings or typing at runtime.
"""

import hashlib

try:  # noqa: SIM105 - only for the type comments; MicroPython has no typing (nor contextlib)
    from typing import Dict, Optional, Tuple  # noqa: F401, UP035
except ImportError:  # pragma: no cover
    pass

BLOCK = 64  # SHA-256 block size, bytes
KEY_BYTES = 16  # key length, bytes (128 bits)
KCV_BYTES = 3  # key check value: the first 3 bytes of HMAC(key, 16 zero bytes)
FV_BYTES = 4
CYCLE_MOD = 16  # CycleIndex is the low 4 bits of the freshness value
# acceptance window of a receiver, in cycles relative to its own latest cycle count:
# (past, future). A wheel ECU accepts only a command answering its latest sensor frame;
# a local accepts the targets of its latest sensor frame's cycle and of one cycle
# either side (targets may arrive before or after that sensor frame).
ACCEPT = {"command": (0, 0), "targets": (1, 1)}
_IPAD = bytes([0x36] * BLOCK)
_OPAD = bytes([0x5C] * BLOCK)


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
    """One pair key with its padded HMAC blocks computed once (two SHA-256 per MAC)."""

    def __init__(self, key):
        # type: (bytes) -> None
        if len(key) != KEY_BYTES:
            raise ValueError("a key must be 16 bytes, got " + str(len(key)))
        padded = key + bytes(BLOCK - len(key))
        self.key = key
        self._inner = _xor(padded, _IPAD)
        self._outer = _xor(padded, _OPAD)

    def mac(self, message, n_bytes):
        # type: (bytes, int) -> bytes
        """The first ``n_bytes`` of HMAC-SHA256(key, message)."""
        inner = hashlib.sha256(self._inner + message).digest()
        return hashlib.sha256(self._outer + inner).digest()[:n_bytes]


def key_check_value(key):
    # type: (bytes) -> str
    """The key's check value: the first 3 bytes of HMAC-SHA256(key, 16 zero bytes), hex."""
    return hmac_sha256(key, bytes(16))[:KCV_BYTES].hex()


def authenticated_data(data_id, fv, frame, skip):
    # type: (int, int, bytes, tuple) -> bytes
    """``data ID || FV || frame bytes except those at the indices in ``skip```` (CRC, MACs)."""
    head = bytes([(data_id >> 8) & 0xFF, data_id & 0xFF, (fv >> 24) & 0xFF, (fv >> 16) & 0xFF,
                  (fv >> 8) & 0xFF, fv & 0xFF])
    return head + bytes([b for i, b in enumerate(frame) if i not in skip])


def reconstruct(latest, cycle_index):
    # type: (int, int) -> int
    """The cycle count with low 4 bits ``cycle_index`` nearest to ``latest`` (-8..+7)."""
    delta = (cycle_index - latest + 8) % CYCLE_MOD - 8
    return latest + delta


class Freshness:
    """A node's freshness value manager: the latest control cycle count it sent or
    received (None before the first ``CycleCount`` frame)."""

    def __init__(self):
        # type: () -> None
        self.latest = None  # type: Optional[int]

    def reset(self):
        # type: () -> None
        self.latest = None

    def observe(self, cycle_count):
        # type: (int) -> None
        """The latest frame's cycle count (the last one counts, not the largest: a
        forged large count is forgotten at the next genuine frame)."""
        self.latest = int(cycle_count)

    def sender_fv(self, cycle_index):
        # type: (int) -> Optional[int]
        """The FV a sender authenticates a frame of ``cycle_index`` with (None: no
        cycle count seen yet)."""
        if self.latest is None:
            return None
        return reconstruct(self.latest, cycle_index)

    def receiver_fv(self, cycle_index, window):
        # type: (int, tuple) -> Optional[int]
        """The FV a receiver verifies with, if it lies in ``window`` (past, future)
        around the latest cycle count; None otherwise (the frame is not fresh)."""
        if self.latest is None:
            return None
        fv = reconstruct(self.latest, cycle_index)
        past, future = window
        if fv < self.latest - past or fv > self.latest + future or fv < 0:
            return None
        return fv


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
