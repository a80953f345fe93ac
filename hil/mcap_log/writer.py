"""MCAP writer for CAN frames: ``/can/raw`` plus one decoded topic per DBC message.

Crash safety: messages are grouped into compressed chunks; a chunk is handed to the
operating system with one unbuffered ``write`` as soon as it is complete (size
``chunk_size`` bytes reached, or ``flush_interval_s`` of log time since the last one), so
a process that dies (even by SIGKILL) loses at most the chunk it was filling. The
summary section and footer are only written by :meth:`McapCanWriter.close`; a file
without them is read back by :func:`hil.mcap_log.iter_frames` (``recover=True``).
"""

from __future__ import annotations

import json
import math
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mcap.writer import CompressionType, Writer

from firmware_py.comm.codec import DecodeStatus, RxCounters, counter_status
from hil.mcap_log.decoding import FrameDecoder, file_sha256, project_dbc_path
from hil.mcap_log.schemas import (
    DECODED_TOPIC_PREFIX,
    RAW_SCHEMA_NAME,
    RAW_TOPIC,
    message_schema,
    raw_payload,
    raw_schema,
)

RUN_METADATA_NAME = "fourwics.run"
NO_E2E = "no_e2e"  # e2e_status of a message without CRC and AliveCounter signals
PROFILE = ""  # no standard MCAP profile for CAN
LIBRARY = "fourwics hil.mcap_log"

Compression = Literal["zstd", "lz4", "none"]


def available_compression() -> Compression:
    """The best chunk compression installed: zstd, else lz4, else none."""
    try:
        import zstandard  # noqa: F401

        return "zstd"
    except ImportError:
        pass
    try:
        import lz4.frame  # noqa: F401

        return "lz4"
    except ImportError:
        return "none"


def seconds_to_ns(timestamp_s: float) -> int:
    """Float seconds (python-can ``Message.timestamp``) to integer ns.

    Splits whole seconds from the fraction first so that epoch-sized values keep every
    nanosecond the float holds (``int(t * 1e9)`` would round the product instead).
    """
    if not math.isfinite(timestamp_s):
        raise ValueError(f"timestamp {timestamp_s!r} is not finite")
    whole = math.floor(timestamp_s)
    return int(whole) * 1_000_000_000 + round((timestamp_s - whole) * 1e9)


class _DirectFile:
    """Unbuffered binary file for the mcap Writer: every write goes straight to the OS."""

    def __init__(self, path: Path, fsync: bool) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0
        self._fsync = fsync

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class WriterStats:
    """Counts kept by the writer (frames, not MCAP messages)."""

    frames: int = 0
    decoded: int = 0
    unknown: int = 0  # id not in the DBC: raw only
    malformed: int = 0  # known id but undecodable (short payload, ...): raw only
    crc_errors: int = 0
    dropped_after_close: int = 0


