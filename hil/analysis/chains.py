"""Event-chain latencies from a CAN log, matched by counters; chains declared in TOML.

A response frame names the frame it answers by copying one of that frame's signals
(usually its alive counter) into one of its own (``LocalCmd_FR.TargetCounter`` =
``CenterTargetsZ.AliveCounter`` and so on). The chains are data: ``dbc/chains.toml``
(package data) declares ours, and a user declares the chains of another network in a
file of the same form (:func:`load_chains`, format in that file's header).

Matching rule: the trigger is the most recent frame of the trigger message logged at or
before the response whose signal equals the response's match signal (both taken modulo
2**bits of the shorter of the two signals), searched back at most ``search_periods``
nominal trigger periods (4 periods < 16, so a 4-bit counter's wrap cannot alias). With
several trigger messages (a wheel ECU applies either ``LocalCmd_W`` or ``CentralCmd_W``)
the latest match among them wins. Latency = response log time - trigger log time; both
come from the one log clock. Responses without a match are counted as ``unmatched``.
"""

from __future__ import annotations

import importlib.resources
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hil.analysis.stats import percentile

DEFAULT_SEARCH_PERIODS = 4.0
FALLBACK_PERIOD_NS = 20_000_000  # when neither message has a DBC cycle time


class ChainFileError(ValueError):
    """A chains file that cannot be used; the message is one line."""


class SignalTrack(Protocol):
    """The frames of one message: sorted log times and on-demand raw signal values."""

    times_ns: np.ndarray  # int64[M], ascending
    period_ns: int | None  # nominal period from the DBC
    counter: str | None  # the message's alive counter signal, if it has one

    def raw(self, signal: str) -> np.ndarray:
        """Raw (unscaled) integer values of ``signal`` for the M frames."""

    def bits(self, signal: str) -> int:
        """Length in bits of ``signal``."""

    def has_signal(self, signal: str) -> bool:
        """Whether the message has ``signal``."""


@dataclass(frozen=True)
class ChainSpec:
    """One event chain; message names may hold ``{key}`` placeholders of ``for_each``."""

    name: str
    triggers: tuple[str, ...]
    response: str
    match: str
    trigger_signal: str | None = None  # None: the trigger's alive counter
    search_periods: float = DEFAULT_SEARCH_PERIODS
    for_each: tuple[tuple[str, tuple[str, ...]], ...] = ()  # ((key, values),) at most one

    def instances(self) -> list[tuple[str, tuple[str, ...], str]]:
        """``(instance name, trigger names, response name)`` per instance."""
        if not self.for_each:
            return [(self.response, self.triggers, self.response)]
        key, values = self.for_each[0]
        out = []
        for v in values:
            sub = {key: v}
            out.append((v, tuple(t.format(**sub) for t in self.triggers),
                        self.response.format(**sub)))
        return out


@dataclass(frozen=True)
class ChainResult:
    """Latencies of one chain instance."""

    latencies_ns: np.ndarray  # int64[matched]
    unmatched: int
    matched_by_source: dict[str, int] = field(default_factory=dict)


def _names(value: Any, what: str, where: str) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items or not all(
            isinstance(x, str) and x for x in items):
        raise ChainFileError(f"{where}: {what} must be a message name or a list of them")
    return tuple(items)


def parse_chains(doc: Mapping[str, Any], source: str) -> tuple[ChainSpec, ...]:
    """Chains from a parsed TOML document (``[[chain]]`` tables)."""
    tables = doc.get("chain", [])
    if not isinstance(tables, list):
        raise ChainFileError(f"{source}: 'chain' must be an array of tables ([[chain]])")
    unknown_top = set(doc) - {"chain"}
    if unknown_top:
        raise ChainFileError(f"{source}: unknown top-level keys {sorted(unknown_top)}")
    out: list[ChainSpec] = []
    known = {"name", "trigger", "response", "match", "trigger_signal", "search_periods",
             "for_each"}
    for i, t in enumerate(tables, 1):
        where = f"{source}: chain {i}"
        if not isinstance(t, dict):
            raise ChainFileError(f"{where} is not a table")
        extra = set(t) - known
        if extra:
            raise ChainFileError(f"{where}: unknown keys {sorted(extra)}")
        for key in ("name", "trigger", "response", "match"):
            if key not in t:
                raise ChainFileError(f"{where}: '{key}' is missing")
        name, match = t["name"], t["match"]
        if not isinstance(name, str) or not name or not isinstance(match, str) or not match:
            raise ChainFileError(f"{where}: name and match must be non-empty strings")
        response = _names(t["response"], "response", where)
        if len(response) != 1:
            raise ChainFileError(f"{where}: one response message")
        periods = t.get("search_periods", DEFAULT_SEARCH_PERIODS)
        if not isinstance(periods, int | float) or isinstance(periods, bool) or periods <= 0:
            raise ChainFileError(f"{where}: search_periods must be a positive number")
        trig_sig = t.get("trigger_signal")
        if trig_sig is not None and (not isinstance(trig_sig, str) or not trig_sig):
            raise ChainFileError(f"{where}: trigger_signal must be a signal name")
        fe = t.get("for_each", {})
        if not isinstance(fe, dict) or len(fe) > 1 or not all(
                isinstance(v, list) and v and all(isinstance(x, str) for x in v)
                for v in fe.values()):
            raise ChainFileError(f"{where}: for_each must be one key = [\"value\", ...]")
        spec = ChainSpec(name, _names(t["trigger"], "trigger", where), response[0], match,
                         trig_sig, float(periods),
                         tuple((k, tuple(v)) for k, v in fe.items()))
        try:
            names = [n for _, trig, resp in spec.instances() for n in (*trig, resp)]
            if any("{" in n or "}" in n for n in names):
                raise ValueError("braces left in a name")
        except (KeyError, IndexError, ValueError) as exc:
            raise ChainFileError(f"{where}: a placeholder in a message name is not "
                                 f"declared in for_each ({exc})") from exc
        out.append(spec)
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise ChainFileError(f"{source}: two chains have the same name")
    return tuple(out)


