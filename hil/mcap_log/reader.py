"""Read CAN frames back from an MCAP log written by :class:`hil.mcap_log.McapCanWriter`.

Only the ``/can/raw`` topic is read (the decoded topics are for viewers). The reader
tolerates a file whose writer was killed: every complete chunk is returned and the cut
tail is dropped (``recover=True``, the default).
"""

from __future__ import annotations

import json
from array import array
from collections.abc import Generator, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.mcap_log.records import (
    MESSAGE_PREFIX,
    MESSAGE_PREFIX_SIZE,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_METADATA,
    OPLEN,
    McapFormatError,
    ScanStatus,
    parse_channel,
    parse_metadata,
    scan_records,
)
from hil.mcap_log.schemas import RAW_TOPIC

__all__ = [
    "FrameArrays",
    "McapFormatError",
    "RawFrame",
    "iter_frames",
    "read_frame_arrays",
    "read_metadata",
]


@dataclass(frozen=True, slots=True)
class RawFrame:
    """One logged CAN frame. Times are integer ns on the logger's clock."""

    log_time_ns: int
    publish_time_ns: int
    arbitration_id: int
    is_extended: bool
    dlc: int
    data: bytes
    channel: str | int | None
    is_error_frame: bool = False
    is_remote_frame: bool = False


_JSON = json.JSONDecoder()


def _open(path: str | Path):  # noqa: ANN202 - a binary file object
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such MCAP file: {p}")
    return p.open("rb", buffering=1 << 20)


def _raw_payloads(
    path: str | Path, status: ScanStatus, recover: bool
) -> Iterator[tuple[int, int, dict]]:
    """Yield ``(log_time_ns, publish_time_ns, json_object)`` of every /can/raw message."""
    raw_ids: set[int] = set()
    # raw_decode on str skips json.loads' encoding detection and whitespace checks.
    raw_decode = _JSON.raw_decode
    unpack = MESSAGE_PREFIX.unpack_from
    oplen = OPLEN.unpack_from
    with _open(path) as f:
        for opcode, body in scan_records(f, status, recover=recover):
            if opcode == OP_CHUNK:
                # Walk the chunk's records in place (the hot loop: one pass per frame).
                pos, end = 0, len(body)
                while pos + 9 <= end:
                    op, length = oplen(body, pos)
                    start = pos + 9
                    pos = start + length
                    if op == OP_MESSAGE:
                        cid, _seq, log_time, publish_time = unpack(body, start)
                        if cid in raw_ids:
                            text = body[start + MESSAGE_PREFIX_SIZE : pos].decode()
                            try:
                                obj = raw_decode(text)[0]
                            except ValueError:
                                if not recover:
                                    raise McapFormatError("undecodable /can/raw message") from None
                                continue
                            yield log_time, publish_time, obj
                    elif op == OP_CHANNEL:
                        _note_channel(body[start:pos], raw_ids)
            elif opcode == OP_MESSAGE:  # a message outside any chunk (other writers)
                cid, _seq, log_time, publish_time = unpack(body, 0)
                if cid in raw_ids:
                    yield log_time, publish_time, raw_decode(body[MESSAGE_PREFIX_SIZE:].decode())[0]
            elif opcode == OP_CHANNEL:
                _note_channel(body, raw_ids)


def _note_channel(body: bytes, raw_ids: set[int]) -> None:
    ch = parse_channel(body)
    if ch.topic == RAW_TOPIC:
        raw_ids.add(ch.channel_id)


def iter_frames(path: str | Path, *, recover: bool = True) -> Generator[RawFrame, None, None]:
    """Yield the frames of ``/can/raw`` in file (receive) order.

    ``recover=False`` raises McapFormatError on a file that was not closed cleanly.
    Raises FileNotFoundError for a missing file, McapFormatError for a non-MCAP file.
    """
    status = ScanStatus()
    for log_time, publish_time, d in _raw_payloads(path, status, recover):
        yield RawFrame(
            log_time,
            publish_time,
            d["id"],
            d["is_extended"],
            d["dlc"],
            bytes.fromhex(d["data"]),
            d.get("channel"),
            d.get("is_error_frame", False),
            d.get("is_remote_frame", False),
        )


