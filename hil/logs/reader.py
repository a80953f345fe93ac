"""One reader for every CAN log format: python-can's ``can.LogReader`` formats and our MCAP.

``CanLog(path)`` picks the reader by the file's suffix (``.gz`` after it is
decompressed on the fly) and gives the frames either one at a time
(:meth:`CanLog.frames`, :class:`~hil.mcap_log.RawFrame`) or as column arrays
(:meth:`CanLog.read_arrays`, :class:`~hil.mcap_log.FrameArrays`, what the timing
analysis works on). Both stream: the file is read once, front to back, never whole.

Readers: our MCAP (``/can/raw``, integer ns), a parser of its own for candump ``-L``
text (exact integer ns from the decimal text; python-can's reader gives float seconds
and is ~5x slower), MF4 bus-logging files in blocks (:mod:`hil.logs.mf4`, asammdf),
and python-can's readers for ``.blf``, ``.asc``, ``.trc``, ``.csv`` and the MF4
layouts the block reader does not take. python-can gives float seconds; they are turned
into integer ns relative to the first frame and rounded to the format's resolution, so
the float's rounding (~0.2 us at an epoch of 1.7e9 s) does not reach the figures.

Timestamps are the log's own (:attr:`LogFormat.timestamp_source` says whose clock).
A file that ends early or breaks part-way is read up to the damage; the damage is
stated in :attr:`LogInfo.stopped_early` and ``FrameArrays.status.truncated``.
"""

from __future__ import annotations

import gzip
import io
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from hil.mcap_log.reader import FrameArrays, FrameColumns, RawFrame, iter_frames, read_frame_arrays
from hil.mcap_log.records import MCAP_MAGIC, McapFormatError, ScanStatus

CAN_EFF_FLAG = 0x80000000  # candump: the id is a 29-bit id (also when written with 8 digits)
CAN_ERR_FLAG = 0x20000000  # candump: an error frame (SocketCAN error class in the id)
CANFD_BRS = 0x01  # candump FD flags nibble: bit rate switch


class LogError(ValueError):
    """A log that cannot be read at all: the message is one line for the user."""


@dataclass(frozen=True)
class LogFormat:
    """A log file format: its name, whose clock its timestamps are, their resolution."""

    name: str
    suffix: str
    timestamp_source: str
    resolution_ns: int


FORMATS: dict[str, LogFormat] = {f.suffix: f for f in (
    LogFormat("mcap", ".mcap", "log_time of the fourwics logger: host receive time (the "
              "kernel's receive stamp where the interface gives one), integer ns", 1),
    LogFormat("candump", ".log", "candump -L: host receive time of the SocketCAN socket "
              "(kernel stamp), written in us", 1_000),
    LogFormat("blf", ".blf", "BLF object time stamps: the logging interface's time (its "
              "hardware time where it has one), 1 ns or 10 us per object, from the file's "
              "start time (ms resolution)", 1),
    LogFormat("asc", ".asc", "ASC event times written by the logging tool (its measurement "
              "clock, from the 'date' line), rounded to the decimals written (6: 1 us)",
              1_000),
    LogFormat("trc", ".trc", "TRC time offsets of PCAN-View (the PEAK adapter's time), from "
              "the file's start time; 1 us in version 2.x, 100 us in 1.x", 1_000),
    LogFormat("mf4", ".mf4", "MF4 bus-logging time channel of the data logger (its own "
              "clock), from the file's start time", 1),
    LogFormat("csv", ".csv", "the timestamp column of a python-can CSV log (float seconds "
              "of whatever clock wrote it)", 1),
)}


def supported_suffixes() -> tuple[str, ...]:
    """The file suffixes :class:`CanLog` reads (each also with ``.gz`` after it)."""
    return tuple(FORMATS)


