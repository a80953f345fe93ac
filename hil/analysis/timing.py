"""Timing analysis of a CAN log: periods, jitter, deadline misses, E2E errors, event-chain
latencies, bus load and node status - pure functions over frames, vectorised with numpy.

Vocabulary (AUTOSAR TIMEX, see the design notes): period jitter = |inter-arrival -
nominal period|; a deadline miss = an inter-arrival gap over ``deadline_factor`` (1.5)
x the nominal period. Nominal periods are the DBC ``GenMsgCycleTime``.

Only the signals the analysis needs (AliveCounter, CRC, chain counters, Status_ fields)
are extracted, by their DBC bit positions, for all frames of a message at once; the CRC
is recomputed with the codec's own E2E function, tabulated (see :class:`_CrcTable`).

Bus load: each frame counts its worst-case length on the wire (bit stuffing at its
maximum, intermission included: 135 bits for an 8-byte 11-bit frame), so the load is an
upper bound; the ``*_unstuffed`` figures are the lower bound without stuffing bits.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm import codec, e2e
from firmware_py.comm.busload import (
    FD_LENGTHS,
    data_bitrate_bps,
    fd_frame_bits,
    worst_case_frame_bits,
)
from firmware_py.comm.codec import CanDatabase, MessageSpec
from firmware_py.comm.freshness import FreshnessConfig
from hil.analysis.chains import ChainResult, chain_latencies, latency_summary
from hil.analysis.faults import decode_faults, fault_summary
from hil.analysis.slots import slot_report
from hil.analysis.stats import p50_p99_max
from hil.can.schedule import control_period_ms, schedule_table
from hil.mcap_log import McapFormatError, read_metadata
from hil.mcap_log.reader import FrameArrays, RawFrame, read_frame_arrays

STATUS_PREFIX = "Status_"


@dataclass(frozen=True)
class TimingConfig:
    """Parameters of the analysis.

    :param deadline_factor: a gap over this many nominal periods is a deadline miss.
    :param bus_window_s: width of the bus-load windows in seconds.
    :param bitrate_bps: bus bit rate; None takes the DBC ``Baudrate`` (500 kbit/s).
    :param chain_search_periods: how far back (source periods) a chain match may lie.
    :param bus_name: the name of frames logged without a channel (python-can's
        udp_multicast gives none): the run's bus spec when known.
    """

    deadline_factor: float = 1.5
    bus_window_s: float = 1.0
    bitrate_bps: int | None = None
    chain_search_periods: float = 4.0
    bus_name: str = "bus"


@dataclass
class TimingResult:
    """The JSON report plus the sample arrays behind it (for plots)."""

    report: dict[str, Any]
    inter_arrival_ms: dict[str, np.ndarray] = field(default_factory=dict)
    chain_latency_us: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    bus_load_series: dict[str, np.ndarray] = field(default_factory=dict)


# -- vectorised signal extraction ----------------------------------------------------


def _signal_bits(signal: Any) -> list[tuple[int, int]]:
    """(byte, bit) of every bit of a cantools signal, least significant bit first."""
    if signal.byte_order == "little_endian":
        return [((signal.start + i) // 8, (signal.start + i) % 8) for i in range(signal.length)]
    # Motorola: ``start`` is the MSB in DBC "sawtooth" numbering; walk towards the LSB.
    bits = []
    pos = signal.start
    for _ in range(signal.length):
        bits.append((pos // 8, pos % 8))
        pos = pos + 15 if pos % 8 == 0 else pos - 1
    return bits[::-1]


def extract_raw(data: np.ndarray, signal: Any) -> np.ndarray:
    """Raw integer values (sign-extended, unscaled) of ``signal`` for every row of ``data``.

    ``data`` is ``uint8[N, width]``; ``signal`` a cantools signal. Equivalent to
    cantools decoding with ``scaling=False`` for each row, done for all rows at once.
    """
    n = data.shape[0]
    out = np.zeros(n, dtype=np.int64)
    if signal.byte_order == "little_endian" and signal.start + signal.length <= 64:
        width = data.shape[1]
        padded = data[:, :8] if width >= 8 else np.pad(data, ((0, 0), (0, 8 - width)))
        words = np.ascontiguousarray(padded).view("<u8").reshape(n)
        mask = np.uint64((1 << signal.length) - 1)
        out = ((words >> np.uint64(signal.start)) & mask).astype(np.int64)
    else:
        for k, (byte, bit) in enumerate(_signal_bits(signal)):
            out |= ((data[:, byte].astype(np.int64) >> bit) & 1) << k
    if signal.is_signed:
        sign = 1 << (signal.length - 1)
        out = np.where(out & sign, out - (1 << signal.length), out)
    return out


class _CrcTable:
    """The codec's E2E CRC of one message, tabulated for vectorised checking.

    Any CRC is affine over GF(2) for a fixed message length: crc(x) = c ^ L(x) with L
    linear, so crc(payload) = c ^ XOR_j T_j[payload[j]] where c = crc(zeros) and
    T_j[v] = crc(v at byte j, zeros elsewhere) ^ c. The tables are filled by calling
    :func:`firmware_py.comm.e2e.e2e_crc` itself (256 calls per payload byte) and checked
    against it on random payloads.
    """

    def __init__(self, spec: MessageSpec) -> None:
        self.spec = spec
        self.const, rows = e2e.e2e_crc_tables(spec.data_id, spec.dlc, spec.crc_byte_index)
        self.bytes = [j for j in range(spec.dlc) if j != spec.crc_byte_index]
        tables = np.array(rows, dtype=np.uint8)
        self.tables = tables
        rng = np.random.default_rng(spec.frame_id)
        probe = rng.integers(0, 256, size=(16, spec.dlc), dtype=np.uint8)
        expected = [e2e.e2e_crc(spec.data_id, bytes(row), spec.crc_byte_index) for row in probe]
        if not np.array_equal(self.compute(probe), np.asarray(expected, dtype=np.uint8)):
            raise RuntimeError(f"E2E CRC of {spec.name} is not affine; cannot tabulate")

    def compute(self, data: np.ndarray) -> np.ndarray:
        crc = np.full(data.shape[0], self.const, dtype=np.uint8)
        for j in self.bytes:
            crc ^= self.tables[j][data[:, j]]
        return crc

    def ok(self, data: np.ndarray) -> np.ndarray:
        return self.compute(data) == data[:, self.spec.crc_byte_index]


_CRC_TABLES: dict[tuple[int, int, int, int], _CrcTable] = {}


def crc_ok(spec: MessageSpec, data: np.ndarray) -> np.ndarray:
    """Vectorised E2E CRC check of frames of ``spec`` (``uint8[N, >=dlc]``): bool[N]."""
    key = (spec.frame_id, spec.data_id, spec.crc_byte_index, spec.dlc)
    table = _CRC_TABLES.get(key)
    if table is None:
        table = _CRC_TABLES[key] = _CrcTable(spec)
    return table.ok(data)


# -- per-message tracks --------------------------------------------------------------


class Track:
    """Valid frames (right length, CRC good) of one message, sorted by log time."""

    def __init__(self, spec: MessageSpec, times_ns: np.ndarray, data: np.ndarray) -> None:
        self.spec = spec
        self.times_ns = times_ns
        self.data = data
        self.period_ns: int | None = spec.cycle_time_ns or None
        self._cache: dict[str, np.ndarray] = {}

    def raw(self, signal: str) -> np.ndarray:
        values = self._cache.get(signal)
        if values is None:
            sig = self.spec.message.get_signal_by_name(signal)
            values = self._cache[signal] = extract_raw(self.data, sig)
        return values

    def physical(self, signal: str) -> np.ndarray:
        sig = self.spec.message.get_signal_by_name(signal)
        return self.raw(signal) * float(sig.scale) + float(sig.offset)


def _counter_steps(counters: np.ndarray, dt_ns: np.ndarray, period_ns: int | None) -> np.ndarray:
    """Counter steps between consecutive frames, unwrapping whole 16-frame turns by time.

    The 4-bit counter only gives the step mod 16; the inter-arrival time says how many
    turns were lost (delta + 16 k closest to dt / period).
    """
    delta = np.mod(np.diff(counters), codec.COUNTER_MODULO)
    if period_ns is None or period_ns <= 0:
        return delta
    expected = dt_ns / period_ns
    turns = np.maximum(np.round((expected - delta) / codec.COUNTER_MODULO), 0)
    return (delta + codec.COUNTER_MODULO * turns).astype(np.int64)


def _message_stats(
    spec: MessageSpec,
    times: np.ndarray,
    data: np.ndarray,
    lengths: np.ndarray,
    cfg: TimingConfig,
    t0: int,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray]:
    """Stats of one message on one channel; also returns inter-arrivals and the valid mask."""
    count = int(times.size)
    nominal_ms = float(spec.cycle_time_ms) if spec.cycle_time_ms else None
    dt_ns = np.diff(times)
    dt_ms = dt_ns / 1e6
    stats: dict[str, Any] = {
        "frame_id": spec.frame_id,
        "count": count,
        "nominal_period_ms": nominal_ms,
        "first_log_time_ns": int(times[0]),
        "last_log_time_ns": int(times[-1]),
        "first_s": (int(times[0]) - t0) / 1e9,
        "last_s": (int(times[-1]) - t0) / 1e9,
    }
    if dt_ms.size:
        stats["period_ms"] = {
            "mean": float(dt_ms.mean()),
            "std": float(dt_ms.std()),
            "min": float(dt_ms.min()),
            "max": float(dt_ms.max()),
        }
    else:
        stats["period_ms"] = {"mean": None, "std": None, "min": None, "max": None}
    if nominal_ms is not None:
        stats["jitter_ms"] = p50_p99_max(np.abs(dt_ms - nominal_ms))
        stats["deadline_misses"] = int(np.count_nonzero(dt_ms > cfg.deadline_factor * nominal_ms))
    else:
        stats["jitter_ms"] = p50_p99_max(np.empty(0))
        stats["deadline_misses"] = None

    length_ok = lengths == spec.dlc
    stats["dlc_errors"] = int(np.count_nonzero(~length_ok))
    good_crc = np.zeros(count, dtype=bool)
    good_crc[length_ok] = crc_ok(spec, data[length_ok])
    stats["crc_errors"] = int(np.count_nonzero(length_ok & ~good_crc))
    valid = good_crc

    counter_sig = spec.message.get_signal_by_name(codec.COUNTER_SIGNAL)
    c = extract_raw(data[valid], counter_sig)
    tv = times[valid]
    steps = _counter_steps(c, np.diff(tv), spec.cycle_time_ns or None)
    # Frames that arrived damaged (bad CRC/length) between two good ones were not lost:
    # they are counted as crc/dlc errors, not again as counter gaps.
    invalid_before = np.cumsum(~valid)[valid]
    missing = np.maximum(steps - 1 - np.diff(invalid_before), 0)
    stats["counter_gaps"] = int(np.count_nonzero(missing))
    stats["lost_frames"] = int(missing.sum())
    stats["counter_repeats"] = int(np.count_nonzero(steps == 0))
    return stats, dt_ms, valid, steps


# -- bus load ------------------------------------------------------------------------


def frame_bits(dlc: np.ndarray, is_extended: np.ndarray, is_remote: np.ndarray,
               data_ratio: float | None = None) -> np.ndarray:
    """Worst-case bits on the wire of CAN frames (stuffing and intermission in); a frame
    longer than 8 bytes is CAN FD with bit rate switch, its data phase counted as the
    nominal-rate bit times it takes (``data_ratio`` = nominal / data bit rate, default
    the DBC's)."""
    raw = np.where(is_remote, 0, dlc.astype(np.int64))
    n = np.minimum(raw, 8)
    std_table = np.array([worst_case_frame_bits(k) for k in range(9)], dtype=np.int64)
    # 29-bit frame: 67 + 8 n bits unstuffed incl. intermission, 54 + 8 n of them stuffable.
    ext = 67 + 8 * n + (54 + 8 * n - 1) // 4
    out = np.where(is_extended, ext, std_table[n]).astype(np.float64)
    fd = raw > 8
    if np.any(fd):
        if data_ratio is None:
            db = codec.get_database()
            data_ratio = db.bitrate_bps / data_bitrate_bps(db)
        lengths = np.array([k for k in FD_LENGTHS if k > 8])
        fd_bits = {k: a + b * data_ratio for k in lengths for a, b in (fd_frame_bits(k),)}
        sizes = lengths[np.searchsorted(lengths, np.minimum(raw[fd], 64))]
        out[fd] = [fd_bits[k] for k in sizes]
    return out


def unstuffed_frame_bits(
    dlc: np.ndarray, is_extended: np.ndarray, is_remote: np.ndarray
) -> np.ndarray:
    """Bits on the wire without any dynamic stuff bits (the lower bound; CAN FD's fixed
    stuff bits are always there), FD data phases as nominal-rate bit times."""
    raw = np.where(is_remote, 0, dlc.astype(np.int64))
    n = np.minimum(raw, 8)
    out = (np.where(is_extended, 67, 47) + 8 * n).astype(np.float64)
    fd = raw > 8
    if np.any(fd):
        db = codec.get_database()
        ratio = db.bitrate_bps / data_bitrate_bps(db)
        m = raw[fd]
        crc = np.where(m <= 16, 17, 21)
        out[fd] = 29 + (5 + 8 * m + 4 + crc + 1 + (4 + crc) // 4 + 1) * ratio
    return out


def _bus_load(
    fa: FrameArrays, cfg: TimingConfig, bitrate: int
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    window_ns = int(cfg.bus_window_s * 1e9)
    t = fa.log_time_ns
    t0 = int(t.min())
    t_end = int(t.max())
    keep = ~fa.is_error_frame
    bits = frame_bits(fa.dlc, fa.is_extended, fa.is_remote_frame)
    bits_lo = unstuffed_frame_bits(fa.dlc, fa.is_extended, fa.is_remote_frame)
    idx = (t - t0) // window_ns
    n_windows = int(idx.max()) + 1
    complete = max(1, (t_end - t0) // window_ns)  # trailing partial window left out
    capacity = bitrate * cfg.bus_window_s
    duration_s = max((t_end - t0) / 1e9, 1e-9)
    channels: dict[str, Any] = {}
    series_out: dict[str, np.ndarray] = {}
    for ci, ch in enumerate(fa.channels):
        sel = keep & (fa.channel_index == ci)
        if not np.any(sel):
            continue
        per_window = np.bincount(idx[sel], weights=bits[sel], minlength=n_windows)
        series = 100.0 * per_window[:complete] / capacity
        mean = 100.0 * float(bits[sel].sum()) / (bitrate * duration_s)
        mean_lo = 100.0 * float(bits_lo[sel].sum()) / (bitrate * duration_s)
        key = cfg.bus_name if ch is None else str(ch)
        channels[key] = {
            "mean_percent": mean,
            "max_percent": float(series.max()) if series.size else mean,
            "mean_percent_unstuffed": mean_lo,
            "frames_per_s": float(np.count_nonzero(sel)) / duration_s,
            "series_percent": [round(float(x), 3) for x in series],
        }
        series_out[key] = series
    busiest = max(channels, key=lambda k: channels[k]["mean_percent"]) if channels else None
    out: dict[str, Any] = {
        "bitrate_bps": bitrate,
        "window_s": cfg.bus_window_s,
        "bits_per_frame": "worst-case stuffing, intermission included (135 for 8 bytes)",
        "busiest_channel": busiest,
        "channels": channels,
    }
    if busiest is not None:
        for k in ("mean_percent", "max_percent", "mean_percent_unstuffed", "series_percent"):
            out[k] = channels[busiest][k]
    return out, series_out


# -- nodes ---------------------------------------------------------------------------


def _choice_name(signal: Any, value: int) -> str | int:
    if signal.choices and value in signal.choices:
        return str(signal.choices[value])
    return value


def _node_stats(track: Track, t0_ns: int = 0,
                road_ns: tuple[int, int] | None = None) -> dict[str, Any]:
    msg = track.spec.message
    out: dict[str, Any] = {"count": int(track.times_ns.size)}
    names = {s.name for s in msg.signals}
    if "ComputeTimeUs" in names:
        out["compute_time_us"] = p50_p99_max(track.physical("ComputeTimeUs"))
    if "DeadlineMisses" in names:
        misses = track.raw("DeadlineMisses")
        out["deadline_misses_last"] = int(misses[-1]) if misses.size else None
    if "State" in names:
        sig = msg.get_signal_by_name("State")
        states = track.raw("State")
        # In order of first appearance.
        _, first = np.unique(states, return_index=True)
        out["states_seen"] = [_choice_name(sig, int(states[i])) for i in sorted(first)]
        out["state_last"] = _choice_name(sig, int(states[-1])) if states.size else None
    if "Faults" in names:
        faults = track.raw("Faults")
        seen = sorted(int(v) for v in np.unique(faults) if v != 0)
        out["faults_seen"] = seen
        out["faults_or"] = int(np.bitwise_or.reduce(faults)) if faults.size else 0
        node = track.spec.name[len(STATUS_PREFIX):]
        out["faults_decoded"] = {str(v): decode_faults(node, v) for v in seen}
        state_sig = msg.get_signal_by_name("State") if "State" in names else None
        out["faults"] = fault_summary(
            node, faults, track.times_ns, t0_ns, road_ns,
            track.raw("State") if state_sig is not None else None,
            {int(k): str(v) for k, v in (state_sig.choices or {}).items()}
            if state_sig is not None else None)
    return out


ROAD_MESSAGE = "BodyImu1"  # sent by the plant every control cycle while the road runs


def road_window_ns(tracks: dict[str, Track]) -> tuple[int, int] | None:
    """The log times in which a node's inputs must be fresh, None without plant frames.

    From the plant's cycle frame number ``missed_cycles`` (before it, an input can not
    yet have arrived often enough to be fresh: the first round has no reports of a
    previous one) to one period after its last frame (then the plant has stopped).
    """
    track = tracks.get(ROAD_MESSAGE)
    if track is None or track.times_ns.size == 0:
        return None
    first = min(FreshnessConfig().missed_cycles, track.times_ns.size - 1)
    return int(track.times_ns[first]), int(track.times_ns[-1]) + int(track.period_ns or 0)


# -- the analysis --------------------------------------------------------------------


def analyze_arrays(
    fa: FrameArrays, db: CanDatabase | None = None, config: TimingConfig | None = None
) -> TimingResult:
    """Full analysis of frames in column form; see :func:`analyze` for the report keys."""
    cfg = config or TimingConfig()
    database = db if db is not None else codec.get_database()
    bitrate = cfg.bitrate_bps or database.bitrate_bps
    n = len(fa)
    report: dict[str, Any] = {
        "frames_total": n,
        "unknown_frames": 0,
        "error_frames": int(np.count_nonzero(fa.is_error_frame)),
        "duration_s": 0.0,
        "log": {
            "chunks": fa.status.chunks,
            "damaged_chunks": fa.status.damaged_chunks,
            "truncated": fa.status.truncated,
            "closed_cleanly": fa.status.finished,
        },
        "config": {
            "deadline_factor": cfg.deadline_factor,
            "bus_window_s": cfg.bus_window_s,
            "chain_search_periods": cfg.chain_search_periods,
        },
        "messages": {},
        "chains": {},
        "bus_load": {},
        "nodes": {},
        "unknown_ids": {},
        "absent_messages": [],
        "schedule": {},
    }
    result = TimingResult(report)
    if n == 0:
        report["absent_messages"] = [s.name for s in database.messages]
        return result

    # Sort by (id, extended, channel, time) once; groups are then contiguous slices.
    usable = ~(fa.is_error_frame | fa.is_remote_frame)
    n_ch = max(len(fa.channels), 1)
    key = (
        (fa.arbitration_id.astype(np.int64) * 2 + fa.is_extended) * n_ch + fa.channel_index
    )
    key = np.where(usable, key, -1)
    order = np.lexsort((fa.log_time_ns, key))
    t_all = fa.log_time_ns
    t0 = int(t_all.min())
    t_end = int(t_all.max())
    report["start_log_time_ns"] = t0
    report["end_log_time_ns"] = t_end
    report["duration_s"] = (t_end - t0) / 1e9

    skey = key[order]
    bounds = np.flatnonzero(np.diff(skey)) + 1
    starts = np.concatenate(([0], bounds))
    ends = np.concatenate((bounds, [n]))

    # Group slices per message name (a message may appear on several channels).
    per_name: dict[str, list[tuple[int, np.ndarray]]] = {}
    unknown: dict[str, int] = {}
    for a, b in zip(starts, ends, strict=True):
        k = int(skey[a])
        if k < 0:
            continue
        rows = order[a:b]
        ext = bool(fa.is_extended[rows[0]])
        arb = int(fa.arbitration_id[rows[0]])
        spec = None if ext else database.by_id.get(arb)
        if spec is None:
            label = f"0x{arb:08X}" if ext else f"0x{arb:03X}"
            unknown[label] = unknown.get(label, 0) + int(rows.size)
            continue
        per_name.setdefault(spec.name, []).append((int(fa.channel_index[rows[0]]), rows))
    report["unknown_frames"] = int(sum(unknown.values()))
    report["unknown_ids"] = unknown

    tracks: dict[str, Track] = {}
    for name, groups in per_name.items():
        spec = database.by_name[name]
        valid_rows = []
        for ci, rows in groups:
            label = name if len(groups) == 1 else f"{name}@{fa.channels[ci]}"
            stats, dt_ms, valid, _ = _message_stats(
                spec, t_all[rows], fa.data[rows], fa.length[rows], cfg, t0
            )
            stats["channel"] = fa.channels[ci]
            report["messages"][label] = stats
            result.inter_arrival_ms[label] = dt_ms
            valid_rows.append(rows[valid])
        rows_v = np.concatenate(valid_rows)
        rows_v = rows_v[np.argsort(t_all[rows_v], kind="stable")]
        tracks[name] = Track(spec, t_all[rows_v], fa.data[rows_v])
    report["absent_messages"] = [s.name for s in database.messages if s.name not in per_name]

    chains: dict[str, dict[str, ChainResult]] = chain_latencies(
        tracks, search_periods=cfg.chain_search_periods
    )
    for chain, wheels in chains.items():
        report["chains"][chain] = {w: latency_summary(r) for w, r in wheels.items()}
        result.chain_latency_us[chain] = {
            w: r.latencies_ns.astype(np.float64) / 1e3 for w, r in wheels.items()
        }

    report["bus_load"], result.bus_load_series = _bus_load(fa, cfg, bitrate)
    report["schedule"] = slot_report({n: tr.times_ns for n, tr in tracks.items()},
                                     schedule_table(database), control_period_ms(database))

    road = road_window_ns(tracks)
    for name, track in sorted(tracks.items()):
        if name.startswith(STATUS_PREFIX):
            report["nodes"][name[len(STATUS_PREFIX) :]] = _node_stats(track, t0, road)
    return result


def analyze(
    frames: Iterable[RawFrame] | FrameArrays,
    db: CanDatabase | None = None,
    config: TimingConfig | None = None,
) -> dict[str, Any]:
    """Timing report (JSON-serialisable dict) of a sequence of logged frames.

    Keys: ``messages.<name>`` (count, period_ms mean/std/min/max, jitter_ms p50/p99/max,
    deadline_misses, counter_gaps, lost_frames, counter_repeats, crc_errors, dlc_errors,
    first/last times; ``<name>@<channel>`` when a message is on several channels),
    ``chains.<chain>.<wheel>`` (latency p50/p99/max/min/mean in us, count, unmatched),
    ``bus_load`` (mean/max percent and 1 s series of the busiest channel, and per
    channel), ``nodes.<NODE>`` (from Status_<NODE>), ``frames_total``,
    ``unknown_frames``, ``duration_s``.
    """
    fa = frames if isinstance(frames, FrameArrays) else FrameArrays.from_frames(frames)
    return analyze_arrays(fa, db, config).report


def analyze_file(
    path: str | Path, db: CanDatabase | None = None, config: TimingConfig | None = None
) -> TimingResult:
    """Read ``/can/raw`` of an MCAP log (recovering a cut file) and analyse it.

    Frames without a channel are named after the run's bus (the log's metadata), and
    a bit rate in that bus spec (``pcan:...@250000``) is the bus-load reference."""
    from hil.can.bus import bus_bitrate

    cfg = config or TimingConfig()
    if cfg.bus_name == TimingConfig.bus_name:
        with contextlib.suppress(McapFormatError, OSError):
            bus = read_metadata(path).get("fourwics.run", {}).get("bus")
            if bus:
                cfg = replace(cfg, bus_name=str(bus))
                if cfg.bitrate_bps is None:
                    cfg = replace(cfg, bitrate_bps=bus_bitrate(str(bus)))
    return analyze_arrays(read_frame_arrays(path), db, cfg)
