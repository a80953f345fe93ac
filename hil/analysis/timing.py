"""Timing analysis of a CAN log against any DBC: periods, jitter, gaps, deadline misses,
E2E errors, event-chain latencies, bus load and node status - pure functions over
frames, vectorised with numpy.

Vocabulary (AUTOSAR TIMEX, see the design notes), P = the DBC ``GenMsgCycleTime``:
period = inter-arrival time; jitter = |inter-arrival - P|; a gap = an inter-arrival
over ``gap_factor`` (1.5) x P, one per interruption; deadline misses = the receive
deadlines that passed without a frame: a receiver waits ``deadline_factor`` x P after
a frame, then one more P per further deadline, so an inter-arrival ``dt`` over the
deadline misses ``floor((dt - deadline_factor P) / P) + 1`` of them.

Only the signals the analysis needs (counters, CRCs, chain signals, Status_ fields)
are extracted, by their DBC bit positions, for all frames of a message at once; CRCs
are checked with tables built from the CRC function itself (see :class:`_CrcTable`).
What the DBC says about counters and CRCs: :mod:`hil.analysis.network`.

Bus load: each frame counts its worst-case length on the wire (bit stuffing at its
maximum, intermission included: 135 bits for an 8-byte 11-bit classic frame); a CAN FD
frame counts its arbitration phase (and the end of frame) at the nominal bit rate and
its data phase (ESI, DLC, data, stuff count, CRC) at the data bit rate when it has the
bit-rate switch, so the load is an upper bound; the ``*_unstuffed`` figures are the
lower bound without dynamic stuff bits.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm import codec
from firmware_py.comm.codec import CanDatabase, MessageSpec
from firmware_py.comm.freshness import FreshnessConfig
from hil.analysis.chains import (
    ChainResult,
    ChainSpec,
    chain_latencies,
    default_chains,
    latency_summary,
)
from hil.analysis.counters import counter_steps
from hil.analysis.faults import decode_faults, fault_summary
from hil.analysis.network import FOURWICS_E2E, CrcCheck, MessageDef, Network, identify_crc
from hil.analysis.slots import slot_report
from hil.analysis.stats import p50_p99_max, percentile
from hil.mcap_log import McapFormatError, read_metadata
from hil.mcap_log.reader import FrameArrays, RawFrame

STATUS_PREFIX = "Status_"
DEFAULT_DATA_BITRATE_BPS = 2_000_000  # CAN FD data phase when neither DBC nor user says
UNKNOWN_WARN_SHARE = 0.2  # warn when more than this share of frames has unknown ids
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@dataclass(frozen=True)
class TimingConfig:
    """Parameters of the analysis.

    :param deadline_factor: a receiver's deadline after a frame, in nominal periods.
    :param gap_factor: an inter-arrival over this many nominal periods is a gap.
    :param bus_window_s: width of the bus-load windows in seconds.
    :param bitrate_bps: nominal bit rate of every channel; None takes the channel's
        DBC ``Baudrate`` (500 kbit/s when it has none).
    :param data_bitrate_bps: CAN FD data-phase bit rate; None takes the DBC's, else
        2 Mbit/s.
    :param bitrates: per bus ``(name, nominal bps)`` pairs, over ``bitrate_bps``.
    :param chain_search_periods: how far back (trigger periods) a chain match may lie;
        None: each chain's own (4 unless its file says otherwise).
    :param bus_name: the name of frames logged without a channel (python-can's
        udp_multicast gives none): the run's bus spec when known.
    """

    deadline_factor: float = 1.5
    gap_factor: float = 1.5
    bus_window_s: float = 1.0
    bitrate_bps: int | None = None
    data_bitrate_bps: int | None = None
    bitrates: tuple[tuple[str, int], ...] = ()
    chain_search_periods: float | None = None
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
    """One message's CRC, tabulated for vectorised checking.

    Any CRC is affine over GF(2) for a fixed message length: crc(x) = c ^ L(x) with L
    linear, so crc(payload) = c ^ XOR_j T_j[payload[j]] where c = crc(zeros) and
    T_j[v] = crc(v at byte j, zeros elsewhere) ^ c. The tables are filled by calling
    the CRC function itself (256 calls per payload byte) and checked against it on
    random payloads.
    """

    def __init__(self, check: CrcCheck) -> None:
        self.check = check
        n, index = check.length, check.byte_index
        zero = bytes(n)
        self.const = check.crc(zero)
        self.bytes = [j for j in range(n) if j != index]
        tables = np.zeros((n, 256), dtype=np.uint8)
        for j in self.bytes:
            tables[j] = [check.crc(zero[:j] + bytes((v,)) + zero[j + 1:]) ^ self.const
                         for v in range(256)]
        self.tables = tables
        rng = np.random.default_rng(n * 256 + index)
        probe = rng.integers(0, 256, size=(16, n), dtype=np.uint8)
        expected = [check.crc(bytes(row)) for row in probe]
        if not np.array_equal(self.compute(probe), np.asarray(expected, dtype=np.uint8)):
            raise RuntimeError(f"CRC {check.algorithm} is not affine; cannot tabulate")

    def compute(self, data: np.ndarray) -> np.ndarray:
        crc = np.full(data.shape[0], self.const, dtype=np.uint8)
        for j in self.bytes:
            crc ^= self.tables[j][data[:, j]]
        return crc

    def ok(self, data: np.ndarray) -> np.ndarray:
        return self.compute(data) == data[:, self.check.byte_index]


_CRC_TABLES: dict[CrcCheck, _CrcTable] = {}


def crc_ok(check: CrcCheck | MessageSpec, data: np.ndarray) -> np.ndarray:
    """Vectorised CRC check of frames (``uint8[N, >= length]``): bool[N].

    ``check``: a :class:`~hil.analysis.network.CrcCheck`, or a codec ``MessageSpec``
    (the fourwics E2E CRC of that message)."""
    if isinstance(check, MessageSpec):
        check = CrcCheck(FOURWICS_E2E, check.crc_byte_index, check.dlc, check.data_id, True)
    table = _CRC_TABLES.get(check)
    if table is None:
        table = _CRC_TABLES[check] = _CrcTable(check)
    return table.ok(data)


# -- per-message tracks --------------------------------------------------------------


class Track:
    """Valid frames (right length, CRC good where checked) of one message, by log time."""

    def __init__(self, md: MessageDef, times_ns: np.ndarray, data: np.ndarray) -> None:
        self.md = md
        self.times_ns = times_ns
        self.data = data
        self.period_ns: int | None = md.cycle_time_ns
        self.counter: str | None = md.counter
        self._cache: dict[str, np.ndarray] = {}

    def raw(self, signal: str) -> np.ndarray:
        values = self._cache.get(signal)
        if values is None:
            values = self._cache[signal] = extract_raw(self.data, self.md.signal(signal))
        return values

    def physical(self, signal: str) -> np.ndarray:
        sig = self.md.signal(signal)
        return self.raw(signal) * float(sig.scale) + float(sig.offset)

    def bits(self, signal: str) -> int:
        return int(self.md.signal(signal).length)

    def has_signal(self, signal: str) -> bool:
        return self.md.has_signal(signal)


def _wire_length(n: int) -> int:
    """Bytes a payload of ``n`` bytes occupies on the wire (CAN FD pads to its DLC)."""
    return next((k for k in FD_LENGTHS if k >= n), 64)


def _message_stats(
    md: MessageDef,
    times: np.ndarray,
    data: np.ndarray,
    lengths: np.ndarray,
    cfg: TimingConfig,
    t0: int,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """Stats of one message on one channel; also returns inter-arrivals and the valid mask."""
    count = int(times.size)
    nominal_ms = md.cycle_time_ms
    dt_ns = np.diff(times)
    dt_ms = dt_ns / 1e6
    stats: dict[str, Any] = {
        "frame_id": md.frame_id,
        "is_extended": md.is_extended,
        "count": count,
        "nominal_period_ms": nominal_ms,
        "first_log_time_ns": int(times[0]),
        "last_log_time_ns": int(times[-1]),
        "first_s": (int(times[0]) - t0) / 1e9,
        "last_s": (int(times[-1]) - t0) / 1e9,
    }
    period: dict[str, float | None] = {"mean": None, "std": None, "min": None, "max": None}
    if dt_ms.size:
        period = {"mean": float(dt_ms.mean()), "std": float(dt_ms.std()),
                  "min": float(dt_ms.min()), "max": float(dt_ms.max())}
    period.update(p50=percentile(dt_ms, 50), p99=percentile(dt_ms, 99))
    stats["period_ms"] = period
    if nominal_ms:
        over = dt_ms / nominal_ms
        late = over > cfg.deadline_factor
        stats["jitter_ms"] = p50_p99_max(np.abs(dt_ms - nominal_ms))
        stats["gaps"] = int(np.count_nonzero(over > cfg.gap_factor))
        stats["deadline_misses"] = int(
            np.sum(np.floor(over[late] - cfg.deadline_factor).astype(np.int64) + 1))
    else:
        stats["jitter_ms"] = p50_p99_max(np.empty(0))
        stats["gaps"] = stats["deadline_misses"] = None
    stats["longest_gap_ms"] = float(dt_ms.max()) if dt_ms.size else None

    wire = _wire_length(md.length)
    length_ok = (lengths == md.length) | (lengths == wire)
    stats["dlc_errors"] = int(np.count_nonzero(~length_ok))
    valid = length_ok.copy()
    if md.crc is None and md.crc_signal is not None:
        identify_crc(md, data, lengths)
    if md.crc is not None:
        good = np.zeros(count, dtype=bool)
        good[length_ok] = crc_ok(md.crc, data[length_ok])
        stats["crc_errors"] = int(np.count_nonzero(length_ok & ~good))
        stats["crc"] = md.crc.algorithm + ("" if md.crc.declared else " (identified)")
        valid = good
    else:
        stats["crc_errors"] = None
        stats["crc"] = md.crc_note
    if md.counter is not None:
        c = extract_raw(data[valid], md.signal(md.counter))
        tv = times[valid]
        steps = counter_steps(c, np.diff(tv), md.cycle_time_ns, md.counter_modulo)
        # Frames that arrived damaged (bad CRC/length) between two good ones were not
        # lost: they are counted as crc/dlc errors, not again as counter gaps.
        invalid_before = np.cumsum(~valid)[valid]
        missing = np.maximum(steps - 1 - np.diff(invalid_before), 0)
        stats["counter"] = md.counter
        stats["counter_gaps"] = int(np.count_nonzero(missing))
        stats["lost_frames"] = int(missing.sum())
        stats["counter_repeats"] = int(np.count_nonzero(steps == 0))
    else:
        stats["counter"] = None
        stats["counter_gaps"] = stats["lost_frames"] = stats["counter_repeats"] = None
    return stats, dt_ms, valid


# -- bus load ------------------------------------------------------------------------


def frame_bits(dlc: np.ndarray, is_extended: np.ndarray, is_remote: np.ndarray,
               is_fd: np.ndarray | None = None) -> np.ndarray:
    """Worst-case bits on the wire (stuffing and intermission in); CAN FD frames: both
    phases' bits (see :func:`fd_phase_bits` for the split)."""
    nominal, data = fd_phase_bits(dlc, is_extended, is_remote, is_fd)
    return nominal + data


