"""Planned CAN bus load per system configuration, from the DBC cycle times.

A configuration is the set of nodes that transmit; a message is on the bus when its
sender is in the set. Frame length is the worst case of a classic CAN frame with an
11-bit id: ``47 + 8 n`` bits (SOF..EOF plus the 3-bit intermission) plus at most one
stuff bit per 4 bits over the ``34 + 8 n`` stuffable bits - 135 bits for 8 data bytes.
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


def worst_case_frame_bits(dlc: int) -> int:
    """Worst-case bits on the wire (incl. stuffing and intermission), classic 11-bit frame."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class BusLoad:
    """Planned load of one configuration."""

    configuration: str
    messages: tuple[str, ...]
    frames_per_s: float
    bits_per_s: float
    bitrate_bps: int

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
    bits = sum(worst_case_frame_bits(s.dlc) * 1000.0 / s.cycle_time_ms for s in specs)
    return BusLoad(configuration, tuple(s.name for s in specs), frames, bits, database.bitrate_bps)
