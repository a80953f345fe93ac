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
    "FrameColumns",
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
    is_fd: bool = False
    bitrate_switch: bool = False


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

    A frame is CAN FD when the log says so (``is_fd``) or its payload is longer than 8
    bytes (logs written before the flag was stored). ``recover=False`` raises
    McapFormatError on a file that was not closed cleanly.
    Raises FileNotFoundError for a missing file, McapFormatError for a non-MCAP file.
    """
    status = ScanStatus()
    for log_time, publish_time, d in _raw_payloads(path, status, recover):
        data = bytes.fromhex(d["data"])
        fd = d.get("is_fd", len(data) > 8)
        yield RawFrame(
            log_time,
            publish_time,
            d["id"],
            d["is_extended"],
            d["dlc"],
            data,
            d.get("channel"),
            d.get("is_error_frame", False),
            d.get("is_remote_frame", False),
            fd,
            d.get("bitrate_switch", fd),
        )


@dataclass(frozen=True)
class FrameArrays:
    """Column arrays of N frames (what the timing analysis works on).

    ``data`` is ``uint8[N, width]`` zero padded (width >= 8, up to 64 with CAN FD);
    ``length`` holds the real payload length in bytes. ``channel_index`` indexes
    ``channels``. ``is_fd``/``bitrate_switch`` default to all False.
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
    is_fd: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # bool[N]
    bitrate_switch: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def __post_init__(self) -> None:
        n = self.log_time_ns.shape[0]
        for name in ("is_fd", "bitrate_switch"):
            if getattr(self, name).shape[0] != n:
                object.__setattr__(self, name, np.zeros(n, dtype=bool))

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])

    @staticmethod
    def from_frames(frames: Iterable[RawFrame]) -> FrameArrays:
        """Collect frames (any iterable of :class:`RawFrame`) into arrays."""
        cols = FrameColumns()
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
                fr.is_fd,
                fr.bitrate_switch,
            )
        return cols.build(ScanStatus())


class FrameColumns:
    """Append-only typed columns, turned into numpy at the end.

    Compact: about 32 bytes a frame; the bytes of a payload beyond the first 8 (CAN FD)
    are appended to one flat buffer, so a log of long frames costs its payload bytes,
    not one Python object per frame.
    """

    def __init__(self) -> None:
        self.log = array("q")
        self.pub = array("q")
        self.ids = array("L")
        self.ext = array("B")
        self.dlc = array("B")
        self.length = array("B")
        self.data = bytearray()  # first 8 bytes a frame, zero padded
        self.tail = bytearray()  # payload bytes beyond 8, frame after frame
        self.tail_rows = array("q")  # row of each frame with a tail
        self.tail_len = array("B")
        self.chan = array("l")
        self.err = array("B")
        self.rtr = array("B")
        self.fd = array("B")
        self.brs = array("B")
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
        fd: bool = False,
        brs: bool = False,
    ) -> None:
        n = len(data)
        if n > 8:
            self.tail_rows.append(len(self.log))
            self.tail_len.append(min(n - 8, 255))
            self.tail += data[8:]
            self.data += data[:8]
        elif n < 8:
            self.data += data + bytes(8 - n)
        else:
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
        self.fd.append(fd)
        self.brs.append(brs)

    def _payloads(self, n: int) -> np.ndarray:
        narrow = np.frombuffer(bytes(self.data), dtype=np.uint8).reshape(n, 8)
        if not self.tail_rows:
            return narrow.copy()
        lens = np.frombuffer(self.tail_len, dtype=np.uint8).astype(np.int64)
        rows = np.frombuffer(self.tail_rows, dtype=np.int64)
        flat = np.frombuffer(bytes(self.tail), dtype=np.uint8)
        starts = np.concatenate(([0], np.cumsum(lens)[:-1]))
        data = np.zeros((n, 8 + int(lens.max())), dtype=np.uint8)
        data[:, :8] = narrow
        for size in np.unique(lens):  # one gather per tail length (few with CAN FD)
            sel = np.flatnonzero(lens == size)
            for block in np.array_split(sel, max(1, sel.size // 262_144)):
                idx = starts[block][:, None] + np.arange(int(size))
                data[rows[block], 8 : 8 + int(size)] = flat[idx]
        return data

    def build(self, status: ScanStatus) -> FrameArrays:
        n = len(self.log)
        return FrameArrays(
            log_time_ns=np.frombuffer(self.log, dtype=np.int64).copy(),
            publish_time_ns=np.frombuffer(self.pub, dtype=np.int64).copy(),
            arbitration_id=np.asarray(self.ids, dtype=np.uint32).reshape(n),
            is_extended=np.asarray(self.ext, dtype=bool).reshape(n),
            dlc=np.asarray(self.dlc, dtype=np.uint8).reshape(n),
            length=np.asarray(self.length, dtype=np.uint8).reshape(n),
            data=self._payloads(n),
            channel_index=np.asarray(self.chan, dtype=np.int32).reshape(n),
            channels=tuple(self.channel_map),
            is_error_frame=np.asarray(self.err, dtype=bool).reshape(n),
            is_remote_frame=np.asarray(self.rtr, dtype=bool).reshape(n),
            status=status,
            is_fd=np.asarray(self.fd, dtype=bool).reshape(n),
            bitrate_switch=np.asarray(self.brs, dtype=bool).reshape(n),
        )


def read_frame_arrays(path: str | Path, *, recover: bool = True) -> FrameArrays:
    """Read all ``/can/raw`` frames of a log straight into :class:`FrameArrays` (fast path)."""
    status = ScanStatus()
    cols = FrameColumns()
    add = cols.add
    fromhex = bytes.fromhex
    for log_time, publish_time, d in _raw_payloads(path, status, recover):
        data = fromhex(d["data"])
        fd = d.get("is_fd", len(data) > 8)
        add(
            log_time,
            publish_time,
            d["id"],
            d["is_extended"],
            d["dlc"],
            data,
            d.get("channel"),
            d.get("is_error_frame", False),
            d.get("is_remote_frame", False),
            fd,
            d.get("bitrate_switch", fd),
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