def load_chains(path: str | Path) -> tuple[ChainSpec, ...]:
    """Chains declared in a TOML file.

    :raises ChainFileError: missing file, TOML syntax, or a chain without its keys.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ChainFileError(f"no such chains file: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ChainFileError(f"cannot read {p}: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ChainFileError(f"{p} is not valid TOML: {exc}") from exc
    return parse_chains(doc, str(p))


def default_chains() -> tuple[ChainSpec, ...]:
    """The chains of the fourwics network (``dbc/chains.toml``, package data)."""
    text = (importlib.resources.files("dbc") / "chains.toml").read_text()
    return parse_chains(tomllib.loads(text), "dbc/chains.toml")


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
    tracks: Mapping[str, SignalTrack], chains: Sequence[ChainSpec] | None = None,
    *, search_periods: float | None = None,
) -> tuple[dict[str, dict[str, ChainResult]], list[dict[str, str]]]:
    """Latencies of every chain instance whose response and a trigger are in ``tracks``.

    ``chains`` defaults to :func:`default_chains`; ``search_periods`` overrides each
    chain's own. Returns ``({chain: {instance: result}}, skipped)`` where ``skipped``
    lists the instances that could not be analysed and why.
    """
    results: dict[str, dict[str, ChainResult]] = {}
    skipped: list[dict[str, str]] = []
    for spec in default_chains() if chains is None else chains:
        periods = spec.search_periods if search_periods is None else search_periods
        for inst, trig_names, resp_name in spec.instances():
            def skip(why: str, chain: str = spec.name, instance: str = inst) -> None:
                skipped.append({"chain": chain, "instance": instance, "reason": why})

            resp = tracks.get(resp_name)
            sources = [(n, tracks[n]) for n in trig_names if n in tracks]
            if resp is None or resp.times_ns.size == 0:
                skip(f"no {resp_name} frames in the log")
                continue
            if not sources:
                skip(f"no {' or '.join(trig_names)} frames in the log")
                continue
            if not resp.has_signal(spec.match):
                skip(f"{resp_name} has no signal {spec.match}")
                continue
            r_all = resp.raw(spec.match)
            best = np.full(resp.times_ns.shape, -1, dtype=np.int64)
            best_src = np.full(resp.times_ns.shape, -1, dtype=np.int64)
            used = []
            for k, (name, src) in enumerate(sources):
                sig = spec.trigger_signal or src.counter
                if sig is None or not src.has_signal(sig):
                    skip(f"{name} has no {'signal ' + sig if sig else 'alive counter'}")
                    continue
                modulo = 1 << min(src.bits(sig), resp.bits(spec.match))
                period = src.period_ns or resp.period_ns or FALLBACK_PERIOD_NS
                found = match_latest(src.times_ns, np.mod(src.raw(sig), modulo),
                                     resp.times_ns, np.mod(r_all, modulo),
                                     int(periods * period))
                better = found > best
                best[better] = found[better]
                best_src[better] = k
                used.append((k, name))
            if not used:
                continue
            matched = best >= 0
            results.setdefault(spec.name, {})[inst] = ChainResult(
                latencies_ns=(resp.times_ns[matched] - best[matched]).astype(np.int64),
                unmatched=int(np.count_nonzero(~matched)),
                matched_by_source={n: int(np.count_nonzero(best_src == k)) for k, n in used},
            )
    return results, skipped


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
