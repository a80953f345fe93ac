"""Frozen frame-level golden vectors: ``fourwics firmware golden --node NODE``.

The inputs are the sensor measurements of offline runs
(:func:`hil.sim.offline.run_offline`): c-road, then bump with every sensor ECU
restarted (the body ECU and the four wheel ECUs: a new trip, alive counters and cycle
count back at 0, a counter discontinuity). Around them run the CPython frame-level ECUs
(:class:`~firmware_py.ecu.frames.FrameEcu`) of one configuration on a zero-delay bus
(4wics: center, the four locals, the four wheels; centralized: it and the four wheels),
open loop (the recorded sensors do not see the commands), with injected faults: lost
frames (targets long enough for HOLD, DECAY and PASSIVE; sensors long enough to go
stale), bad CRC, bad MAC, repeated (stale) frames, out-of-range values, a frame with a
wheel's own sensor ID from someone else, and the restart. The body ECU's frames come
from a source encoder here; each wheel sends its own sensor frame (its transmit path,
the line's ``"transmit"``). A frame is never delivered back to its sender; one a node
receives after its instant ended (a flushed command's answer) is in its next instant.
Each line of ``NODE.jsonl`` is one instant of one node: ``{"inputs": {"t_ns": ...,
"frames": [{"id": ..., "data": "HEX"}], "transmit": [[message, {signals}]]},
"outputs": {"frames": [...]}}`` (``transmit`` only where the node sent its own frame;
``"reset": true`` where it was powered on again before the instant).

The frames carry MACs under the public **development keys**, asked for by name: frozen
vectors need fixed keys, and these protect nothing.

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

from firmware_py.comm.auth import Auth, sync_message
from firmware_py.comm.codec import Encoder, get_database
from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.keys import development_keys
from firmware_py.comm.secoc import Freshness
from firmware_py.ecu.frames import (
    SYNC_PERIOD_NS,
    Frame,
    FrameEcu,
    build_frame_ecu,
    node_calibration,
)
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
        # repeated authenticated frames are stale (BAD_MAC); the others REPEATED
        for k, msg in ((900, "WheelSensor_FR"), (910, "CenterTargetsZ"), (920, "LocalCmd_FR"),
                       (930, "BodyPreview"), (940, "LocalReport_FR"),
                       *((941 + i, f"WheelStatus_{w}") for i, w in enumerate(WHEELS))):
            _span(s, k, k, "repeat", msg)
        for k, msg in ((1000, "WheelSensor_FR"), (1010, "CenterTargetsZ"),
                       (1020, "LocalCmd_FR"), (1030, "BodyPreview"), (1040, "WheelSensor_RL")):
            _span(s, k, k, "range", msg)
        _span(s, 1100, 1102, "crc", "WheelSensor_FL")  # 3 bad in a row: invalid
        _span(s, 1200, 1201, "spoof", "WheelSensor_FR")  # its own ID from someone else
    else:
        _span(s, 200, 202, "drop", "WheelSensor_FL")  # incomplete cycles
        _span(s, 300, 312, "drop", "BodyImu1")  # no commands: the wheels time out
        for k, msg in ((400, "BodyImu1"), (410, "WheelSensor_RR"), (420, "CentralCmd_FR")):
            _span(s, k, k, "crc", msg)
        _span(s, 500, 500, "mac", "CentralCmd_FR")
        _span(s, 550, 550, "spoof", "WheelSensor_FR")
        for k, msg in ((600, "BodyImu2"), (610, "WheelSensor_FR"), (620, "CentralCmd_FR")):
            _span(s, k, k, "repeat", msg)
        for k, msg in ((700, "WheelSensor_FR"), (710, "BodyImu1"), (720, "CentralCmd_FR")):
            _span(s, k, k, "range", msg)
    return s


class Injector:
    """Applies a :data:`Schedule` to the frames on the bus at cycle ``k`` (``count``: the
    sensors' cycle count, ``trip``: their trip counter, the freshness value a genuine
    sender protects with). The first frame it returns is the sender's; another one is
    someone else's (a spoofed frame: delivered to the sender too)."""

    def __init__(self, schedule: Schedule) -> None:
        self.schedule = schedule
        self.db = get_database()
        self.auth = Auth(self.db, development_keys(), (), Freshness())
        self.last: dict[int, bytes] = {}  # the previous frame of each id (repeat)
        self.k = 0
        self.count = 0
        self.trip = 1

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
            if kind == "spoof":  # someone else sends under this ID: a plausible frame
                return [frame, (fid, self._bad_mac(fid, data))]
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
            fvm = self.auth.freshness
            fvm.observe(self.count)
            fvm.trips = {s: self.trip for s in ("BODY", *(f"WHEEL_{w}" for w in WHEELS))}
            return self.auth.protect(fid, raw)
        i = spec.crc_byte_index
        return raw[:i] + bytes((e2e_crc(spec.data_id, raw, i),)) + raw[i + 1:]