@dataclass
class LogInfo:
    """What was read: format, reader, where the timestamps come from, what was missing."""

    path: Path
    format: LogFormat
    reader: str
    compressed: bool = False
    frames_read: int = 0
    malformed_lines: int = 0
    stopped_early: str | None = None  # why reading stopped before the end of the file

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``report.source``)."""
        return {
            "path": str(self.path),
            "format": self.format.name,
            "reader": self.reader,
            "compressed": self.compressed,
            "timestamp_source": self.format.timestamp_source,
            "timestamp_resolution_ns": self.format.resolution_ns,
            "frames_read": self.frames_read,
            "malformed_lines": self.malformed_lines,
            "stopped_early": self.stopped_early,
        }


# (log_time_ns, arbitration_id, is_extended, dlc, data, channel, is_error, is_remote,
#  is_fd, bitrate_switch): what every backend yields per frame.
Row = tuple[int, int, bool, int, bytes, Any, bool, bool, bool, bool]


class CanLog:
    """A CAN log file of any supported format (see the module docstring).

    :param path: the file; its suffix names the format (``run.log``, ``x.blf.gz``).
    :raises LogError: missing file, unknown suffix, not a file of that format, or a
        reader that needs a package that is not installed.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise LogError(f"{self.path} is a folder, not a log file")
        if not self.path.is_file():
            raise LogError(f"no such file: {self.path}")
        suffixes = [s.lower() for s in self.path.suffixes]
        compressed = bool(suffixes) and suffixes[-1] == ".gz"
        suffix = (suffixes[-2] if len(suffixes) >= 2 else "") if compressed else (
            suffixes[-1] if suffixes else "")
        fmt = FORMATS.get(suffix)
        if fmt is None or (compressed and fmt.name in ("mcap", "mf4")):
            shown = "".join(self.path.suffixes) or "(none)"
            raise LogError(f"{self.path}: unknown log format {shown}; supported: "
                           f"{', '.join(supported_suffixes())} (text and BLF also .gz)")
        own = {"mcap": "fourwics MCAP reader", "candump": "fourwics candump -L parser"}
        reader = own.get(fmt.name) or f"python-can {_python_can_reader(suffix).__name__}"
        self.info = LogInfo(self.path, fmt, reader, compressed)
        if fmt.name == "mcap":
            with self.path.open("rb") as f:
                if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    raise LogError(f"{self.path} is not an MCAP file")

    @property
    def format(self) -> LogFormat:
        """The file's format."""
        return self.info.format

    # -- reading ---------------------------------------------------------------------

    def rows(self) -> Iterator[Row]:
        """Every frame as a :data:`Row` tuple, in file order (the streaming core)."""
        name = self.format.name
        if name == "mcap":
            for fr in iter_frames(self.path):
                yield (fr.log_time_ns, fr.arbitration_id, fr.is_extended, fr.dlc, fr.data,
                       fr.channel, fr.is_error_frame, fr.is_remote_frame, fr.is_fd,
                       fr.bitrate_switch)
        elif name == "candump":
            yield from self._candump_rows()
        elif name == "mf4" and (blocks := self._mf4_blocks()) is not None:
            yield from self._mf4_rows(blocks)
        else:
            yield from self._python_can_rows()

    def frames(self) -> Iterator[RawFrame]:
        """Every frame as a :class:`~hil.mcap_log.RawFrame` (publish time = log time)."""
        for t, arb, ext, dlc, data, ch, err, rtr, fd, brs in self.rows():
            yield RawFrame(t, t, arb, ext, dlc, data, ch, err, rtr, fd, brs)

    def read_arrays(self, channel_map: Mapping[str, str] | None = None) -> FrameArrays:
        """All frames as column arrays; ``channel_map`` renames log channels to bus names
        (keys are the log's channel names as text, ``"can0"``, ``"1"``).

        :raises LogError: a file that yields no frame at all because it is damaged.
        """
        if self.format.name == "mcap":
            try:
                fa = read_frame_arrays(self.path)
            except McapFormatError as exc:
                raise LogError(f"{self.path}: {exc}") from exc
            self.info.frames_read = len(fa)
            if fa.status.truncated or not fa.status.finished:
                self.info.stopped_early = (
                    f"the MCAP file was not closed cleanly: read its {fa.status.chunks} "
                    "complete chunks, the cut tail is missing")
        elif self.format.name == "mf4" and (blocks := self._mf4_blocks()) is not None:
            fa = self._mf4_arrays(blocks)
        else:
            cols = FrameColumns()
            add = cols.add
            for t, arb, ext, dlc, data, ch, err, rtr, fd, brs in self.rows():
                add(t, t, arb, ext, dlc, data, ch, err, rtr, fd, brs)
            n = len(cols.log)
            self.info.frames_read = n
            if n == 0 and self.info.stopped_early:
                raise LogError(f"{self.path}: no frame could be read "
                               f"({self.info.stopped_early})")
            status = ScanStatus(truncated=self.info.stopped_early is not None,
                                finished=self.info.stopped_early is None)
            fa = cols.build(status)
        return apply_channel_map(fa, channel_map) if channel_map else fa

    # -- backends --------------------------------------------------------------------

    def _open_binary(self) -> BinaryIO:
        if self.info.compressed:
            return gzip.open(self.path, "rb")  # type: ignore[return-value]
        return self.path.open("rb", buffering=1 << 20)

    def _candump_rows(self) -> Iterator[Row]:
        """candump ``-L`` lines: ``(SEC.USEC) IFACE ID#DATA`` (``ID##F`` CAN FD with flags
        nibble F, ``ID#R[len]`` remote, 8-digit ids 29-bit, optional ``R``/``T`` after)."""
        bad = 0
        fromhex = bytes.fromhex
        line_no = 0  # noqa: B007 - read after the loop, in the error message
        try:
            with io.TextIOWrapper(self._open_binary(), encoding="ascii",
                                  errors="replace") as text:
                for line_no, line in enumerate(text, 1):  # noqa: B007
                    parts = line.split()
                    if not parts:
                        continue
                    if not line.endswith("\n"):  # candump ends every line: this one is cut
                        self.info.stopped_early = (f"the last line ({line_no}) is cut "
                                                   "(no line end): skipped")
                        break
                    try:
                        stamp, channel, frame = parts[0], parts[1], parts[2]
                        sec, _, frac = stamp[1:-1].partition(".")
                        if stamp[0] != "(" or stamp[-1] != ")" or not sec.isdigit():
                            raise ValueError(stamp)
                        t_ns = int(sec) * 1_000_000_000 + int((frac + "000000000")[:9])
                        ident, _, payload = frame.partition("#")
                        can_id = int(ident, 16)
                        ext = len(ident) > 3
                        fd = brs = rtr = False
                        if payload[:1] == "#":
                            fd = True
                            brs = bool(int(payload[1], 16) & CANFD_BRS)
                            payload = payload[2:]
                        if payload[:1] in ("R", "r"):
                            rtr = True
                            dlc = int(payload[1:] or 0)
                            data = b""
                        else:
                            data = fromhex(payload)
                            dlc = len(data)
                    except (ValueError, IndexError):
                        bad += 1
                        continue
                    err = bool(can_id & CAN_ERR_FLAG) and ext
                    yield (t_ns, can_id & 0x1FFFFFFF, ext, dlc, data, channel, err, rtr,
                           fd, brs)
        except (OSError, EOFError) as exc:  # gzip stream cut short, read error
            self.info.stopped_early = f"read error after line {line_no}: {exc}"
        self.info.malformed_lines = bad
        if bad:
            note = f"{bad} line{'s' if bad != 1 else ''} not in candump -L form skipped"
            self.info.stopped_early = "; ".join(filter(None, (self.info.stopped_early, note)))

    def _mf4_blocks(self) -> Iterator[dict[str, np.ndarray]] | None:
        try:
            from hil.logs.mf4 import mf4_blocks

            blocks = mf4_blocks(self.path)
        except ImportError as exc:
            raise LogError(f"reading .mf4 needs asammdf ({exc}); "
                           "pip install 'fourwics[logs]'") from exc
        except Exception as exc:  # asammdf raises many kinds on a foreign or cut file
            raise LogError(f"{self.path} is not a readable MF4 file "
                           f"({type(exc).__name__}: {exc})") from exc
        if blocks is not None:
            self.info.reader = "fourwics MF4 reader (asammdf, in blocks)"
        return blocks

    def _mf4_rows(self, blocks: Iterator[dict[str, np.ndarray]]) -> Iterator[Row]:
        count = 0
        try:
            for b in blocks:
                data = b["data"]
                for t, arb, ide, n, row, ch, edl, brs in zip(
                        b["t_ns"].tolist(), b["id"].tolist(), b["ide"].tolist(),
                        b["length"].tolist(), data, b["channel"].tolist(), b["edl"].tolist(),
                        b["brs"].tolist(), strict=True):
                    yield (t, arb, ide, n, row[:n].tobytes(), ch, False, False, edl, brs)
                count += len(data)
        except Exception as exc:  # a cut or damaged file: keep what came before
            self.info.stopped_early = (f"asammdf stopped after {count} frames: "
                                       f"{type(exc).__name__}: {exc}".rstrip(": "))

    def _mf4_arrays(self, blocks: Iterator[dict[str, np.ndarray]]) -> FrameArrays:
        """The MF4 blocks straight into columns (no Python work per frame)."""
        parts: list[dict[str, np.ndarray]] = []
        try:
            for b in blocks:
                width = max(8, int(b["length"].max(initial=0)))
                parts.append({**b, "data": np.ascontiguousarray(b["data"][:, :width])})
        except Exception as exc:  # a cut or damaged file: keep what came before
            self.info.stopped_early = (f"asammdf stopped after {sum(len(p['t_ns']) for p in parts)}"
                                       f" frames: {type(exc).__name__}: {exc}".rstrip(": "))
        if not parts:
            raise LogError(f"{self.path}: no frame could be read ({self.info.stopped_early})")
        width = max(p["data"].shape[1] for p in parts)
        data = np.concatenate([np.pad(p["data"], ((0, 0), (0, width - p["data"].shape[1])))
                               for p in parts])
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "data"}
        n = cat["t_ns"].size
        chans, index = np.unique(cat["channel"], return_inverse=True)
        length = cat["length"]
        self.info.frames_read = n
        return FrameArrays(
            log_time_ns=cat["t_ns"], publish_time_ns=cat["t_ns"].copy(),
            arbitration_id=cat["id"].astype(np.uint32), is_extended=cat["ide"],
            dlc=np.minimum(length, 255).astype(np.uint8),
            length=np.minimum(length, 255).astype(np.uint8), data=data,
            channel_index=index.astype(np.int32).reshape(n),
            channels=tuple(int(c) for c in chans),
            is_error_frame=np.zeros(n, dtype=bool), is_remote_frame=np.zeros(n, dtype=bool),
            status=ScanStatus(truncated=self.info.stopped_early is not None,
                              finished=self.info.stopped_early is None),
            is_fd=cat["edl"] | (length > 8), bitrate_switch=cat["brs"])

    def _python_can_rows(self) -> Iterator[Row]:
        suffix = self.format.suffix
        reader_cls = _python_can_reader(suffix)
        res = self.format.resolution_ns
        per_s = 1e9 / res
        source: Any
        if self.info.compressed:
            mode = "rb" if suffix == ".blf" else "rt"
            source = gzip.open(self.path, mode)  # noqa: SIM115 - the reader closes it
        else:
            source = str(self.path)
        t0_s: float | None = None
        t0_ns = 0
        count = 0
        try:
            reader = reader_cls(source)
        except ImportError as exc:
            raise LogError(f"reading {suffix} needs a package that is not installed "
                           f"({exc}); pip install 'fourwics[logs]'") from exc
        except Exception as exc:  # python-can raises many kinds on a foreign file
            raise LogError(f"{self.path} is not a readable {suffix} file "
                           f"({type(exc).__name__}: {exc})") from exc
        try:
            for msg in reader:
                ts = float(msg.timestamp)
                if t0_s is None:
                    t0_s = ts
                    t0_ns = int(round(ts * per_s)) * res
                t_ns = t0_ns + int(round((ts - t0_s) * per_s)) * res
                data = bytes(msg.data) if msg.data is not None else b""
                yield (t_ns, int(msg.arbitration_id), bool(msg.is_extended_id), int(msg.dlc),
                       data, msg.channel, bool(msg.is_error_frame),
                       bool(msg.is_remote_frame), bool(msg.is_fd) or len(data) > 8,
                       bool(msg.bitrate_switch))
                count += 1
        except Exception as exc:  # a cut or damaged file: keep what came before
            self.info.stopped_early = (f"python-can stopped after {count} frames: "
                                       f"{type(exc).__name__}: {exc}".rstrip(": "))
        finally:
            reader.stop()
        if self.info.stopped_early is None and not self.info.compressed:
            self.info.stopped_early = self._cut_end(reader)

    def _cut_end(self, reader: Any) -> str | None:
        """Why the file looks cut at its end (python-can reads a cut file quietly)."""
        size = self.path.stat().st_size
        if self.format.name == "blf":
            declared = int(getattr(reader, "file_size", 0) or 0)
            if declared == 0:
                return "the BLF header gives no file size: its writer did not close it"
            if size < declared:
                return f"the BLF file is cut: {size} of the {declared} bytes its header gives"
            return None
        if self.format.name not in ("asc", "trc", "csv") or size == 0:
            return None
        with self.path.open("rb") as f:
            f.seek(max(0, size - 512))
            tail = f.read()
        if not tail.endswith(b"\n"):
            return "the last line is cut (no line end)"
        if self.format.name == "asc" and b"end triggerblock" not in tail.lower():
            return "no 'End TriggerBlock' line: the file ends early"
        return None


