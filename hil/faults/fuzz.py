"""Fuzzing of the codec and of the ECU input paths with random CAN frames.

Each :class:`FuzzTarget` is one receiver: it takes raw frames (``feed``) and returns
what it would put on an actuator (or a downstream command); the harness checks that no
exception escapes and that every output is finite and within its limit. Targets use
only the stable firmware entry points (codec decode, :mod:`firmware_py.comm.freshness`
health, :mod:`firmware_py.comm.safety` gates, the controller layers); pointing the
harness at other ECU classes means adding a target with the same two methods.

Frames: a third random ids and lengths, a third DBC ids with random payloads (mostly
bad CRC), a third DBC ids with random payloads and a *valid* E2E CRC (stamped with the
codec's own :func:`~firmware_py.comm.e2e.e2e_crc`), so that the range checks, the
counters and the control laws see arbitrary authentic-looking data. Time advances
0..30 ms per frame, so freshness timeouts come and go.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.codec import (
    CanDatabase,
    Decoded,
    Decoder,
    DecodeStatus,
    Encoder,
    get_database,
)
from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.freshness import MessageHealth
from firmware_py.comm.safety import LocalGateConfig, LocalSafetyGate, WheelSafetyGate
from firmware_py.controllers.center_layer import CenterInputs, CenterLayer
from firmware_py.controllers.local_layer import LocalInputs, LocalLayer
from firmware_py.signals import WHEELS, LocalReport, RoadPreview, WheelSensors

DBC_FORCE_LIMIT_N = 6000.0  # ForceCmd / AppliedForce range in the DBC


class FuzzTarget(Protocol):
    """One receiver under fuzz. ``feed`` returns ``(output name, value, limit)`` triples
    for what reached an actuator (or an outgoing command) because of this frame."""

    name: str
    rx_ids: tuple[int, ...]

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        ...


class CodecTarget:
    """The decoder alone: a good frame must carry finite in-range signals."""

    name = "codec"

    def __init__(self, db: CanDatabase | None = None) -> None:
        self.db = db or get_database()
        self.rx_ids = tuple(s.frame_id for s in self.db.messages)
        self.decoder = Decoder(db=self.db)
        self._ranges = {s.frame_id: self.db.ranges(s.name) for s in self.db.messages}

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        d = self.decoder.decode(frame_id, data)
        if not d.ok:
            return []
        return [(sig, float(d.signals[sig]), max(abs(lo), abs(hi)) + tol)
                for sig, lo, hi, tol in self._ranges[frame_id]]


class WheelEcuTarget:
    """The wheel ECU input path: command health + :class:`WheelSafetyGate` -> applied force."""

    def __init__(self, wheel: str = "FR", command: str = "LocalCmd_") -> None:
        db = get_database()
        self.name = f"wheel_{wheel.lower()}"
        self.msg = f"{command}{wheel}"
        self.rx_ids: tuple[int, ...] = (db.spec(self.msg).frame_id,)
        self.decoder = Decoder()
        self.health = MessageHealth.for_message(self.msg)
        self.gate = WheelSafetyGate()

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        d = self.decoder.decode(frame_id, data)
        if d.name != self.msg:
            return []
        self.health.update(d, now_ns)
        g = self.gate.update(self.health, now_ns)
        return [("AppliedForce", g.force_N, DBC_FORCE_LIMIT_N)]


class _Monitored:
    """Decoder plus one :class:`MessageHealth` per RX message, as a node runner keeps."""

    def _monitor(self, names: Sequence[str]) -> None:
        db = get_database()
        self.health = {n: MessageHealth.for_message(n) for n in names}
        self.rx_ids: tuple[int, ...] = tuple(db.spec(n).frame_id for n in names)
        self.decoder = Decoder()

    def _account(self, frame_id: int, data: bytes, now_ns: int) -> Decoded | None:
        """Decode and account one frame; None unless it is a monitored message."""
        d = self.decoder.decode(frame_id, data)
        h = self.health.get(d.name)
        if h is None:
            return None
        h.update(d, now_ns)
        return d


class LocalEcuTarget(_Monitored):
    """The local controller input path: target/sensor health, :class:`LocalLayer` and
    :class:`LocalSafetyGate` (as the local node wires them) -> ForceCmd."""

    def __init__(self, wheel: str = "FR") -> None:
        self.wheel = wheel
        self.name = f"local_{wheel.lower()}"
        cal = load_calibration(default_calibration_path("4wics"))
        assert cal.locals is not None
        i = WHEELS.index(wheel)
        self.limit_N = cal.limits.force_max_N
        self.layer = LocalLayer(cal.locals[i], cal.limits)
        self.gate = LocalSafetyGate(LocalGateConfig(
            force_limit_N=cal.limits.force_max_N,
            force_rate_limit_N_per_s=cal.limits.force_rate_max_N_s,
            nominal_cycle_ns=cal.control_period_ns))
        self.sensor = f"WheelSensor_{wheel}"
        self._monitor(("CenterTargetsZ", "CenterTargetsY", self.sensor))
        self.last_ns = -1

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        d = self._account(frame_id, data, now_ns)
        if d is None or d.name != self.sensor or now_ns <= self.last_ns:
            return []
        h = self.health[self.sensor]
        self.last_ns = now_ns
        if not d.ok:
            if h.valid(now_ns):
                return []
            g = self.gate.update(False, False, 0.0, now_ns)
            return [("ForceCmd", g.force_N, self.limit_N)]
        s = d.signals
        wheel = WheelSensors(float(s["SprungAcc"]), float(s["UnsprungAcc"]),
                             float(s["SuspDefl"]), float(s["SuspDeflRate"]),
                             float(s["SprungAccY"]))
        tz = self.health["CenterTargetsZ"]
        w = self.wheel
        out = self.layer.update(LocalInputs(tz.value(f"AccZ_{w}"),
                                            self.health["CenterTargetsY"].value(f"AccY_{w}"),
                                            wheel), now_ns)
        g = self.gate.update(tz.valid(now_ns), True, out.force_N, now_ns)
        return [("ForceCmd", g.force_N, self.limit_N)]


class CenterEcuTarget(_Monitored):
    """The center input path: preview and report health, :class:`CenterLayer` -> the
    targets it sends (finite; the encoder saturates them to the DBC range)."""

    name = "center"

    def __init__(self, speed_m_s: float = 60 / 3.6) -> None:
        cal = load_calibration(default_calibration_path("4wics"))
        assert cal.center is not None
        self.layer = CenterLayer(cal.center, speed_m_s, cal.control_period_s)
        self.reports = tuple(f"LocalReport_{w}" for w in WHEELS)
        self._monitor(("BodyPreview", *self.reports))
        self.encoder = Encoder("CENTER")

    def _report(self, name: str, now_ns: int) -> LocalReport | None:
        h = self.health[name]
        if not h.valid(now_ns):
            return None
        return LocalReport(h.value("ActualAccZ"), h.value("ActualAccY"), h.value("TrackingError"))

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        d = self._account(frame_id, data, now_ns)
        if d is None or d.name != "BodyPreview" or not d.ok:
            return []
        s = d.signals
        preview = RoadPreview(float(s["RoadZ_FR"]), float(s["RoadZ_FL"]),
                              float(s["RoadY_FR"]), float(s["RoadY_FL"]))
        r = tuple(self._report(n, now_ns) for n in self.reports)
        out = self.layer.update(CenterInputs(preview, (r[0], r[1], r[2], r[3])), now_ns)
        sent = {f"AccZ_{w}": out.target_z_m_s2[i] for i, w in enumerate(WHEELS)}
        self.encoder.encode("CenterTargetsZ", sent, strict=False)  # NaN would raise here
        return [(k, float(v), math.inf) for k, v in sent.items()]


def default_targets() -> list[FuzzTarget]:
    """Codec, the four wheel ECUs (4WICS commands), the four locals and the center."""
    out: list[FuzzTarget] = [CodecTarget()]
    out += [WheelEcuTarget(w) for w in WHEELS]
    out += [LocalEcuTarget(w) for w in WHEELS]
    out.append(CenterEcuTarget())
    return out


class FrameSource:
    """Random frames (see the module doc), aimed at ``ids`` half of the time."""

    def __init__(self, seed: int = 0, ids: Sequence[int] = ()) -> None:
        self.rng = random.Random(seed)
        db = get_database()
        self.specs = list(db.messages)
        self.by_id = {s.frame_id: s for s in self.specs}
        self.aim = [self.by_id[i] for i in ids if i in self.by_id] or self.specs

    def frame(self) -> tuple[int, bytes]:
        r = self.rng
        kind = r.random()
        if kind < 1 / 3:
            n = r.randint(0, 8)
            return r.getrandbits(11), r.randbytes(n)
        spec = r.choice(self.aim) if r.random() < 0.5 else r.choice(self.specs)
        data = r.randbytes(8)
        if kind < 0.4:  # wrong length
            n = r.choice([k for k in range(9) if k != spec.dlc])
            return spec.frame_id, data[:n]
        if kind >= 2 / 3:  # authentic-looking: valid E2E CRC over random signals
            i = spec.crc_byte_index
            data = data[:i] + bytes((e2e_crc(spec.data_id, data, i),)) + data[i + 1:]
        return spec.frame_id, data[: spec.dlc]


@dataclass
class FuzzResult:
    target: str
    frames: int = 0
    outputs: int = 0  # actuator values checked
    escapes: int = 0  # exceptions out of feed
    violations: int = 0  # NaN/inf or beyond the limit
    statuses: dict[str, int] = field(default_factory=dict)
    first_problem: str = ""
    seconds: float = 0.0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def as_dict(self) -> dict[str, object]:
        return {"target": self.target, "frames": self.frames, "outputs": self.outputs,
                "escapes": self.escapes, "violations": self.violations,
                "frames_per_s": round(self.frames_per_s), "seconds": round(self.seconds, 3),
                "first_problem": self.first_problem}


def fuzz_target(target: FuzzTarget, frames: int, seed: int = 0) -> FuzzResult:
    """Feed ``frames`` random frames to ``target``; count escapes and limit violations."""
    src = FrameSource(seed, target.rx_ids)
    res = FuzzResult(target.name)
    now = 0
    rng = random.Random(seed + 1)
    t0 = time.perf_counter()
    for _ in range(frames):
        fid, data = src.frame()
        now += rng.randrange(0, 30_000_000)
        res.frames += 1
        try:
            outs = target.feed(fid, data, now)
        except Exception as exc:  # the property under test: nothing escapes
            res.escapes += 1
            res.first_problem = res.first_problem or f"0x{fid:X} {data.hex()}: {exc!r}"
            continue
        for name, value, limit in outs:
            res.outputs += 1
            if not math.isfinite(value) or abs(value) > limit:
                res.violations += 1
                res.first_problem = res.first_problem or (
                    f"0x{fid:X} {data.hex()}: {name} = {value} beyond {limit}")
    res.seconds = time.perf_counter() - t0
    return res


def fuzz_all(frames: int, seed: int = 0,
             targets: Callable[[], list[FuzzTarget]] = default_targets) -> list[FuzzResult]:
    """``frames`` frames per target, all targets of ``targets()``."""
    return [fuzz_target(t, frames, seed + k) for k, t in enumerate(targets())]


def decode_status_histogram(frames: int, seed: int = 0) -> dict[str, int]:
    """How the codec classified ``frames`` random frames (shows the generator's mix)."""
    src = FrameSource(seed)
    dec = Decoder()
    out: dict[str, int] = {s.value: 0 for s in DecodeStatus}
    for _ in range(frames):
        out[dec.decode(*src.frame()).status.value] += 1
    return out