class McapCanWriter:
    """Log CAN frames to an MCAP file (see module docstring for the layout and safety).

    :param path: output file (overwritten).
    :param metadata: run configuration, stored as the ``fourwics.run`` metadata record
        (string keys and values); the writer adds ``dbc_sha256`` and ``dbc_path``.
    :param decoder: decodes frames for the ``/can/<Message>`` topics; None logs raw only.
    :param chunk_size: uncompressed bytes per chunk.
    :param compression: ``"zstd"``, ``"lz4"``, ``"none"`` or None for the best installed.
    :param flush_interval_s: close the chunk being filled after this much log time, so a
        crash loses at most about this much data even at low frame rates.
    :param fsync: fsync after every chunk (survives power loss, not only process death).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: dict[str, str] | None = None,
        decoder: FrameDecoder | None = None,
        chunk_size: int = 1 << 20,
        compression: Compression | None = None,
        flush_interval_s: float = 1.0,
        fsync: bool = False,
    ) -> None:
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be positive, got {flush_interval_s}")
        meta = dict(metadata or {})
        for key, value in meta.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise ValueError(f"metadata must map str to str, got {key!r}: {value!r}")
        comp = compression or available_compression()
        ctype = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE}.get(comp)
        if ctype is None:
            raise ValueError(f"unknown compression {comp!r} (zstd, lz4 or none)")

        self.path = Path(path)
        self.stats = WriterStats()
        self.compression: Compression = comp
        self._decoder = decoder
        self._lock = threading.Lock()
        self._closed = False
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._chunk_start_ns: int | None = None
        self._file = _DirectFile(self.path, fsync)
        try:
            self._mcap = Writer(
                self._file,  # type: ignore[arg-type]  # duck-typed stream
                chunk_size=chunk_size,
                compression=ctype,
            )
        except Exception as exc:
            self._file.close()
            raise ValueError(f"compression {comp!r} is not available: {exc}") from exc
        self._mcap.start(profile=PROFILE, library=LIBRARY)

        dbc_path = decoder.dbc_path if decoder is not None else project_dbc_path()
        if dbc_path is not None and Path(dbc_path).is_file():
            meta["dbc_sha256"] = file_sha256(Path(dbc_path))
            meta["dbc_path"] = str(dbc_path)
        meta.setdefault("compression", comp)
        # A top-level record written immediately: it survives any later crash.
        self._mcap.add_metadata(RUN_METADATA_NAME, meta)
        self.metadata = meta

        raw_schema_id = self._mcap.register_schema(RAW_SCHEMA_NAME, "jsonschema", raw_schema())
        self._raw_channel = self._mcap.register_channel(RAW_TOPIC, "json", raw_schema_id)
        self._raw_seq = 0
        self._topic_channels: dict[str, int] = {}  # message name -> mcap channel id
        self._topic_seq: dict[int, int] = {}
        self._rx_counters: dict[str | int | None, RxCounters] = {}
        self._channel_json: dict[str | int | None, str] = {}
        self._messages_by_name = (
            {s.name: s.message for s in decoder.database.messages} if decoder is not None else {}
        )

    # -- writing ---------------------------------------------------------------------

    def write_message(
        self, msg: Any, *, publish_time_ns: int | None = None, log_time_ns: int | None = None
    ) -> None:
        """Log a python-can ``Message``; ``log_time`` defaults to ``msg.timestamp``."""
        if log_time_ns is None:
            log_time_ns = seconds_to_ns(msg.timestamp)
        self.write_frame(
            msg.arbitration_id,
            bytes(msg.data),
            log_time_ns=log_time_ns,
            publish_time_ns=publish_time_ns,
            is_extended=bool(msg.is_extended_id),
            dlc=msg.dlc,
            channel=msg.channel,
            is_error_frame=bool(msg.is_error_frame),
            is_remote_frame=bool(msg.is_remote_frame),
            is_fd=bool(msg.is_fd),
        )

    def write_frame(
        self,
        arbitration_id: int,
        data: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        is_extended: bool = False,
        dlc: int | None = None,
        channel: str | int | None = None,
        is_error_frame: bool = False,
        is_remote_frame: bool = False,
        is_fd: bool | None = None,
    ) -> None:
        """Log one frame. ``publish_time_ns`` (send time) defaults to ``log_time_ns``;
        ``is_fd`` defaults to a payload longer than 8 bytes.

        Unknown or malformed frames go to ``/can/raw`` only and are counted in
        :attr:`stats`; they never raise. Frames after :meth:`close` are dropped (counted).
        """
        if log_time_ns < 0 or (publish_time_ns is not None and publish_time_ns < 0):
            raise ValueError("log/publish times must be non-negative ns")
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        data = bytes(data)
        n_dlc = len(data) if dlc is None else dlc
        with self._lock:
            if self._closed:
                self.stats.dropped_after_close += 1
                return
            self.stats.frames += 1
            cj = self._channel_json.get(channel)
            if cj is None:
                cj = self._channel_json[channel] = json.dumps(channel)
            payload = raw_payload(
                arbitration_id, is_extended, n_dlc, data, cj, is_error_frame, is_remote_frame,
                len(data) > 8 if is_fd is None else is_fd,
            )
            self._mcap.add_message(
                self._raw_channel, log_time_ns, payload, pub, self._raw_seq & 0xFFFFFFFF
            )
            self._raw_seq += 1
            if self._decoder is not None and not (is_error_frame or is_remote_frame):
                self._write_decoded(arbitration_id, is_extended, data, channel, log_time_ns, pub)
            self._maybe_flush(log_time_ns)

    def _write_decoded(
        self,
        arbitration_id: int,
        is_extended: bool,
        data: bytes,
        channel: str | int | None,
        log_time_ns: int,
        pub: int,
    ) -> None:
        assert self._decoder is not None
        try:
            decoded = self._decoder.decode(arbitration_id, is_extended, data)
        except Exception:  # a malformed frame must never stop the logger
            self.stats.malformed += 1
            return
        if decoded is None:
            self.stats.unknown += 1
            return
        self.stats.decoded += 1
        record: dict[str, Any] = dict(decoded.signals)
        delta: int | None = None
        if decoded.alive_counter is not None and decoded.crc_ok is not False:
            # Like a receiver (the codec's RxCounters), trust a counter only from a frame
            # whose CRC is good; one counter state per channel
            rx = self._rx_counters.get(channel)
            if rx is None:
                rx = self._rx_counters[channel] = RxCounters()
            delta = rx.check(arbitration_id, decoded.alive_counter)
        if decoded.crc_ok is False:
            self.stats.crc_errors += 1
            status = DecodeStatus.BAD_CRC.value
        elif decoded.out_of_range:
            status = DecodeStatus.OUT_OF_RANGE.value
        elif decoded.crc_ok is None and decoded.alive_counter is None:
            status = NO_E2E
        else:
            status = counter_status(delta)
        record["e2e_crc_ok"] = decoded.crc_ok
        record["e2e_counter_delta"] = delta
        record["e2e_status"] = status
        cid = self._topic_channels.get(decoded.name)
        if cid is None:
            cid = self._register_topic(decoded.name)
        seq = self._topic_seq[cid]
        self._topic_seq[cid] = seq + 1
        body = json.dumps(record, separators=(",", ":")).encode()
        self._mcap.add_message(cid, log_time_ns, body, pub, seq & 0xFFFFFFFF)

    def _register_topic(self, name: str) -> int:
        msg = self._messages_by_name.get(name)
        schema = message_schema(msg) if msg is not None else b"{}"
        sid = self._mcap.register_schema(f"fourwics.{name}", "jsonschema", schema)
        cid = self._mcap.register_channel(DECODED_TOPIC_PREFIX + name, "json", sid)
        self._topic_channels[name] = cid
        self._topic_seq[cid] = 0
        return cid

    def _maybe_flush(self, log_time_ns: int) -> None:
        if self._chunk_start_ns is None:
            self._chunk_start_ns = log_time_ns
        elif abs(log_time_ns - self._chunk_start_ns) >= self._flush_interval_ns:
            self._mcap.flush()
            self._chunk_start_ns = None

    # -- lifecycle -------------------------------------------------------------------

    def flush_if_older(self, now_ns: int) -> bool:
        """Close the chunk being filled if its first frame is ``flush_interval_s`` older
        than ``now_ns`` (same clock as the log times): a quiet bus loses no more either.
        True if it flushed."""
        with self._lock:
            start = self._chunk_start_ns
            if self._closed or start is None or now_ns - start < self._flush_interval_ns:
                return False
            self._mcap.flush()
            self._chunk_start_ns = None
            return True

    def flush(self) -> None:
        """Close the chunk being filled and hand it to the OS now."""
        with self._lock:
            if not self._closed:
                self._mcap.flush()
                self._chunk_start_ns = None

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._mcap.finish()
                self._file.flush()
            finally:
                self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> McapCanWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - last resort, close() is the API
        f = getattr(self, "_file", None)
        if f is not None and not getattr(self, "_closed", True):
            f.close()
