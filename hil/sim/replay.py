"""Process replay: feed one node's received frames from a log into its ECU, compare sends.

Reads the run configuration from the log's ``fourwics.run`` metadata (a HIL
``run.mcap`` or a ``fourwics sim --mcap`` log), builds that node's ECU application
(:mod:`firmware_py.ecu`, optionally with another calibration), feeds it every frame the
node receives, in log order, through a fresh decoder (as the node's own), and encodes
what it sends with a fresh encoder. The k-th frame it sends of each message is compared
byte for byte with the k-th frame of that message in the log (``Status_*`` frames carry
run-time timing and are not compared).

The node's own runner (:class:`~hil.runtime.ecu_runner.EcuRunner`) drives the ECU, its
bus a recorder, on logical execution time: every frame is stepped at its cycle's
instant, so what the ECU computes depends only on which frames of a cycle it got. Which
ones it did not get in time (its LET misses) is in the run's record
(``RUN/nodes/NODE.stats.json``, beside ``RUN/run.mcap``): with it a real-time log
replays exactly, like a lockstep one; without it the misses are judged from the log's
receive times (the logger's, not the node's: a frame within microseconds of its give-up
instant may be judged differently).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import can

from firmware_py.comm.codec import Decoder, get_database
from firmware_py.ecu.table import calibration_kind
from firmware_py.ecu.table import node as node_spec
from hil.mcap_log import iter_frames, read_metadata
from hil.nodes.common import load_setup
from hil.nodes.controller import make_ecu, make_runner
from hil.runtime.config import RunConfig
from hil.runtime.ecu_runner import FrameIO

MAX_DIFFERENCES = 10  # first differences kept in the result


@dataclass
class MessageMatch:
    """Per sent message: frames compared and matched, frames only in the log or replay."""

    compared: int = 0
    matched: int = 0
    only_in_log: int = 0
    only_in_replay: int = 0


@dataclass
class ReplayResult:
    node: str
    clock: str
    frames_fed: int
    messages: dict[str, MessageMatch]
    differences: list[dict[str, Any]] = field(default_factory=list)
    misses_from: str | None = None  # the run record the LET misses came from
    misses: int = 0  # frames dropped as misses

    @property
    def compared(self) -> int:
        return sum(m.compared for m in self.messages.values())

    @property
    def matched(self) -> int:
        return sum(m.matched for m in self.messages.values())

    @property
    def match_rate(self) -> float | None:
        return self.matched / self.compared if self.compared else None

    @property
    def ok(self) -> bool:
        """Every frame matched and both sides sent the same number of frames."""
        return self.compared > 0 and all(
            m.matched == m.compared and not m.only_in_log and not m.only_in_replay
            for m in self.messages.values())

    def as_dict(self) -> dict[str, Any]:
        return {"node": self.node, "clock": self.clock, "frames_fed": self.frames_fed,
                "misses_from": self.misses_from, "misses": self.misses, "ok": self.ok,
                "compared": self.compared, "matched": self.matched,
                "match_rate": self.match_rate,
                "messages": {k: vars(v) for k, v in sorted(self.messages.items())},
                "differences": self.differences}


def run_config_of(path: Path) -> RunConfig:
    """The run configuration stored in log ``path`` (ValueError when there is none)."""
    meta = read_metadata(path).get("fourwics.run", {})
    text = meta.get("run_config")
    if not text:
        raise ValueError(f"{path}: no fourwics.run metadata with a run configuration")
    return RunConfig.from_dict(json.loads(text))


class _Recorder(can.BusABC):
    """A bus that keeps what is sent on it and receives nothing."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []
        super().__init__(channel="replay")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


def run_misses(path: Path, node: str) -> tuple[frozenset[tuple[int, str]], Path] | None:
    """The LET misses node ``node`` recorded in the run of log ``path`` (``(cycle,
    message)``, from ``nodes/NODE.stats.json`` beside it, or ``NODE.stats.json`` in its
    folder); None without a record."""
    for stats in (path.parent / "nodes" / f"{node}.stats.json",
                  path.parent / f"{node}.stats.json"):
        try:
            let = json.loads(stats.read_text()).get("let")
            break
        except (OSError, json.JSONDecodeError, AttributeError):
            continue
    else:
        return None
    if not isinstance(let, dict):
        return None
    return frozenset((int(m["cycle"]), str(m["frame"])) for m in let.get("misses", [])), stats