def _python_can_reader(suffix: str) -> Any:
    from can.io.player import MESSAGE_READERS

    cls = MESSAGE_READERS.get(suffix)
    if cls is None:  # pragma: no cover - python-can dropped a format
        raise LogError(f"this python-can cannot read {suffix} files")
    return cls


def apply_channel_map(fa: FrameArrays, channel_map: Mapping[str, str]) -> FrameArrays:
    """Rename the channels of ``fa`` (log name as text -> bus name); two log channels
    mapped to one bus become one channel."""
    names = [channel_map.get(_channel_text(c), c) for c in fa.channels]
    merged: dict[Any, int] = {}
    index = np.array([merged.setdefault(n, len(merged)) for n in names], dtype=np.int32)
    channel_index = index[fa.channel_index] if len(fa.channels) else fa.channel_index
    return replace(fa, channels=tuple(merged), channel_index=channel_index)


def _channel_text(channel: Any) -> str:
    return "" if channel is None else str(channel)


def log_channels(fa: FrameArrays) -> tuple[str, ...]:
    """The channel names of a log as text (``""`` for frames without a channel)."""
    return tuple(_channel_text(c) for c in fa.channels)


def parse_channel_map(text: str) -> dict[str, str]:
    """``"can0=chassis,can1=corner_FR"`` -> ``{"can0": "chassis", "can1": "corner_FR"}``.

    :raises ValueError: an entry without ``=`` or with an empty side, or a log channel
        named twice.
    """
    out: dict[str, str] = {}
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        log_name, sep, bus = (s.strip() for s in item.partition("="))
        if not sep or not log_name or not bus:
            raise ValueError(f"channel map entry {item!r} is not LOG_CHANNEL=BUS")
        if log_name in out:
            raise ValueError(f"channel map names {log_name!r} twice")
        out[log_name] = bus
    if not out:
        raise ValueError("empty channel map")
    return out