SensorTx = tuple[str, str, dict[str, Any]]  # (DBC sender, message, signals)


def sensor_cycles(controller: str, scenario: str, n_cycles: int) -> list[list[SensorTx]]:
    """What the sensor ECUs send at each control cycle of an offline run of
    ``n_cycles`` (sender, message, signals; ``CycleCount`` from 0)."""
    from hil.rig.sensors import sensor_frames
    from hil.sim.offline import SimConfig, run_offline

    cal = node_calibration("center" if controller == "4wics" else "centralized", controller)
    period_ns = cal.control_period_ns
    cycles: list[list[SensorTx]] = [[] for _ in range(n_cycles)]

    def hook(k: int, meas: Any, forces: Any) -> None:
        if k < n_cycles:
            cycles[k] = sensor_frames(meas, k)

    run_offline(SimConfig(scenario=scenario, controller=controller,
                          duration_s=n_cycles * period_ns / 1e9, development_keys=True),
                on_cycle=hook)
    if not all(cycles):
        raise ValueError(f"the {scenario} run gave fewer than {n_cycles} cycles")
    return cycles


class BodySource:
    """The body ECU's frames (a freshness source: its trip, TripSync at start-up and
    every 500 ms) under the development keys; :meth:`restart` is a power-on."""

    def __init__(self) -> None:
        self.fvm = Freshness()
        self.encoder = Encoder("BODY", keys=development_keys().for_nodes(("BODY",)),
                               freshness=self.fvm)
        self.restart()

    def restart(self) -> None:
        self.encoder.reset()
        self.fvm.start_trip("BODY")
        self._next_sync_ns: int | None = None

    def frames(self, t_ns: int, signals: list[tuple[str, dict[str, Any]]]) -> list[Frame]:
        out: list[Frame] = []
        if self._next_sync_ns is None or t_ns >= self._next_sync_ns:
            self._next_sync_ns = (t_ns if self._next_sync_ns is None
                                  else self._next_sync_ns) + SYNC_PERIOD_NS
            out.append(self.encoder.encode(sync_message("BODY"),
                                           {"TripCounter": self.fvm.trips["BODY"]}))
        out += [self.encoder.encode(name, sig, strict=False) for name, sig in signals]
        return out


class FrameBus:
    """Frame-level ECUs on a zero-delay bus, one instant at a time (breadth first, as
    the offline runner); records each node's :data:`Line` per instant. A frame is never
    delivered back to its sender (a CAN controller does not receive its own frames)."""

    def __init__(self, ecus: dict[str, FrameEcu], inject: Callable[[Frame], list[Frame]]
                 ) -> None:
        self.ecus = ecus
        self.inject = inject
        self.order = [n for n in END_ORDER if n in ecus]
        self._carry: dict[str, list[Frame]] = {n: [] for n in ecus}
        self.body = BodySource()

    def instant(self, t_ns: int, sensors: list[SensorTx]) -> dict[str, Line]:
        """Every ECU's inputs and outputs at ``t_ns``: the sensor ECUs send first (the
        body ECU, then each wheel its own frame)."""
        ins: dict[str, list[Frame]] = {n: [] for n in self.ecus}
        outs: dict[str, list[Frame]] = {n: [] for n in self.ecus}
        tx: dict[str, list[tuple[str, dict[str, Any]]]] = {n: [] for n in self.ecus}
        ended: set[str] = set()
        queue: deque[tuple[str | None, Frame]] = deque()
        for n, carried in self._carry.items():  # late frames of the last instant first
            for f in carried:
                ins[n].append(f)
                self.ecus[n].receive(f[0], f[1], t_ns, outs[n])
            self._send(n, outs[n], queue)
            self._carry[n] = []
        body = [(name, sig) for sender, name, sig in sensors if sender == "BODY"]
        self._send("BODY", self.body.frames(t_ns, body), queue)
        for sender, name, sig in sensors:
            node = sender.lower()
            if node in self.ecus:
                tx[node].append((name, sig))
                out: list[Frame] = []
                self.ecus[node].transmit(name, sig, t_ns, out)
                outs[node] += out
                self._send(node, out, queue)

        def deliver() -> None:
            while queue:
                sender, f = queue.popleft()
                for n, ecu in self.ecus.items():
                    if f[0] not in ecu.rx_ids or n == sender:
                        continue
                    if n in ended:
                        self._carry[n].append(f)
                        continue
                    ins[n].append(f)
                    out: list[Frame] = []
                    ecu.receive(f[0], f[1], t_ns, out)
                    outs[n] += out
                    self._send(n, out, queue)

        deliver()
        for n in self.order:
            out = []
            self.ecus[n].end_step(t_ns, out)
            ended.add(n)
            outs[n] += out
            self._send(n, out, queue)
            deliver()
        return {n: line(t_ns, ins[n], outs[n], tx[n]) for n in self.ecus}

    def _send(self, sender: str, out: list[Frame], queue: deque[tuple[str | None, Frame]]
              ) -> None:
        for f in out:
            got = self.inject(f)
            queue.extend((sender if i == 0 else None, g) for i, g in enumerate(got))

    def restart_sensors(self) -> None:
        """Every sensor ECU powers on again: the body ECU and the wheels (new trips)."""
        self.body.restart()
        for n, ecu in self.ecus.items():
            if n.startswith("wheel_"):
                ecu.reset()


