"""Minimal sequential MCAP record scanner used by the fast, crash-tolerant reader.

The scanner walks the data section record by record (opcode u8, length u64, body) and
stops cleanly at the first record that is cut short, so a file whose writer was killed
keeps every complete chunk readable. It parses only what the CAN reader needs: Schema,
Channel, Message, Chunk, Metadata and DataEnd (records are framed as in the MCAP spec,
https://mcap.dev/spec). Everything else is skipped by length.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

MCAP_MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_METADATA = 0x0C
OP_DATA_END = 0x0F

# Message record body prefix: channel_id u16, sequence u32, log_time u64, publish_time u64.
MESSAGE_PREFIX = struct.Struct("<HIQQ")
MESSAGE_PREFIX_SIZE = MESSAGE_PREFIX.size  # 22 bytes
OPLEN = struct.Struct("<BQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


class McapFormatError(ValueError):
    """The file is not MCAP, or a record is damaged and recovery was not requested."""


@dataclass(frozen=True)
class ChannelInfo:
    """A Channel record: ``topic`` and the ids linking messages and schema."""

    channel_id: int
    topic: str
    message_encoding: str
    schema_id: int


@dataclass
class ScanStatus:
    """What the scan met: complete chunks, and whether the file ended early or was damaged."""

    chunks: int = 0
    damaged_chunks: int = 0
    truncated: bool = False
    finished: bool = False  # a DataEnd record was reached (the writer closed the file)


def _string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n


def parse_channel(body: bytes | memoryview) -> ChannelInfo:
    cid, schema_id = struct.unpack_from("<HH", body, 0)
    topic, pos = _string(body, 4)
    encoding, pos = _string(body, pos)
    return ChannelInfo(cid, topic, encoding, schema_id)


def parse_metadata(body: bytes | memoryview) -> tuple[str, dict[str, str]]:
    name, pos = _string(body, 0)
    (map_len,) = _U32.unpack_from(body, pos)
    pos += 4
    end = pos + map_len
    out: dict[str, str] = {}
    while pos < end:
        key, pos = _string(body, pos)
        value, pos = _string(body, pos)
        out[key] = value
    return name, out


def decompress_chunk(body: bytes, *, verify_crc: bool = True) -> bytes:
    """Return the uncompressed records of a Chunk record body.

    Raises McapFormatError if the compression is unknown or the CRC does not match.
    """
    (uncompressed_size,) = _U64.unpack_from(body, 16)
    (crc,) = _U32.unpack_from(body, 24)
    compression, pos = _string(body, 28)
    (data_len,) = _U64.unpack_from(body, pos)
    pos += 8
    data = body[pos : pos + data_len]
    if len(data) != data_len:
        raise McapFormatError("chunk data shorter than its declared length")
    try:
        if compression == "zstd":
            import zstandard

            records = zstandard.ZstdDecompressor().decompress(
                data, max_output_size=uncompressed_size
            )
        elif compression == "lz4":
            import lz4.frame

            records = lz4.frame.decompress(data)
        elif compression == "":
            records = data
        else:
            raise McapFormatError(f"unsupported chunk compression {compression!r}")
    except ImportError as exc:
        raise McapFormatError(f"chunk compression {compression!r} needs {exc.name}") from exc
    except McapFormatError:
        raise
    except Exception as exc:  # the compressor libraries raise their own error types
        raise McapFormatError(f"chunk does not decompress: {exc}") from exc
    if len(records) != uncompressed_size:
        raise McapFormatError("chunk uncompressed size mismatch")
    if verify_crc and crc != 0 and zlib.crc32(records) != crc:
        raise McapFormatError("chunk CRC mismatch")
    return records


def scan_records(
    stream: BinaryIO, status: ScanStatus, *, recover: bool = True, inline_chunks: bool = True
) -> Iterator[tuple[int, bytes]]:
    """Yield ``(opcode, body)`` of every data-section record.

    A Chunk is yielded as ``(OP_CHUNK, records)`` with its records uncompressed (walk
    them with :func:`split_records`); with ``inline_chunks=False`` chunks are skipped
    unread. With ``recover`` a cut-short or damaged tail ends the scan quietly (recorded
    in ``status``); without it such a file raises McapFormatError. A file that does not
    start with the MCAP magic always raises McapFormatError.
    """
    if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        raise McapFormatError("not an MCAP file (bad magic)")
    while True:
        head = stream.read(9)
        if len(head) < 9:
            status.truncated = True
            break
        opcode, length = OPLEN.unpack(head)
        body = stream.read(length)
        if len(body) < length:
            status.truncated = True
            break
        if opcode == OP_CHUNK:
            if not inline_chunks:
                continue
            try:
                records = decompress_chunk(body)
            except McapFormatError:
                if not recover:
                    raise
                status.damaged_chunks += 1
                continue
            status.chunks += 1
            yield OP_CHUNK, records
        elif opcode in (OP_DATA_END, OP_FOOTER):
            status.finished = True
            break
        else:
            yield opcode, body
    if status.truncated and not recover:
        raise McapFormatError("MCAP file ends inside a record (writer did not close it)")


def split_records(records: bytes) -> Iterator[tuple[int, int, int]]:
    """``(opcode, start, end)`` of each record in an uncompressed chunk's records."""
    pos = 0
    end = len(records)
    while pos + 9 <= end:
        opcode, length = OPLEN.unpack_from(records, pos)
        start = pos + 9
        pos = start + length
        yield opcode, start, pos