def _frames(path: Path) -> Iterator[tuple[int, int, bytes]]:
    """The log's frames by receive time (a log written bus by bus in turns may hold a
    later cycle's frame of one bus before an earlier one of another)."""
    frames = [(f.log_time_ns, f.arbitration_id, f.data) for f in iter_frames(path)
              if not (f.is_extended or f.is_error_frame or f.is_remote_frame)]
    frames.sort(key=lambda f: f[0])
    yield from frames


def replay(path: str | Path, node: str, calibration: str | Path | None = None
           ) -> ReplayResult:
    """Replay controller node ``node`` (center, local_x, centralized) of log ``path``."""
    path = Path(path)
    spec = node_spec(node)
    if spec.ecu is None:
        raise ValueError(f"node {node!r} has no ECU application to replay; choose a "
                         "controller node (center, local_fr..local_rl, centralized)")
    cfg = run_config_of(path)
    if cfg.controller not in spec.controllers:
        raise ValueError(f"{path} is a {cfg.controller!r} run; node {node!r} runs in "
                         f"{' and '.join(spec.controllers)} runs")
    kind = calibration_kind(cfg.controller)
    assert kind is not None  # passive runs have no controller node
    if calibration is not None:
        if kind == "4wics":
            cfg = replace(cfg, calibration_4wics=str(calibration))
        else:
            cfg = replace(cfg, calibration_centralized=str(calibration))
    setup = load_setup(cfg, kind)
    ecu = make_ecu(spec, cfg, setup)
    db = get_database()
    dbc_node = spec.dbc_nodes[0]
    rx_ids = {db.spec(n).frame_id for n in ecu.rx_messages}
    tx_names = {n for n in db.tx_allowlist(dbc_node) if not n.startswith("Status_")}
    tx_ids = {db.spec(n).frame_id: n for n in tx_names}
    logged: dict[str, list[bytes]] = {n: [] for n in tx_names}
    record = run_misses(path, node)
    # the node's own runner, its bus a recorder, the log's receive times its arrivals;
    # the run's keys (MACs are part of the bytes compared); the replayed node learns the
    # cycle count from the frames it is fed, as it did live
    bus = _Recorder()
    # (volatile SecOC state: it learns the trips from the logged TripSync frames)
    io = FrameIO(node, bus, (dbc_node,), ecu.rx_messages, cfg.key_ring((dbc_node,)))
    runner = make_runner(ecu, cfg, setup, replay=True,
                         drops=None if record is None else record[0])
    runner.io = io
    fed = 0
    for log_ns, fid, data in _frames(path):
        if fid in tx_ids:
            logged[tx_ids[fid]].append(data)
            continue
        if fid not in rx_ids:
            continue
        fed += 1
        runner.feed(io.decoder.decode(fid, data), log_ns)
    runner.finish()
    bus.shutdown()
    sent: dict[str, list[bytes]] = {n: [] for n in tx_names}
    for msg in bus.sent:
        if msg.arbitration_id in tx_ids:
            sent[tx_ids[msg.arbitration_id]].append(bytes(msg.data))
    res = _compare(node, cfg.clock, fed, logged, sent)
    res.misses_from = None if record is None else str(record[1])
    res.misses = runner.misses.late_frames
    return res


def _compare(node: str, clock: str, fed: int, logged: dict[str, list[bytes]],
             sent: dict[str, list[bytes]]) -> ReplayResult:
    dec_log, dec_rep = Decoder(), Decoder()
    res = ReplayResult(node, clock, fed, {})
    for name in sorted(logged):
        a, b = logged[name], sent[name]
        if not a and not b:
            continue
        m = res.messages[name] = MessageMatch(compared=min(len(a), len(b)))
        m.only_in_log = max(len(a) - len(b), 0)
        m.only_in_replay = max(len(b) - len(a), 0)
        fid = get_database().spec(name).frame_id
        for k in range(m.compared):
            if a[k] == b[k]:
                m.matched += 1
            elif len(res.differences) < MAX_DIFFERENCES:
                res.differences.append({
                    "message": name, "index": k, "logged": a[k].hex(), "replayed": b[k].hex(),
                    "logged_signals": dict(dec_log.decode(fid, a[k]).signals),
                    "replayed_signals": dict(dec_rep.decode(fid, b[k]).signals)})
    return res
