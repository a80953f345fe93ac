"""The fault SPEC grammar: ``KIND[:key=value,key=value...]``, times in s, rates in Hz.

Frame faults (applied by :class:`hil.faults.injector.FaultInjectorBus` on one node's bus):

=========  ==========================================================================
drop       drop ``pct`` % of the frames of ``ids``
delay      hold frames of ``ids`` for ``ms`` milliseconds before passing them on
duplicate  pass frames of ``ids`` twice (the receiver sees a repeated alive counter)
reorder    swap consecutive frames of ``ids`` (the first is held until the second)
bitflip    flip ``bits`` random bits of frames of ``ids`` (the E2E CRC no longer matches)
replay     replace frames of ``ids`` by the frame sent ``age`` s earlier (stale counter)
unknown    send frames with an id not in the DBC (``id``, default 0x7F0) at ``hz``
dlc        send frames of ``ids`` with ``len`` data bytes instead of the DBC length
=========  ==========================================================================

Process faults (run by the orchestrator, see :mod:`hil.faults.schedule`): ``kill``
(``node``; restarted after ``dur`` unless ``dur`` is absent), ``spoof`` (a rogue
process sending ``ids`` it is not a DBC sender of, ``force`` N, ``hz``, default 50),
``babble`` (a rogue flooding the bus with id ``id``, default 0x000, at ``hz``, default
2000), ``cpuhog`` (``procs`` busy-looping processes). Frame faults count time in
control cycles in lockstep runs; process faults always count wall time since the road
start (the simulated time of a real-time run).

Common keys: ``ids`` (DBC names or hex ids joined by ``+``), ``pct`` (0..100, default
100), ``start`` (s after the road start, default 0), ``dur`` (s, default: to the end),
``node`` (process whose bus is wrapped; default the DBC sender of the first id),
``dir`` (``tx``: frames the node sends, the default; ``rx``: frames it receives),
``seed``. Example: ``drop:ids=LocalCmd_FR,pct=50,start=5,dur=2``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from firmware_py.comm.codec import get_database
from hil.runtime.config import DBC_NODES, NODE_NAMES

FRAME_KINDS = ("drop", "delay", "duplicate", "reorder", "bitflip", "replay", "unknown", "dlc")
PROCESS_KINDS = ("kill", "spoof", "babble", "cpuhog")
KINDS = FRAME_KINDS + PROCESS_KINDS
NEEDS_IDS = frozenset({"drop", "delay", "duplicate", "reorder", "bitflip", "replay", "dlc",
                       "spoof"})
DEFAULT_UNKNOWN_ID = 0x7F0  # not in the DBC
DEFAULT_BABBLE_ID = 0x000  # the highest CAN priority
_KEYS: dict[str, frozenset[str]] = {
    "drop": frozenset({"ids", "pct"}),
    "delay": frozenset({"ids", "pct", "ms"}),
    "duplicate": frozenset({"ids", "pct"}),
    "reorder": frozenset({"ids", "pct"}),
    "bitflip": frozenset({"ids", "pct", "bits"}),
    "replay": frozenset({"ids", "pct", "age"}),
    "unknown": frozenset({"id", "hz"}),
    "dlc": frozenset({"ids", "pct", "len"}),
    "kill": frozenset(),
    "spoof": frozenset({"ids", "hz", "force"}),
    "babble": frozenset({"id", "hz"}),
    "cpuhog": frozenset({"procs"}),
}
_COMMON = frozenset({"start", "dur", "node", "dir", "seed"})


class FaultSpecError(ValueError):
    """A bad fault spec; the message is one line naming the spec and the problem."""


@dataclass(frozen=True)
class FaultSpec:
    """One parsed fault. Times in s from the road start; ``dur_s`` None = to the end."""

    kind: str
    ids: tuple[int, ...] = ()
    pct: float = 100.0
    start_s: float = 0.0
    dur_s: float | None = None
    node: str = ""  # process whose bus is wrapped (frame faults) or acted on (kill)
    direction: str = "tx"
    seed: int = 0
    delay_ms: float = 30.0
    bits: int = 1
    age_s: float = 0.1
    frame_id: int = DEFAULT_UNKNOWN_ID
    rate_hz: float = 100.0
    length: int | None = None  # dlc: None = DBC length - 1
    force_N: float = 4321.0  # noqa: N815 - spoof: the force the rogue commands, N
    procs: int = 2
    text: str = field(default="", compare=False)

    @property
    def end_s(self) -> float:
        return math.inf if self.dur_s is None else self.start_s + self.dur_s

    def active(self, t_s: float) -> bool:
        """Whether the fault acts at run time ``t_s``."""
        eps = 1e-9  # run times are sums of 20 ms cycles: compare to the ns
        return self.start_s - eps <= t_s < self.end_s - eps

    @property
    def is_frame_fault(self) -> bool:
        return self.kind in FRAME_KINDS

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["dur_s"] = self.dur_s
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FaultSpec:
        return cls(**{**d, "ids": tuple(d.get("ids", ()))})

    def __str__(self) -> str:
        return self.text or self.kind


def _number(spec: str, key: str, value: str, lo: float, hi: float = math.inf) -> float:
    try:
        x = float(value)
    except ValueError:
        raise FaultSpecError(f"bad fault spec {spec!r}: {key}={value!r} is not a number") from None
    if not (lo <= x <= hi) or math.isnan(x):
        bound = f">= {lo:g}" if hi == math.inf else f"in [{lo:g}, {hi:g}]"
        raise FaultSpecError(f"bad fault spec {spec!r}: {key} must be {bound}, got {value}")
    return x


def _frame_id(spec: str, text: str) -> int:
    db = get_database()
    if text in db.by_name:
        return db.by_name[text].frame_id
    try:
        fid = int(text, 16) if text.lower().startswith("0x") else int(text)
    except ValueError:
        raise FaultSpecError(
            f"bad fault spec {spec!r}: unknown message {text!r} (a DBC name such as "
            f"LocalCmd_FR, or a hex id such as 0x80)") from None
    if not 0 <= fid <= 0x7FF:
        raise FaultSpecError(f"bad fault spec {spec!r}: id {text} outside 0..0x7FF")
    return fid


def sender_node(frame_id: int) -> str:
    """The process (``NODE_NAMES``) that sends DBC frame ``frame_id`` ('' if none)."""
    spec = get_database().by_id.get(frame_id)
    if spec is None:
        return ""
    for proc, dbc_nodes in DBC_NODES.items():
        if set(spec.senders) & set(dbc_nodes):
            return proc
    return ""


def parse_spec(text: str) -> FaultSpec:
    """Parse one SPEC (see the module doc); raises :class:`FaultSpecError`."""
    spec = text.strip()
    kind, _, rest = spec.partition(":")
    kind = kind.strip().lower()
    if kind not in KINDS:
        raise FaultSpecError(f"bad fault spec {spec!r}: unknown kind {kind!r} "
                             f"(kinds: {', '.join(KINDS)})")
    values: dict[str, str] = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip().lower()
        if not eq or not value.strip():
            raise FaultSpecError(f"bad fault spec {spec!r}: {item!r} is not key=value")
        if key not in _KEYS[kind] | _COMMON:
            allowed = ", ".join(sorted(_KEYS[kind] | _COMMON))
            raise FaultSpecError(f"bad fault spec {spec!r}: unknown key {key!r} for {kind} "
                                 f"(keys: {allowed})")
        if key in values:
            raise FaultSpecError(f"bad fault spec {spec!r}: key {key!r} given twice")
        values[key] = value.strip()
    out: dict[str, Any] = {"kind": kind, "text": spec}
    if "ids" in values:
        out["ids"] = tuple(_frame_id(spec, t.strip()) for t in values["ids"].split("+"))
    elif kind in NEEDS_IDS:
        raise FaultSpecError(f"bad fault spec {spec!r}: {kind} needs ids=NAME[+NAME...]")
    conv = {
        "pct": ("pct", 0.0, 100.0), "start": ("start_s", 0.0, math.inf),
        "dur": ("dur_s", 0.0, math.inf), "ms": ("delay_ms", 0.0, 10_000.0),
        "age": ("age_s", 0.001, 60.0), "hz": ("rate_hz", 0.1, 100_000.0),
        "force": ("force_N", -6000.0, 6000.0),
    }
    for key, (name, lo, hi) in conv.items():
        if key in values:
            out[name] = _number(spec, key, values[key], lo, hi)
    for key, name, lo, hi in (("bits", "bits", 1, 64), ("len", "length", 0, 8),
                              ("procs", "procs", 1, 16), ("seed", "seed", 0, 2**31)):
        if key in values:
            x = _number(spec, key, values[key], lo, hi)
            if x != int(x):
                raise FaultSpecError(f"bad fault spec {spec!r}: {key} must be an integer")
            out[name] = int(x)
    if "id" in values:
        out["frame_id"] = _frame_id(spec, values["id"])
    elif kind == "babble":
        out["frame_id"] = DEFAULT_BABBLE_ID
    if "dir" in values:
        if values["dir"] not in ("tx", "rx"):
            raise FaultSpecError(f"bad fault spec {spec!r}: dir must be tx or rx")
        out["direction"] = values["dir"]
    node = values.get("node", "")
    if node and node not in NODE_NAMES:
        raise FaultSpecError(f"bad fault spec {spec!r}: unknown node {node!r} "
                             f"(nodes: {', '.join(NODE_NAMES)})")
    if kind == "kill" and not node:
        raise FaultSpecError(f"bad fault spec {spec!r}: kill needs node=NAME")
    if kind == "kill" and node == "plant":
        raise FaultSpecError(f"bad fault spec {spec!r}: the plant cannot be killed (it is the "
                             "vehicle; the run ends with it)")
    if kind == "kill" and node == "logger" and "dur" in values:
        raise FaultSpecError(f"bad fault spec {spec!r}: a killed logger is not restarted "
                             "(it would overwrite run.mcap); drop dur=")
    if not node and kind in FRAME_KINDS:
        node = sender_node(out["ids"][0]) if out.get("ids") else "plant"
        if not node:
            raise FaultSpecError(f"bad fault spec {spec!r}: no process sends id "
                                 f"0x{out['ids'][0]:X}; give node=NAME")
    out["node"] = node
    return FaultSpec(**out)


def load_scenario(path: str | Path) -> list[FaultSpec]:
    """Fault specs from a scenario file: JSON ``{"faults": [SPEC, ...]}`` or one SPEC a line
    (``#`` starts a comment)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise FaultSpecError(f"cannot read fault scenario {p}: {exc.strerror or exc}") from exc
    if p.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FaultSpecError(f"fault scenario {p} is not valid JSON: {exc}") from exc
        items = data.get("faults") if isinstance(data, dict) else None
        if not isinstance(items, list) or not all(isinstance(s, str) for s in items):
            raise FaultSpecError(f"fault scenario {p}: expected {{\"faults\": [SPEC, ...]}}")
        return [parse_spec(s) for s in items]
    lines = (line.split("#", 1)[0].strip() for line in text.splitlines())
    return [parse_spec(s) for s in lines if s]


def with_seed(specs: list[FaultSpec], seed: int) -> list[FaultSpec]:
    """Specs whose seed is offset by ``seed`` (distinct per run, reproducible)."""
    return [replace(s, seed=s.seed + seed) for s in specs]
