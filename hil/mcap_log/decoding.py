"""Frame decoding for the MCAP writer's per-message topics.

The writer only needs a :class:`FrameDecoder`: something that names a frame's DBC
message, gives its physical signal values and says whether its CRC is right.
:class:`CodecFrameDecoder` is the project one; it goes through the project codec
(:mod:`firmware_py.comm.codec`), the single place frames are decoded.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from firmware_py.comm import codec, plan
from firmware_py.comm.codec import CanDatabase, DecodeStatus


@dataclass(frozen=True)
class DecodedFrame:
    """One frame decoded against the DBC: physical values, enumerations as numbers."""

    name: str
    signals: dict[str, float | int]
    crc_ok: bool | None  # None: the message has no CRC
    alive_counter: int | None  # None: the message has no AliveCounter
    out_of_range: tuple[str, ...] = ()


class FrameDecoder(Protocol):
    """What :class:`hil.mcap_log.McapCanWriter` needs to decode frames."""

    @property
    def database(self) -> CanDatabase:
        """The compiled DBC (message list, signal units for the schemas)."""

    @property
    def dbc_path(self) -> Path | None:
        """The DBC file the database came from (hashed into the log metadata)."""

    def decode(self, arbitration_id: int, is_extended: bool, data: bytes) -> DecodedFrame | None:
        """Decode a frame; None for an id the DBC does not know; ValueError if malformed."""


class CodecFrameDecoder:
    """:class:`FrameDecoder` over the project codec (``dbc/fourwics.dbc`` by default).

    Alive-counter sequence checks are left to the writer (it tracks them per channel).
    A frame with a bad CRC is still decoded from its bytes (for viewing) and flagged
    ``crc_ok=False``; the codec itself would hide such signals from a controller.
    """

    def __init__(self, db: CanDatabase | None = None) -> None:
        self._db = db if db is not None else codec.get_database()

    @property
    def database(self) -> CanDatabase:
        return self._db

    @property
    def dbc_path(self) -> Path | None:
        return self._db.path

    def decode(self, arbitration_id: int, is_extended: bool, data: bytes) -> DecodedFrame | None:
        if is_extended:  # the DBC defines 11-bit ids only
            return None
        result = codec.decode(arbitration_id, data, db=self._db)
        if result.status is DecodeStatus.UNKNOWN_ID:
            return None
        if result.status is DecodeStatus.BAD_DLC:
            raise ValueError(f"{result.name}: {len(data)} bytes, DBC says otherwise")
        crc_ok = result.status is not DecodeStatus.BAD_CRC
        values: dict[str, Any]
        if crc_ok:
            values = dict(result.signals)
        else:
            values = plan.decode(self._db.spec(arbitration_id).plan, data)  # no checks
        counter = values.get(codec.COUNTER_SIGNAL)
        return DecodedFrame(
            result.name,
            {k: v if isinstance(v, int | float) else float(v) for k, v in values.items()},
            crc_ok,
            None if counter is None else int(counter),
            result.out_of_range,
        )


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def project_dbc_path() -> Path:
    """The project DBC (``dbc/fourwics.dbc``) as the codec locates it."""
    return codec.DBC_PATH