def _frames(frames: list[Frame]) -> list[dict[str, Any]]:
    return [{"id": fid, "data": data.hex().upper()} for fid, data in frames]


def line(t_ns: int, inputs: list[Frame], outputs: list[Frame],
         transmit: list[tuple[str, dict[str, Any]]] | None = None) -> Line:
    """One golden line (JSON-ready)."""
    ins: dict[str, Any] = {"t_ns": t_ns, "frames": _frames(inputs)}
    if transmit:
        ins["transmit"] = [[name, sig] for name, sig in transmit]
    return {"inputs": ins, "outputs": {"frames": _frames(outputs)}}


def generate(controller: str, n_steps: int = DEFAULT_STEPS) -> dict[str, list[Line]]:
    """Every node's golden lines of ``controller``'s bus over ``n_steps`` instants."""
    if n_steps < MIN_STEPS:
        raise ValueError(f"a golden file needs at least {MIN_STEPS} steps, got {n_steps}")
    n_a = round(n_steps * RESTART_FRACTION)
    segments = [sensor_cycles(controller, "c-road", n_a),
                sensor_cycles(controller, "bump", n_steps - n_a)]
    names = [*controller_nodes(controller), *(f"wheel_{w.lower()}" for w in WHEELS)]
    keys = development_keys()  # frozen vectors: the public set, asked for by name
    ecus = {n: build_frame_ecu(n, keys, controller=controller) for n in names}
    period_ns = node_calibration(names[0], controller).control_period_ns
    inject = Injector(fault_schedule(controller))
    bus = FrameBus(ecus, inject)
    lines: dict[str, list[Line]] = {n: [] for n in names}
    k = 0
    for seg_index, seg in enumerate(segments):
        if seg_index:
            bus.restart_sensors()
        inject.trip = seg_index + 1
        for count, sensors in enumerate(seg):
            inject.k, inject.count = k, count
            for n, ln in bus.instant(k * period_ns, sensors).items():
                if seg_index and count == 0 and n.startswith("wheel_"):
                    ln["inputs"]["reset"] = True  # powered on again before this instant
                lines[n].append(ln)
            k += 1
    return lines


def write_golden(path: Path, lines: list[Line]) -> None:
    """One compact JSON object per line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        for ln in lines:
            f.write(json.dumps(ln, separators=(",", ":")) + "\n")


def read_golden(path: Path) -> Iterator[tuple[int, list[Frame], list[Frame],
                                              list[tuple[str, dict[str, Any]]]]]:
    """``(t_ns, input frames, output frames, own frames sent)`` per line of a golden file
    (:func:`golden_steps` also gives each line's power-on flag)."""
    for t_ns, ins, outs, tx, _reset in golden_steps(path):
        yield t_ns, ins, outs, tx


def golden_steps(path: Path) -> Iterator[tuple[int, list[Frame], list[Frame],
                                               list[tuple[str, dict[str, Any]]], bool]]:
    """As :func:`read_golden`, with ``reset``: the node powered on before the instant."""
    with path.open() as f:
        for text in f:
            ln = json.loads(text)
            ins = ln["inputs"]
            yield (ins["t_ns"], [(x["id"], bytes.fromhex(x["data"])) for x in ins["frames"]],
                   [(x["id"], bytes.fromhex(x["data"])) for x in ln["outputs"]["frames"]],
                   [(m, s) for m, s in ins.get("transmit", [])], bool(ins.get("reset")))


def replay(ecu: FrameEcu, path: Path) -> tuple[int, list[int]]:
    """Replay golden file ``path`` through ``ecu``; (steps, the lines whose outputs differ)."""
    n = 0
    bad = []
    for i, (t_ns, inputs, outputs, transmit, reset) in enumerate(golden_steps(path)):
        n += 1
        if reset:
            ecu.reset()
        if ecu.step(inputs, t_ns, transmit) != outputs:
            bad.append(i)
    return n, bad
