"""Event-chain latencies from a CAN log, matched by alive counters.

A response frame names the frame it answers by copying that frame's AliveCounter into
one of its own signals (``LocalCmd_FR.TargetCounter`` = ``CenterTargetsZ.AliveCounter``
and so on, see the DBC comments). Matching rule: the source is the most recent frame of
the source message logged at or before the response whose AliveCounter equals the
response's counter signal, searched back at most ``search_periods`` nominal source
periods (4 periods < 16, so the 4-bit wrap cannot alias). With several candidate source
messages (a wheel ECU applies either ``LocalCmd_W`` or ``CentralCmd_W``) the latest
match among them wins. Latency = response log_time - source log_time: both come from
the one logger clock. Responses without a match are counted as ``unmatched``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from fourwics_contract import WHEELS
from hil.analysis.stats import percentile


class SignalTrack(Protocol):
    """The frames of one message: sorted log times and on-demand raw signal values."""

    times_ns: np.ndarray  # int64[M], ascending
    period_ns: int | None  # nominal period from the DBC

    def raw(self, signal: str) -> np.ndarray:
        """Raw (unscaled) integer values of ``signal`` for the M frames."""


@dataclass(frozen=True)
class ChainSpec:
    """One event chain, instantiated per wheel (``{w}`` in message names)."""

    name: str
    sources: tuple[str, ...]  # source message name templates
    response: str  # response message name template
    response_counter: str  # signal of the response carrying the source AliveCounter
    source_counter: str = "AliveCounter"


# Chains of the 4WICS contract (see dbc/fourwics.dbc comments).
CHAINS: tuple[ChainSpec, ...] = (
    ChainSpec("target_to_command", ("CenterTargetsZ",), "LocalCmd_{w}", "TargetCounter"),
    ChainSpec("sensor_to_command", ("WheelSensor_{w}",), "LocalCmd_{w}", "SensorCounter"),
    ChainSpec(
        "sensor_to_central_command", ("WheelSensor_{w}",), "CentralCmd_{w}", "SensorCounter"
    ),
    ChainSpec(
        "command_to_applied", ("LocalCmd_{w}", "CentralCmd_{w}"), "WheelStatus_{w}", "CmdCounter"
    ),
    ChainSpec("target_to_report", ("CenterTargetsZ",), "LocalReport_{w}", "TargetCounter"),
)


@dataclass(frozen=True)
class ChainResult:
    """Latencies of one chain instance (one wheel)."""

    latencies_ns: np.ndarray  # int64[matched]
    unmatched: int
    matched_by_source: dict[str, int]


def match_latest(
    source_times: np.ndarray,
    source_counters: np.ndarray,
    response_times: np.ndarray,
    response_counters: np.ndarray,
    window_ns: int,
) -> np.ndarray:
    """Log time of the matching source for every response, or -1 where none matches.

    For each response: the latest source with equal counter and
    ``response_time - window_ns <= source_time <= response_time``. Vectorised: one
    ``searchsorted`` per counter value.
    """
    out = np.full(response_times.shape, -1, dtype=np.int64)
    for value in np.unique(response_counters):
        s_times = source_times[source_counters == value]
        sel = np.flatnonzero(response_counters == value)
        if s_times.size == 0 or sel.size == 0:
            continue
        r_times = response_times[sel]
        idx = np.searchsorted(s_times, r_times, side="right") - 1
        ok = idx >= 0
        cand = np.where(ok, s_times[np.clip(idx, 0, None)], -1)
        ok &= r_times - cand <= window_ns
        out[sel[ok]] = cand[ok]
    return out


def chain_latencies(
    tracks: Mapping[str, SignalTrack], *, search_periods: float = 4.0
) -> dict[str, dict[str, ChainResult]]:
    """All chains of :data:`CHAINS` present in ``tracks``: ``{chain: {wheel: result}}``.

    A chain instance is reported when its response message and at least one source
    message appear in the log.
    """
    results: dict[str, dict[str, ChainResult]] = {}
    for spec in CHAINS:
        for wheel in WHEELS:
            resp = tracks.get(spec.response.format(w=wheel))
            sources = [
                (name, tracks[name])
                for name in (s.format(w=wheel) for s in spec.sources)
                if name in tracks
            ]
            if resp is None or not sources or resp.times_ns.size == 0:
                continue
            r_counters = resp.raw(spec.response_counter)
            best = np.full(resp.times_ns.shape, -1, dtype=np.int64)
            best_src = np.full(resp.times_ns.shape, -1, dtype=np.int64)
            for k, (_name, src) in enumerate(sources):
                period = src.period_ns or resp.period_ns or 20_000_000
                window = int(search_periods * period)
                found = match_latest(
                    src.times_ns, src.raw(spec.source_counter), resp.times_ns, r_counters, window
                )
                better = found > best
                best[better] = found[better]
                best_src[better] = k
            matched = best >= 0
            by_source = {
                name: int(np.count_nonzero(best_src == k)) for k, (name, _) in enumerate(sources)
            }
            results.setdefault(spec.name, {})[wheel] = ChainResult(
                latencies_ns=(resp.times_ns[matched] - best[matched]).astype(np.int64),
                unmatched=int(np.count_nonzero(~matched)),
                matched_by_source=by_source,
            )
    return results


def latency_summary(result: ChainResult) -> dict[str, Any]:
    """JSON summary of one chain instance: latency percentiles in microseconds."""
    lat_us = result.latencies_ns.astype(np.float64) / 1e3
    out: dict[str, Any] = {
        "count": int(lat_us.size),
        "unmatched": result.unmatched,
        "matched_by_source": result.matched_by_source,
    }
    if lat_us.size:
        out.update(
            p50_us=percentile(lat_us, 50),
            p99_us=percentile(lat_us, 99),
            max_us=float(lat_us.max()),
            min_us=float(lat_us.min()),
            mean_us=float(lat_us.mean()),
        )
    else:
        out.update(p50_us=None, p99_us=None, max_us=None, min_us=None, mean_us=None)
    return out