def fd_phase_bits(dlc: np.ndarray, is_extended: np.ndarray, is_remote: np.ndarray,
                  is_fd: np.ndarray | None = None, *, stuffed: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(bits at the nominal rate, bits of the FD data phase) per frame, worst case.

    ``dlc`` holds payload lengths in bytes. Classic frames: all bits nominal,
    ``47 + 8 n`` (11-bit) or ``67 + 8 n`` (29-bit) plus a stuff bit per 4 of the
    ``34 + 8 n`` / ``54 + 8 n`` stuffable ones. FD frames: SOF to BRS (17 bits, 36 with
    a 29-bit id) and CRC delimiter to intermission (13) nominal; ESI, DLC and data
    (5 + 8 n, dynamically stuffed) then stuff count and CRC (4 + 17, or 4 + 21 above 16
    bytes, one fixed stuff bit per 4) in the data phase. ``stuffed=False``: no dynamic
    stuff bits (the lower bound).
    """
    length = dlc.astype(np.int64)
    # a payload longer than 8 bytes exists only on CAN FD, whatever the log's flag says
    fd = length > 8 if is_fd is None else is_fd.astype(bool) | (length > 8)
    ext = is_extended.astype(bool)
    k = 1 if stuffed else 0
    n = np.minimum(np.where(is_remote, 0, length), 8)
    classic = np.where(ext, 67 + 8 * n + k * ((54 + 8 * n - 1) // 4),
                       47 + 8 * n + k * ((34 + 8 * n - 1) // 4))
    table = np.array(FD_LENGTHS)
    padded = table[np.searchsorted(table, np.minimum(length, 64))]
    arb = np.where(ext, 36, 17)
    nominal_fd = arb + k * ((arb - 1) // 4) + 13
    crc = np.where(padded > 16, 21, 17)
    body = 5 + 8 * padded
    data_fd = body + k * (body // 4) + 4 + crc + (4 + crc + 3) // 4
    return np.where(fd, nominal_fd, classic), np.where(fd, data_fd, 0)


def _bus_load(
    fa: FrameArrays, cfg: TimingConfig, rates: Mapping[str, tuple[int, int, str]]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Per channel: ``rates[name] = (nominal bps, data bps, where the rates come from)``."""
    window_ns = int(cfg.bus_window_s * 1e9)
    t = fa.log_time_ns
    t0 = int(t.min())
    t_end = int(t.max())
    keep = ~fa.is_error_frame
    lengths = fa.length.astype(np.int64)
    nominal, data_bits = fd_phase_bits(lengths, fa.is_extended, fa.is_remote_frame, fa.is_fd)
    nominal_lo, data_lo = fd_phase_bits(lengths, fa.is_extended, fa.is_remote_frame, fa.is_fd,
                                        stuffed=False)
    brs = fa.bitrate_switch & fa.is_fd
    idx = (t - t0) // window_ns
    n_windows = int(idx.max()) + 1
    complete = max(1, (t_end - t0) // window_ns)  # trailing partial window left out
    duration_s = max((t_end - t0) / 1e9, 1e-9)
    channels: dict[str, Any] = {}
    series_out: dict[str, np.ndarray] = {}
    for ci, ch in enumerate(fa.channels):
        sel = keep & (fa.channel_index == ci)
        if not np.any(sel):
            continue
        key = cfg.bus_name if ch is None else str(ch)
        rate, data_rate, source = rates[key]
        # seconds on the wire per frame: data phase at the data rate when switched
        busy = (nominal + np.where(brs, data_bits * rate / data_rate, data_bits)) / rate
        busy_lo = (nominal_lo + np.where(brs, data_lo * rate / data_rate, data_lo)) / rate
        per_window = np.bincount(idx[sel], weights=busy[sel], minlength=n_windows)
        series = 100.0 * per_window[:complete] / cfg.bus_window_s
        mean = 100.0 * float(busy[sel].sum()) / duration_s
        entry: dict[str, Any] = {
            "bitrate_bps": rate,
            "bitrate_source": source,
            "mean_percent": mean,
            "max_percent": float(series.max()) if series.size else mean,
            "mean_percent_unstuffed": 100.0 * float(busy_lo[sel].sum()) / duration_s,
            "frames_per_s": float(np.count_nonzero(sel)) / duration_s,
            "fd_frames": int(np.count_nonzero(sel & fa.is_fd)),
            "series_percent": [round(float(x), 3) for x in series],
        }
        if entry["fd_frames"]:
            entry["data_bitrate_bps"] = data_rate
        channels[key] = entry
        series_out[key] = series
    busiest = max(channels, key=lambda k: channels[k]["mean_percent"]) if channels else None
    out: dict[str, Any] = {
        "bitrate_bps": channels[busiest]["bitrate_bps"] if busiest else None,
        "window_s": cfg.bus_window_s,
        "bits_per_frame": "worst-case stuffing, intermission included (135 for 8 bytes "
                          "classic); CAN FD data phase at the data bit rate",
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
    md = track.md
    out: dict[str, Any] = {"count": int(track.times_ns.size)}
    if md.has_signal("ComputeTimeUs"):
        out["compute_time_us"] = p50_p99_max(track.physical("ComputeTimeUs"))
    if md.has_signal("DeadlineMisses"):
        misses = track.raw("DeadlineMisses")
        out["deadline_misses_last"] = int(misses[-1]) if misses.size else None
    state_sig = md.signal("State") if md.has_signal("State") else None
    if state_sig is not None:
        states = track.raw("State")
        _, first = np.unique(states, return_index=True)  # in order of first appearance
        out["states_seen"] = [_choice_name(state_sig, int(states[i])) for i in sorted(first)]
        out["state_last"] = _choice_name(state_sig, int(states[-1])) if states.size else None
    if md.has_signal("Faults"):
        faults = track.raw("Faults")
        seen = sorted(int(v) for v in np.unique(faults) if v != 0)
        out["faults_seen"] = seen
        out["faults_or"] = int(np.bitwise_or.reduce(faults)) if faults.size else 0
        node = md.name[len(STATUS_PREFIX):]
        out["faults_decoded"] = {str(v): decode_faults(node, v) for v in seen}
        out["faults"] = fault_summary(
            node, faults, track.times_ns, t0_ns, road_ns,
            track.raw("State") if state_sig is not None else None,
            {int(k): str(v) for k, v in (state_sig.choices or {}).items()}
            if state_sig is not None else None)
    return out


ROAD_MESSAGE = "BodyImu1"  # sent by the plant every control cycle while the road runs


def road_window_ns(tracks: Mapping[str, Track]) -> tuple[int, int] | None:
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

Networks = Mapping[str | None, Network]  # bus name (None: every channel) -> network


def default_networks() -> dict[str | None, Network]:
    """Our DBC on every channel."""
    return {None: Network.load(codec.DBC_PATH)}


def _network_of(networks: Networks, channel: str) -> Network | None:
    return networks.get(channel, networks.get(None))


def _channel_rates(networks: Networks, channel: str, cfg: TimingConfig
                   ) -> tuple[int, int, str]:
    net = _network_of(networks, channel)
    per_bus = dict(cfg.bitrates)
    if channel in per_bus:
        rate, source = per_bus[channel], "--bitrate"
    elif cfg.bitrate_bps:
        rate, source = cfg.bitrate_bps, "--bitrate"
    elif net is not None and net.bitrate_bps:
        rate, source = net.bitrate_bps, f"{net.path.name} Baudrate"
    else:
        rate, source = 500_000, "default (the DBC gives none)"
    if cfg.data_bitrate_bps:
        data, dsource = cfg.data_bitrate_bps, "--data-bitrate"
    elif net is not None and net.data_bitrate_bps:
        data, dsource = net.data_bitrate_bps, f"{net.path.name} data bit rate"
    else:
        data, dsource = DEFAULT_DATA_BITRATE_BPS, "default 2 Mbit/s"
    return rate, data, f"{source}; FD data phase: {dsource}"


def analyze_arrays(
    fa: FrameArrays, db: CanDatabase | None = None, config: TimingConfig | None = None,
    *, networks: Networks | None = None, chains: Sequence[ChainSpec] | None = None,
) -> TimingResult:
    """Full analysis of frames in column form; see :func:`analyze` for the report keys.

    ``networks``: the DBC per bus (key None: every channel without its own); default
    ``db``'s file or our DBC. ``chains``: default ours (``dbc/chains.toml``) when one of
    the networks is ours, else none.
    """
    cfg = config or TimingConfig()
    if networks is None:
        networks = ({None: Network.load(db.path)} if db is not None
                    else default_networks())
    if chains is None:
        chains = default_chains() if any(n.fourwics for n in networks.values()) else ()
    n = len(fa)
    report: dict[str, Any] = {
        "frames_total": n,
        "unknown_frames": 0,
        "unknown_share": 0.0,
        "error_frames": int(np.count_nonzero(fa.is_error_frame)),
        "remote_frames": int(np.count_nonzero(fa.is_remote_frame)),
        "fd_frames": int(np.count_nonzero(fa.is_fd)),
        "duration_s": 0.0,
        "log": {
            "chunks": fa.status.chunks,
            "damaged_chunks": fa.status.damaged_chunks,
            "truncated": fa.status.truncated,
            "closed_cleanly": fa.status.finished,
        },
        "config": {
            "deadline_factor": cfg.deadline_factor,
            "gap_factor": cfg.gap_factor,
            "bus_window_s": cfg.bus_window_s,
            "chain_search_periods": cfg.chain_search_periods or "per chain",
        },
        "dbc": {("*" if k is None else k): {"path": str(v.path), "messages": len(v.messages),
                                            "fourwics": v.fourwics}
                for k, v in networks.items()},
        "channels": [cfg.bus_name if c is None else str(c) for c in fa.channels],
        "messages": {},
        "chains": {},
        "chains_skipped": [],
        "bus_load": {},
        "nodes": {},
        "unknown_ids": {},
        "absent_messages": [],
        "schedule": {},
        "warnings": [],
    }
    result = TimingResult(report)
    if n == 0:
        report["absent_messages"] = sorted({m.name for net in networks.values()
                                            for m in net.messages.values()})
        report["warnings"].append("the log holds no frames")
        return result

    ch_names = [cfg.bus_name if c is None else str(c) for c in fa.channels]
    without = [c for c in ch_names if _network_of(networks, c) is None]
    if without:
        report["warnings"].append(f"no DBC for channel{'s' if len(without) > 1 else ''} "
                                  f"{', '.join(without)}: its frames count as unknown")

    # Sort by (id, extended, channel, time) once; groups are then contiguous slices.
    usable = ~(fa.is_error_frame | fa.is_remote_frame)
    n_ch = max(len(fa.channels), 1)
    key = (fa.arbitration_id.astype(np.int64) * 2 + fa.is_extended) * n_ch + fa.channel_index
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
    per_name: dict[str, list[tuple[int, MessageDef, np.ndarray]]] = {}
    unknown: dict[str, int] = {}
    for a, b in zip(starts, ends, strict=True):
        if int(skey[a]) < 0:
            continue
        rows = order[a:b]
        ext = bool(fa.is_extended[rows[0]])
        arb = int(fa.arbitration_id[rows[0]])
        ci = int(fa.channel_index[rows[0]])
        net = _network_of(networks, ch_names[ci])
        md = net.messages.get((arb, ext)) if net is not None else None
        if md is None:
            label = f"0x{arb:08X}" if ext else f"0x{arb:03X}"
            unknown[label] = unknown.get(label, 0) + int(rows.size)
            continue
        per_name.setdefault(md.name, []).append((ci, md, rows))
    n_usable = int(np.count_nonzero(usable))
    report["unknown_frames"] = int(sum(unknown.values()))
    report["unknown_share"] = report["unknown_frames"] / n_usable if n_usable else 0.0
    report["unknown_ids"] = dict(sorted(unknown.items()))
    if report["unknown_share"] > UNKNOWN_WARN_SHARE:
        report["warnings"].append(
            f"{100 * report['unknown_share']:.0f} % of the frames have ids the DBC does not "
            f"define ({len(unknown)} ids): is it the DBC of this log and channel?")

    tracks: dict[str, Track] = {}
    for name, groups in per_name.items():
        valid_rows = []
        for ci, md, rows in groups:
            label = name if len(groups) == 1 else f"{name}@{ch_names[ci]}"
            stats, dt_ms, valid = _message_stats(
                md, t_all[rows], fa.data[rows], fa.length[rows], cfg, t0)
            stats["channel"] = ch_names[ci]
            report["messages"][label] = stats
            result.inter_arrival_ms[label] = dt_ms
            valid_rows.append(rows[valid])
        rows_v = np.concatenate(valid_rows)
        rows_v = rows_v[np.argsort(t_all[rows_v], kind="stable")]
        tracks[name] = Track(groups[0][1], t_all[rows_v], fa.data[rows_v])
    report["absent_messages"] = sorted({m.name for net in networks.values()
                                        for m in net.messages.values()} - set(per_name))

    chain_results: dict[str, dict[str, ChainResult]]
    chain_results, report["chains_skipped"] = chain_latencies(
        tracks, chains, search_periods=cfg.chain_search_periods)
    for chain, inst in chain_results.items():
        report["chains"][chain] = {w: latency_summary(r) for w, r in inst.items()}
        result.chain_latency_us[chain] = {
            w: r.latencies_ns.astype(np.float64) / 1e3 for w, r in inst.items()}

    rates = {c: _channel_rates(networks, c, cfg) for c in ch_names}
    report["bus_load"], result.bus_load_series = _bus_load(fa, cfg, rates)
    ours = next((net for net in networks.values() if net.fourwics), None)
    if ours is not None:
        report["schedule"] = _schedule(ours, tracks)

    road = road_window_ns(tracks)
    for name, track in sorted(tracks.items()):
        if name.startswith(STATUS_PREFIX):
            report["nodes"][name[len(STATUS_PREFIX):]] = _node_stats(track, t0, road)
    return result


def _schedule(net: Network, tracks: Mapping[str, Track]) -> dict[str, Any]:
    """The slot report of our time-triggered schedule (a DBC the codec accepts)."""
    from hil.can.schedule import control_period_ms, schedule_table

    try:
        database = codec.get_database(net.path)
        table, period = schedule_table(database), control_period_ms(database)
    except (ValueError, KeyError) as exc:
        return {"note": f"no schedule check: {exc}"}
    return slot_report({n: tr.times_ns for n, tr in tracks.items()}, table, period)


def analyze(
    frames: Iterable[RawFrame] | FrameArrays,
    db: CanDatabase | None = None,
    config: TimingConfig | None = None,
    *, networks: Networks | None = None, chains: Sequence[ChainSpec] | None = None,
) -> dict[str, Any]:
    """Timing report (JSON-serialisable dict) of a sequence of logged frames.

    Keys: ``messages.<name>`` (count, period_ms mean/std/min/max/p50/p99, jitter_ms
    p50/p99/max, gaps, longest_gap_ms, deadline_misses, counter_gaps, lost_frames,
    counter_repeats, crc_errors (None: no CRC checked), crc, dlc_errors, first/last
    times; ``<name>@<channel>`` when a message is on several channels),
    ``chains.<chain>.<instance>`` (latency p50/p99/max/min/mean in us, count,
    unmatched) and ``chains_skipped``, ``bus_load`` (mean/max percent and 1 s series of
    the busiest channel, and per channel with its bit rates), ``nodes.<NODE>`` (from
    Status_<NODE>), ``frames_total``, ``unknown_frames``, ``unknown_share``,
    ``unknown_ids``, ``warnings``, ``duration_s``.
    """
    fa = frames if isinstance(frames, FrameArrays) else FrameArrays.from_frames(frames)
    return analyze_arrays(fa, db, config, networks=networks, chains=chains).report


def analyze_log(
    path: str | Path, *, networks: Networks | None = None,
    chains: Sequence[ChainSpec] | None = None, config: TimingConfig | None = None,
    channel_map: Mapping[str, str] | None = None,
) -> TimingResult:
    """Read a log of any format (:class:`hil.logs.CanLog`) and analyse it.

    ``report.source`` says which reader read it, whose clock its timestamps are and
    what was missing. For our MCAP, frames without a channel are named after the run's
    bus (the log's metadata), and a bit rate in that bus spec (``pcan:...@250000``) is
    the bus-load reference.

    :raises hil.logs.LogError: a file that cannot be read at all.
    """
    from hil.can.bus import bus_bitrate
    from hil.logs import CanLog, apply_channel_map, log_channels

    log = CanLog(path)
    cfg = config or TimingConfig()
    if log.format.name == "mcap" and cfg.bus_name == TimingConfig.bus_name:
        with contextlib.suppress(McapFormatError, OSError):
            bus = read_metadata(path).get("fourwics.run", {}).get("bus")
            if bus:
                cfg = replace(cfg, bus_name=str(bus))
                if cfg.bitrate_bps is None:
                    cfg = replace(cfg, bitrate_bps=bus_bitrate(str(bus)))
    fa = log.read_arrays()
    in_log = log_channels(fa)
    if channel_map:
        fa = apply_channel_map(fa, channel_map)
    result = analyze_arrays(fa, config=cfg, networks=networks, chains=chains)
    result.report["source"] = {**log.info.as_dict(), "channels_in_log": list(in_log),
                               "channel_map": dict(channel_map or {})}
    if log.info.stopped_early:
        result.report["warnings"].insert(0, f"log incomplete: {log.info.stopped_early}")
    return result


def analyze_file(
    path: str | Path, db: CanDatabase | None = None, config: TimingConfig | None = None
) -> TimingResult:
    """:func:`analyze_log` with one DBC (``db``, default ours) on every channel."""
    networks: dict[str | None, Network] | None = (
        {None: Network.load(db.path)} if db is not None else None)
    return analyze_log(path, networks=networks, config=config)
