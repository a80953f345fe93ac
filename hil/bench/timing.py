"""Benchmark of the MCAP writer and the timing analysis on a synthetic one-hour-class log.

``fourwics bench-hil --writer-frames 3000000`` (:func:`run`) writes a
synthetic log of the 4WICS configuration (every 20 ms message of the centre, local,
wheel and body nodes plus the 500 ms Status_ frames, counters rolling, chain counters
consistent, CRCs valid, small jitter) and reports frames/s of writing and analysing.

Frames are encoded by the codec once per message and counter value (16 templates per
message), then replayed: encoding every frame would dominate the benchmark.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.comm import codec
from firmware_py.comm.busload import messages_in
from hil.mcap_log import CodecFrameDecoder, McapCanWriter, read_frame_arrays

_CHAIN_COUNTERS = ("TargetCounter", "SensorCounter", "CmdCounter")
_PHASE_ORDER = (
    "WheelSensor", "BodyImu", "BodyPreview", "CenterTargets", "LocalCmd", "CentralCmd",
    "WheelStatus", "LocalReport",
)
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # a realistic wall-clock epoch for log times


@dataclass(frozen=True)
class SyntheticSchedule:
    """Templates and send offsets of the synthetic 4WICS traffic."""

    names: tuple[str, ...]
    periods_ns: np.ndarray  # int64[M]
    offsets_ns: np.ndarray  # int64[M] phase within the period
    templates: tuple[tuple[tuple[int, bytes], ...], ...]  # [m][counter] -> (id, data)


def build_schedule(configuration: str = "4wics") -> SyntheticSchedule:
    """Message templates for ``configuration``: 16 encoded frames per message.

    Template ``k`` carries AliveCounter ``k`` and chain counters ``k`` too, which is what
    a system with all 20 ms messages in phase produces (each response answers the
    source frame of the same cycle).
    """
    db = codec.get_database()
    # Causal phase order within a cycle: sensors, targets, commands, applied, reports.
    specs = sorted(
        messages_in(configuration, db),
        key=lambda s: next(
            (i for i, p in enumerate(_PHASE_ORDER) if s.name.startswith(p)), len(_PHASE_ORDER)
        ),
    )
    templates = []
    offsets = []
    for i, spec in enumerate(specs):
        base = codec.example_signals(spec.name, 0.5)
        frames = []
        for k in range(codec.COUNTER_MODULO):
            sig = dict(base)
            for c in _CHAIN_COUNTERS:
                if c in sig:
                    sig[c] = k
            sig[codec.COUNTER_SIGNAL] = k
            frames.append(codec.encode(spec.name, sig, db=db))
        templates.append(tuple(frames))
        offsets.append((i * 600_000) % spec.cycle_time_ns)  # spread over the cycle, 0.6 ms
    return SyntheticSchedule(
        names=tuple(s.name for s in specs),
        periods_ns=np.array([s.cycle_time_ns for s in specs], dtype=np.int64),
        offsets_ns=np.array(offsets, dtype=np.int64),
        templates=tuple(templates),
    )


def synthetic_times(
    schedule: SyntheticSchedule, n_frames: int, jitter_ns: int = 200_000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(log_time_ns, message index, cycle index) of the first ``n_frames`` frames by time."""
    rate = float(np.sum(1e9 / schedule.periods_ns))
    duration_ns = int(n_frames / rate * 1e9) + int(schedule.periods_ns.max())
    times, msg, cyc = [], [], []
    for m, period in enumerate(schedule.periods_ns):
        k = np.arange(duration_ns // int(period) + 1, dtype=np.int64)
        times.append(k * period + schedule.offsets_ns[m])
        msg.append(np.full(k.size, m, dtype=np.int64))
        cyc.append(k)
    t = np.concatenate(times)
    rng = np.random.default_rng(seed)
    t = t + rng.integers(0, jitter_ns + 1, size=t.size)
    order = np.argsort(t, kind="stable")[:n_frames]
    return t[order] + EPOCH_NS, np.concatenate(msg)[order], np.concatenate(cyc)[order]


def generate_log(
    path: Path, n_frames: int, *, decode: bool = False, seed: int = 0
) -> dict[str, float]:
    """Write a synthetic log of ``n_frames`` frames; returns timing of the write."""
    schedule = build_schedule()
    times, msg, cyc = synthetic_times(schedule, n_frames, seed=seed)
    frames = schedule.templates
    t_start, c_start = time.perf_counter(), time.process_time()
    with McapCanWriter(
        path,
        metadata={"source": "timing_bench", "frames": str(n_frames)},
        decoder=CodecFrameDecoder() if decode else None,
    ) as writer:
        write = writer.write_frame
        for t, m, k in zip(times.tolist(), msg.tolist(), cyc.tolist(), strict=True):
            fid, data = frames[m][k % codec.COUNTER_MODULO]
            write(fid, data, log_time_ns=t, channel="chassis")
    elapsed = time.perf_counter() - t_start
    cpu = time.process_time() - c_start
    return {
        "frames": float(n_frames),
        "write_s": elapsed,
        "write_frames_per_s": n_frames / elapsed,
        "write_cpu_s": cpu,
        "file_mb": path.stat().st_size / 1e6,
    }


def run(n_frames: int, directory: Path, decoded_frames: int = 100_000) -> dict[str, Any]:
    """Benchmark: raw-only write of ``n_frames``, decoded write of ``decoded_frames``,
    then read and analyse the big log. Returns the numbers."""
    from hil.analysis.timing import analyze_arrays

    big = directory / "bench_raw.mcap"
    out: dict[str, Any] = {"raw_write": generate_log(big, n_frames)}
    small = directory / "bench_decoded.mcap"
    out["decoded_write"] = generate_log(small, decoded_frames, decode=True)
    t0, c0 = time.perf_counter(), time.process_time()
    fa = read_frame_arrays(big)
    t1, c1 = time.perf_counter(), time.process_time()
    result = analyze_arrays(fa)
    t2, c2 = time.perf_counter(), time.process_time()
    out["read_s"] = t1 - t0
    out["analyze_s"] = t2 - t1
    # CPU seconds too: wall time on the shared 2-core machine depends on other load.
    out["read_cpu_s"] = c1 - c0
    out["analyze_cpu_s"] = c2 - c1
    out["read_plus_analyze_frames_per_s"] = len(fa) / (t2 - t0)
    out["analyze_only_frames_per_s"] = len(fa) / (t2 - t1)
    out["frames_read"] = len(fa)
    out["duration_s"] = result.report["duration_s"]
    out["lost_frames_found"] = sum(m["lost_frames"] for m in result.report["messages"].values())
    big.unlink()
    small.unlink()
    return out
