"""Planned CAN bus load per system configuration, from the DBC cycle times.

A configuration is the set of nodes that transmit; a message is on the bus when its
sender is in the set. Frame lengths are worst cases with an 11-bit id:

* classic CAN (8-byte frames): ``47 + 8 n`` bits (SOF..EOF plus the 3-bit
  intermission) plus at most one stuff bit per 4 bits over the ``34 + 8 n`` stuffable
  bits - 135 bits for 8 data bytes, all at the nominal rate (``Baudrate``);
* CAN FD with bit rate switch (the 12- and 20-byte frames): the arbitration phase
  (SOF, ID, RRS, IDE, FDF, res, BRS: 17 bits, with at most 4 stuff bits) and the tail
  (ACK slot and delimiter, EOF, intermission: 12 bits) at the nominal rate; the data
  phase (ESI, DLC, data with dynamic stuff bits, the stuff count and CRC-17 (up to 16
  bytes) or CRC-21 with their fixed stuff bits, CRC delimiter) at the data rate
  (``BaudrateCANFD``): 33 + 154 bits for 12 bytes, 33 + 239 for 20.

Load is the fraction of time the bus is busy; ``bits_per_s`` counts data-phase bits as
the nominal-rate bit times they take.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_py.comm.codec import CanDatabase, MessageSpec, get_database
from firmware_py.ecu.table import transmitting_dbc_nodes

# Transmitting DBC nodes per controller configuration, from the node table; "all" is
# every message of the DBC at once (not a real configuration; an upper bound).
CONFIGURATIONS: dict[str, frozenset[str]] = {
    "4wics": transmitting_dbc_nodes("4wics"),
    "centralized": transmitting_dbc_nodes("centralized"),
    "all": transmitting_dbc_nodes(None),
}


FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
FD_DATA_BITRATE_ATTRIBUTE = "BaudrateCANFD"
_FD_ARBITRATION_BITS = 17  # SOF, 11-bit id, RRS, IDE, FDF, res, BRS
_FD_TAIL_BITS = 12  # ACK slot, ACK delimiter, 7-bit EOF, 3-bit intermission


def worst_case_frame_bits(dlc: int) -> int:
    """Worst-case bits on the wire (incl. stuffing and intermission), classic 11-bit frame."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def fd_frame_bits(n_bytes: int) -> tuple[int, int]:
    """Worst-case bits of a CAN FD frame with bit rate switch (11-bit id):
    ``(nominal-rate bits, data-rate bits)``."""
    if n_bytes not in FD_LENGTHS:
        raise ValueError(f"CAN FD length must be one of {FD_LENGTHS}, got {n_bytes}")
    dynamic = _FD_ARBITRATION_BITS + 5 + 8 * n_bytes  # ... + ESI, DLC, data
    stuff = (dynamic - 1) // 4  # at most one per 4 bits after the first
    stuff_arbitration = (_FD_ARBITRATION_BITS - 1) // 4
    crc = 17 if n_bytes <= 16 else 21
    fixed = 1 + (4 + crc) // 4  # before the stuff count, then after every 4 bits
    data = 5 + 8 * n_bytes + (stuff - stuff_arbitration) + 4 + crc + fixed + 1
    return _FD_ARBITRATION_BITS + stuff_arbitration + _FD_TAIL_BITS, data


def data_bitrate_bps(db: CanDatabase) -> int:
    """The DBC's CAN FD data-phase bit rate (``BaudrateCANFD``; the nominal rate if unset)."""
    attrs = db.db.dbc.attributes if db.db.dbc is not None else {}
    a = attrs.get(FD_DATA_BITRATE_ATTRIBUTE)
    return int(a.value) if a is not None else db.bitrate_bps


def frame_time_s(spec: MessageSpec, bitrate_bps: int, data_bitrate: int) -> float:
    """Worst-case time (s) one frame of ``spec`` occupies the bus."""
    if spec.message.is_fd:
        nominal, data = fd_frame_bits(spec.dlc)
        return nominal / bitrate_bps + data / data_bitrate
    return worst_case_frame_bits(spec.dlc) / bitrate_bps


@dataclass(frozen=True)
class BusLoad:
    """Planned load of one configuration."""

    configuration: str
    messages: tuple[str, ...]
    frames_per_s: float
    bits_per_s: float  # nominal-rate bit times per second (data-phase bits scaled)
    bitrate_bps: int
    data_bitrate_bps: int = 0  # CAN FD data phase

    @property
    def load(self) -> float:
        """Fraction of the bit rate used (0..1)."""
        return self.bits_per_s / self.bitrate_bps


def messages_in(configuration: str, db: CanDatabase | None = None) -> tuple[MessageSpec, ...]:
    """Messages whose sender transmits in ``configuration`` (sorted by frame id)."""
    if configuration not in CONFIGURATIONS:
        raise ValueError(
            f"unknown configuration {configuration!r}; choose from {', '.join(CONFIGURATIONS)}"
        )
    active = CONFIGURATIONS[configuration]
    database = db if db is not None else get_database()
    return tuple(s for s in database.messages if set(s.senders) & active)


def bus_load(configuration: str, db: CanDatabase | None = None) -> BusLoad:
    """Worst-case planned bus load of ``configuration`` at the DBC bit rate."""
    database = db if db is not None else get_database()
    specs = messages_in(configuration, database)
    frames = sum(1000.0 / s.cycle_time_ms for s in specs)
    rate, data_rate = database.bitrate_bps, data_bitrate_bps(database)
    busy_s = sum(frame_time_s(s, rate, data_rate) * 1000.0 / s.cycle_time_ms for s in specs)
    return BusLoad(configuration, tuple(s.name for s in specs), frames, busy_s * rate, rate,
                   data_rate)
