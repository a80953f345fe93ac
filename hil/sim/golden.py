"""Frozen frame-level golden vectors: ``fourwics firmware golden --node NODE``.

The inputs are the sensor frames of offline runs (:func:`hil.sim.offline.run_offline`):
c-road, then bump with every sensor restarted (alive counters and cycle count back at
0, a counter discontinuity). Around them run the CPython frame-level ECUs
(:class:`~firmware_py.ecu.frames.FrameEcu`) of one configuration on a zero-delay bus
(4wics: center, the four locals, the four wheels; centralized: it and the four wheels),
open loop (the recorded sensors do not see the commands), with injected faults: lost
frames (targets long enough for HOLD, DECAY and PASSIVE; sensors long enough to go
stale), bad CRC, bad MAC, repeated (stale) frames, out-of-range values, and the
restart. A frame a node receives after its instant ended (a flushed command's answer)
is in its next instant. Each line of ``NODE.jsonl`` is one instant of one node:
``{"inputs": {"t_ns": ..., "frames": [{"id": ..., "data": "HEX"}]}, "outputs":
{"frames": [...]}}``.

NaN is not in the inputs: every DBC signal is an integer field, so no frame carries a
NaN (a sender with a NaN value cannot encode its frame: a lost frame, injected as such).
The four wheel ECUs are one class differing only in message names; ``wheel_fr``'s file
stands for all four.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from firmware_py.comm.auth import Auth
from firmware_py.comm.codec import get_database
from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.keys import development_keys
from firmware_py.comm.secoc import Freshness
from firmware_py.ecu.frames import Frame, FrameEcu, build_frame_ecu, node_calibration
from firmware_py.ecu.table import controller_nodes
from firmware_py.signals import WHEELS

GOLDEN_DIR = Path(__file__).resolve().parents[2] / "tests" / "golden"
GOLDEN_NODES = ("center", "local_fr", "local_fl", "local_rr", "local_rl", "centralized",
                "wheel_fr")
DEFAULT_STEPS = 2000
MIN_STEPS = 2000
RESTART_FRACTION = 0.75  # the bump run (sensors restarted) starts after this share of steps
SENSOR_MESSAGES = frozenset(("BodyPreview", "BodyImu1", "BodyImu2",
                             *(f"WheelSensor_{w}" for w in WHEELS)))
# the order in which the nodes close an instant: a local's flushed command reaches its
# wheel (and its report the center) within the instant
END_ORDER = ("local_fr", "local_fl", "local_rr", "local_rl", "center", "centralized",
             "wheel_fr", "wheel_fl", "wheel_rr", "wheel_rl")
Line = dict[str, Any]
# injected faults: cycle (of the run) -> [(kind, message)]; kinds drop, crc, mac, repeat,
# range (see Injector)
Schedule = dict[int, list[tuple[str, str]]]


def configuration(node: str) -> str:
    """The configuration whose bus the golden file of ``node`` comes from."""
    return "centralized" if node == "centralized" else "4wics"


def _span(schedule: Schedule, first: int, last: int, kind: str, message: str) -> None:
    for k in range(first, last + 1):
        schedule.setdefault(k, []).append((kind, message))


def fault_schedule(controller: str) -> Schedule:
    """The faults injected at cycle k of ``controller``'s bus (all within the c-road
    part: the restart comes at 75 % of the steps, cycle 1500 of 2000)."""
    s: Schedule = {}
    if controller == "4wics":
        _span(s, 200, 260, "drop", "CenterTargetsZ")  # HOLD -> DECAY -> PASSIVE
        _span(s, 200, 260, "drop", "CenterTargetsY")
        _span(s, 330, 331, "drop", "CenterTargetsZ")  # short loss: HOLD only
        for k, msg in ((400, "WheelSensor_FR"), (410, "CenterTargetsZ"), (420, "LocalCmd_FR"),
                       (430, "BodyPreview"), (440, "LocalReport_FR"), (450, "WheelStatus_FR")):
            _span(s, k, k, "crc", msg)
        for k, msg in ((500, "CenterTargetsZ"), (510, "LocalCmd_FR"), (520, "CenterTargetsY")):
            _span(s, k, k, "mac", msg)
        _span(s, 600, 602, "drop", "WheelSensor_FR")  # lost: SKIPPED after
        _span(s, 700, 712, "drop", "WheelSensor_FR")  # stale: PASSIVE, wheel timeout
        _span(s, 800, 801, "drop", "LocalCmd_FR")  # lost commands
        for k, msg in ((900, "WheelSensor_FR"), (910, "CenterTargetsZ"), (920, "LocalCmd_FR"),
                       (930, "BodyPreview")):
            _span(s, k, k, "repeat", msg)
        for k, msg in ((1000, "WheelSensor_FR"), (1010, "CenterTargetsZ"),
                       (1020, "LocalCmd_FR"), (1030, "BodyPreview"), (1040, "WheelSensor_RL")):
            _span(s, k, k, "range", msg)
        _span(s, 1100, 1102, "crc", "WheelSensor_FL")  # 3 bad in a row: invalid
    else:
        _span(s, 200, 202, "drop", "WheelSensor_FL")  # incomplete cycles
        _span(s, 300, 312, "drop", "BodyImu1")  # no commands: the wheels time out
        for k, msg in ((400, "BodyImu1"), (410, "WheelSensor_RR"), (420, "CentralCmd_FR")):
            _span(s, k, k, "crc", msg)
        _span(s, 500, 500, "mac", "CentralCmd_FR")
        for k, msg in ((600, "BodyImu2"), (610, "WheelSensor_FR"), (620, "CentralCmd_FR")):
            _span(s, k, k, "repeat", msg)
        for k, msg in ((700, "WheelSensor_FR"), (710, "BodyImu1"), (720, "CentralCmd_FR")):
            _span(s, k, k, "range", msg)
    return s


class Injector:
    """Applies a :data:`Schedule` to the frames on the bus at cycle ``k`` (``count``: the
    sensors' cycle count, the freshness value a genuine sender protects with)."""

    def __init__(self, schedule: Schedule) -> None:
        self.schedule = schedule
        self.db = get_database()
        self.auth = Auth(self.db, development_keys(), (), Freshness())
        self.last: dict[int, bytes] = {}  # the previous frame of each id (repeat)
        self.k = 0
        self.count = 0

    def __call__(self, frame: Frame) -> list[Frame]:
        fid, data = frame
        name = self.db.spec(fid).name
        prev = self.last.get(fid)
        self.last[fid] = data
        for kind, msg in self.schedule.get(self.k, ()):
            if msg != name:
                continue
            if kind == "drop":
                return []
            if kind == "crc":  # one flipped payload bit
                p = self.db.spec(fid)
                i = (p.crc_byte_index + 1) % p.dlc
                return [(fid, data[:i] + bytes((data[i] ^ 0x10,)) + data[i + 1:])]
            if kind == "mac":
                return [(fid, self._bad_mac(fid, data))]
            if kind == "repeat" and prev is not None:  # the previous frame again: stale
                return [(fid, prev)]
            if kind == "range":
                return [(fid, self._out_of_range(fid, data))]
        return [frame]

    def _bad_mac(self, fid: int, data: bytes) -> bytes:
        p = self.auth.plans[fid]
        out = bytearray(data)
        for s in p.slots:  # every receiver's MAC is wrong
            out[s.offset] ^= 0x01
        out[p.crc_index] = e2e_crc(p.data_id, bytes(out), p.crc_index)
        return bytes(out)

    def _out_of_range(self, fid: int, data: bytes) -> bytes:
        """The frame with its first signal whose field holds more than the DBC range at
        the field's maximum, CRC (and MACs, by its genuine sender) redone."""
        spec = self.db.spec(fid)
        msg = spec.message
        values: dict[str, Any] = dict(msg.decode_simple(data, decode_choices=False))
        for sig in msg.signals:
            if sig.name in ("CRC", "AliveCounter") or sig.maximum is None:
                continue
            raw_max = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
            top = sig.offset + sig.scale * raw_max
            if top > sig.maximum + abs(sig.scale):
                values[sig.name] = top
                break
        else:
            raise ValueError(f"{spec.name}: no signal can hold an out-of-range value")
        raw = msg.encode(values, scaling=True, padding=False, strict=False)
        if fid in self.auth.plans:
            self.auth.freshness.observe(self.count)
            return self.auth.protect(fid, raw)
        i = spec.crc_byte_index
        return raw[:i] + bytes((e2e_crc(spec.data_id, raw, i),)) + raw[i + 1:]


def sensor_cycles(controller: str, scenario: str, n_cycles: int) -> list[list[Frame]]:
    """The sensor frames of each control cycle of an offline run of ``n_cycles``."""
    from hil.sim.offline import SimConfig, run_offline

    cal = node_calibration("center" if controller == "4wics" else "centralized", controller)
    period_ns = cal.control_period_ns
    db = get_database()
    sensor_ids = {db.spec(m).frame_id for m in SENSOR_MESSAGES}
    cycles: list[list[Frame]] = [[] for _ in range(n_cycles)]

    def hook(t_ns: int, sender: str, fid: int, data: bytes) -> None:
        k = t_ns // period_ns
        if fid in sensor_ids and k < n_cycles:
            cycles[k].append((fid, data))

    run_offline(SimConfig(scenario=scenario, controller=controller,
                          duration_s=n_cycles * period_ns / 1e9), on_frame=hook)
    if not all(cycles):
        raise ValueError(f"the {scenario} run gave fewer than {n_cycles} cycles")
    return cycles


class FrameBus:
    """Frame-level ECUs on a zero-delay bus, one instant at a time (breadth first, as
    the offline runner); records each node's :data:`Line` per instant."""

    def __init__(self, ecus: dict[str, FrameEcu], inject: Callable[[Frame], list[Frame]]
                 ) -> None:
        self.ecus = ecus
        self.inject = inject
        self.order = [n for n in END_ORDER if n in ecus]
        self._carry: dict[str, list[Frame]] = {n: [] for n in ecus}

    def instant(self, t_ns: int, sensors: list[Frame]) -> dict[str, Line]:
        """Every ECU's inputs and outputs at ``t_ns``, the sensor frames sent first."""
        ins: dict[str, list[Frame]] = {n: [] for n in self.ecus}
        outs: dict[str, list[Frame]] = {n: [] for n in self.ecus}
        ended: set[str] = set()
        queue: deque[Frame] = deque()
        for n, carried in self._carry.items():  # late frames of the last instant first
            for f in carried:
                ins[n].append(f)
                self.ecus[n].receive(f[0], f[1], t_ns, outs[n])
            self._send(outs[n], queue)
            self._carry[n] = []
        for f in sensors:
            queue.extend(self.inject(f))

        def deliver() -> None:
            while queue:
                f = queue.popleft()
                for n, ecu in self.ecus.items():
                    if f[0] not in ecu.rx_ids:
                        continue
                    if n in ended:
                        self._carry[n].append(f)
                        continue
                    ins[n].append(f)
                    out: list[Frame] = []
                    ecu.receive(f[0], f[1], t_ns, out)
                    outs[n] += out
                    self._send(out, queue)

        deliver()
        for n in self.order:
            out: list[Frame] = []
            self.ecus[n].end_step(t_ns, out)
            ended.add(n)
            outs[n] += out
            self._send(out, queue)
            deliver()
        return {n: line(t_ns, ins[n], outs[n]) for n in self.ecus}

    def _send(self, out: list[Frame], queue: deque[Frame]) -> None:
        for f in out:
            queue.extend(self.inject(f))


def _frames(frames: list[Frame]) -> list[dict[str, Any]]:
    return [{"id": fid, "data": data.hex().upper()} for fid, data in frames]


def line(t_ns: int, inputs: list[Frame], outputs: list[Frame]) -> Line:
    """One golden line (JSON-ready)."""
    return {"inputs": {"t_ns": t_ns, "frames": _frames(inputs)},
            "outputs": {"frames": _frames(outputs)}}


def generate(controller: str, n_steps: int = DEFAULT_STEPS) -> dict[str, list[Line]]:
    """Every node's golden lines of ``controller``'s bus over ``n_steps`` instants."""
    if n_steps < MIN_STEPS:
        raise ValueError(f"a golden file needs at least {MIN_STEPS} steps, got {n_steps}")
    n_a = round(n_steps * RESTART_FRACTION)
    segments = [sensor_cycles(controller, "c-road", n_a),
                sensor_cycles(controller, "bump", n_steps - n_a)]
    names = [*controller_nodes(controller), *(f"wheel_{w.lower()}" for w in WHEELS)]
    ecus = {n: build_frame_ecu(n, controller=controller) for n in names}
    period_ns = node_calibration(names[0], controller).control_period_ns
    inject = Injector(fault_schedule(controller))
    bus = FrameBus(ecus, inject)
    lines: dict[str, list[Line]] = {n: [] for n in names}
    k = 0
    for seg in segments:
        for count, sensors in enumerate(seg):
            inject.k, inject.count = k, count
            for n, ln in bus.instant(k * period_ns, sensors).items():
                lines[n].append(ln)
            k += 1
    return lines


def golden_lines(node: str, n_steps: int = DEFAULT_STEPS) -> list[Line]:
    """The golden lines of ``node``."""
    if node not in GOLDEN_NODES:
        raise ValueError(f"no golden file for node {node!r}; nodes: {', '.join(GOLDEN_NODES)}")
    return generate(configuration(node), n_steps)[node]


def write_golden(path: Path, lines: list[Line]) -> None:
    """One compact JSON object per line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        for ln in lines:
            f.write(json.dumps(ln, separators=(",", ":")) + "\n")


def read_golden(path: Path) -> Iterator[tuple[int, list[Frame], list[Frame]]]:
    """``(t_ns, input frames, output frames)`` per line of a golden file."""
    with path.open() as f:
        for text in f:
            ln = json.loads(text)
            yield (ln["inputs"]["t_ns"],
                   [(x["id"], bytes.fromhex(x["data"])) for x in ln["inputs"]["frames"]],
                   [(x["id"], bytes.fromhex(x["data"])) for x in ln["outputs"]["frames"]])


def replay(ecu: FrameEcu, path: Path) -> tuple[int, list[int]]:
    """Replay golden file ``path`` through ``ecu``; (steps, the lines whose outputs differ)."""
    n = 0
    bad = []
    for i, (t_ns, inputs, outputs) in enumerate(read_golden(path)):
        n += 1
        if ecu.step(inputs, t_ns) != outputs:
            bad.append(i)
    return n, bad