@dataclass(frozen=True)
class FrameArrays:
    """Column arrays of N frames (what the timing analysis works on).

    ``data`` is ``uint8[N, width]`` zero padded (width >= 8); ``length`` holds the real
    payload length in bytes. ``channel_index`` indexes ``channels``.
    """

    log_time_ns: np.ndarray  # int64[N]
    publish_time_ns: np.ndarray  # int64[N]
    arbitration_id: np.ndarray  # uint32[N]
    is_extended: np.ndarray  # bool[N]
    dlc: np.ndarray  # uint8[N]
    length: np.ndarray  # uint8[N] payload bytes actually present (255 = more)
    data: np.ndarray  # uint8[N, width]
    channel_index: np.ndarray  # int32[N]
    channels: tuple[str | int | None, ...]
    is_error_frame: np.ndarray  # bool[N]
    is_remote_frame: np.ndarray  # bool[N]
    status: ScanStatus = field(default_factory=ScanStatus)

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])

    @staticmethod
    def from_frames(frames: Iterable[RawFrame]) -> FrameArrays:
        """Collect frames (any iterable of :class:`RawFrame`) into arrays."""
        cols = _Columns()
        for fr in frames:
            cols.add(
                fr.log_time_ns,
                fr.publish_time_ns,
                fr.arbitration_id,
                fr.is_extended,
                fr.dlc,
                fr.data,
                fr.channel,
                fr.is_error_frame,
                fr.is_remote_frame,
            )
        return cols.build(ScanStatus())


class _Columns:
    """Append-only typed columns (compact: ~30 bytes a frame), turned into numpy at the end."""

    def __init__(self) -> None:
        self.log = array("q")
        self.pub = array("q")
        self.ids = array("L")
        self.ext = array("B")
        self.dlc = array("B")
        self.length = array("B")
        self.data = bytearray()  # 8 bytes a frame, zero padded
        self.long: list[tuple[int, bytes]] = []  # (row, payload) of payloads over 8 bytes
        self.chan = array("l")
        self.err = array("B")
        self.rtr = array("B")
        self.channel_map: dict[str | int | None, int] = {}

    def add(
        self,
        log_time: int,
        publish_time: int,
        arb_id: int,
        ext: bool,
        dlc: int,
        data: bytes,
        channel: str | int | None,
        err: bool,
        rtr: bool,
    ) -> None:
        n = len(data)
        if n > 8:
            self.long.append((len(self.log), data))
            data = data[:8]
        elif n < 8:
            data = data + bytes(8 - n)
        self.data += data
        self.length.append(min(n, 255))
        self.log.append(log_time)
        self.pub.append(publish_time)
        self.ids.append(arb_id)
        self.ext.append(ext)
        self.dlc.append(dlc)
        ci = self.channel_map.get(channel)
        if ci is None:
            ci = self.channel_map[channel] = len(self.channel_map)
        self.chan.append(ci)
        self.err.append(err)
        self.rtr.append(rtr)

    def build(self, status: ScanStatus) -> FrameArrays:
        n = len(self.log)
        narrow = np.frombuffer(bytes(self.data), dtype=np.uint8).reshape(n, 8)
        if self.long:
            width = max(len(d) for _, d in self.long)
            data = np.zeros((n, width), dtype=np.uint8)
            data[:, :8] = narrow
            for row, payload in self.long:
                data[row, : len(payload)] = np.frombuffer(payload, dtype=np.uint8)
        else:
            data = narrow.copy()
        return FrameArrays(
            log_time_ns=np.frombuffer(self.log, dtype=np.int64).copy(),
            publish_time_ns=np.frombuffer(self.pub, dtype=np.int64).copy(),
            arbitration_id=np.asarray(self.ids, dtype=np.uint32).reshape(n),
            is_extended=np.asarray(self.ext, dtype=bool).reshape(n),
            dlc=np.asarray(self.dlc, dtype=np.uint8).reshape(n),
            length=np.asarray(self.length, dtype=np.uint8).reshape(n),
            data=data,
            channel_index=np.asarray(self.chan, dtype=np.int32).reshape(n),
            channels=tuple(self.channel_map),
            is_error_frame=np.asarray(self.err, dtype=bool).reshape(n),
            is_remote_frame=np.asarray(self.rtr, dtype=bool).reshape(n),
            status=status,
        )


def read_frame_arrays(path: str | Path, *, recover: bool = True) -> FrameArrays:
    """Read all ``/can/raw`` frames of a log straight into :class:`FrameArrays` (fast path)."""
    status = ScanStatus()
    cols = _Columns()
    add = cols.add
    fromhex = bytes.fromhex
    for log_time, publish_time, d in _raw_payloads(path, status, recover):
        add(
            log_time,
            publish_time,
            d["id"],
            d["is_extended"],
            d["dlc"],
            fromhex(d["data"]),
            d.get("channel"),
            d.get("is_error_frame", False),
            d.get("is_remote_frame", False),
        )
    return cols.build(status)


def read_metadata(path: str | Path, *, recover: bool = True) -> dict[str, dict[str, str]]:
    """Return the file's metadata records by name (e.g. ``"fourwics.run"``)."""
    out: dict[str, dict[str, str]] = {}
    with _open(path) as f:
        for opcode, body in scan_records(f, ScanStatus(), recover=recover, inline_chunks=False):
            if opcode == OP_METADATA:
                name, values = parse_metadata(body)
                out[name] = values
    return out
