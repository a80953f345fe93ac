"""Fuzzing of the codec and of the ECU input paths with random CAN frames.

Each :class:`FuzzTarget` is one receiver: it takes raw frames (``feed``) and returns
what it would put on an actuator (or a downstream command); the harness checks that no
exception escapes and that every output is finite and within its limit. The targets
are the codec and the ECU applications of :mod:`firmware_py.ecu` through their
``step`` contract (:class:`EcuTarget` wraps any of them).

Frames: a sixth random ids and lengths, a sixth DBC ids with a wrong length, the rest DBC
ids with random payloads of the message's real length: a third of all frames as they are
(mostly a bad CRC), a third *authentic* (:meth:`FuzzTarget.authentic`: the receiver's MAC
made valid with its pair key and freshness value, then the E2E CRC with the codec's own
:func:`~firmware_py.comm.e2e.e2e_crc`), so that the range checks, the counters, the
gates and the control laws see arbitrary authentic data and some of it is applied
(:attr:`FuzzResult.applied`: the frames that made the target act). The ECU targets
decode with keys, as a node does (a random key set each). Time advances 0..30 ms per
frame, so freshness timeouts come and go; a wheel's own sensor frame goes out every
20 ms of it.
"""

from __future__ import annotations

import contextlib
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from firmware_py.calibration import default_calibration_path, load_calibration
from firmware_py.comm.auth import Auth, trip_sources
from firmware_py.comm.codec import (
    CanDatabase,
    Decoder,
    DecodeStatus,
    Encoder,
    decode,
    encode,
    get_database,
)
from firmware_py.comm.e2e import e2e_crc
from firmware_py.comm.keys import random_keys
from firmware_py.comm.secoc import Freshness
from firmware_py.ecu.base import Ecu
from firmware_py.signals import WHEELS


class FuzzTarget(Protocol):
    """One receiver under fuzz. ``feed`` returns ``(output name, value, limit)`` triples
    for what reached an actuator (or an outgoing command) because of this frame;
    ``authentic`` makes a frame's MACs for this receiver and its CRC valid; ``applied``
    counts the frames that made it act (its actuating message sent)."""

    name: str
    rx_ids: tuple[int, ...]
    applied: int

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        ...

    def authentic(self, frame_id: int, data: bytes) -> bytes:
        ...


def _stamp_crc(spec: object, data: bytes) -> bytes:
    i = spec.crc_byte_index  # type: ignore[attr-defined]
    return data[:i] + bytes((e2e_crc(spec.data_id, data, i),)) + data[i + 1:]  # type: ignore[attr-defined]


class CodecTarget:
    """The decoder alone (no keys): a good frame must carry finite in-range signals."""

    name = "codec"

    def __init__(self, db: CanDatabase | None = None) -> None:
        self.db = db or get_database()
        self.rx_ids = tuple(s.frame_id for s in self.db.messages)
        self.decoder = Decoder(db=self.db)
        self._ranges = {s.frame_id: self.db.ranges(s.name) for s in self.db.messages}
        self.applied = 0

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        d = self.decoder.decode(frame_id, data)
        if not d.ok:
            return []
        self.applied += 1
        return [(sig, float(d.signals[sig]), max(abs(lo), abs(hi)) + tol)
                for sig, lo, hi, tol in self._ranges[frame_id]]

    def authentic(self, frame_id: int, data: bytes) -> bytes:
        spec = self.db.by_id.get(frame_id)
        return data if spec is None or len(data) != spec.dlc else _stamp_crc(spec, data)


class EcuTarget:
    """Any ECU application (:class:`firmware_py.ecu.base.Ecu`): each frame is decoded
    with the node's keys (a random set) and freshness, accepted and stepped like the node
    runner does; every signal it sends must be finite, ``ForceCmd``/``AppliedForce``
    within ``force_limit_N`` and a signal named in ``limits`` within its bound.
    ``acts``: the messages whose sending counts as the target acting (:attr:`applied`)."""

    def __init__(self, name: str, ecu: Ecu, force_limit_N: float,
                 limits: dict[str, float] | None = None, acts: tuple[str, ...] = ()) -> None:
        self.name = name
        self.ecu = ecu
        self.limits = dict(limits or {})
        db = get_database()
        self.db = db
        self.rx_ids: tuple[int, ...] = tuple(db.spec(n).frame_id for n in ecu.rx_messages)
        keys = random_keys()
        self.freshness = Freshness()
        for source in trip_sources(db):  # every source's trip known (the sync arrived)
            self.freshness.trips[source] = 1
        self.freshness.observe(0)
        self.decoder = Decoder(keys=keys.for_nodes((ecu.dbc_node,)), nodes=(ecu.dbc_node,),
                               freshness=self.freshness)
        self._auth = self.decoder.auth
        self._keys = keys
        self.limit_N = force_limit_N
        self.acts = frozenset(acts)
        self.applied = 0
        self.last_ns = -1

    def authentic(self, frame_id: int, data: bytes) -> bytes:
        """``data`` with the MACs this receiver checks made valid (its pair key, its
        current freshness value) and the CRC redone; unchanged for a wrong length."""
        spec = self.db.by_id.get(frame_id)
        if spec is None or len(data) != spec.dlc:
            return data
        p = self._auth.plans.get(frame_id)
        if p is not None:
            sender = Auth(self.db, self._keys.for_nodes((p.sender,)), (), self.freshness)
            with contextlib.suppress(ValueError):  # no FV for it (e.g. a negative cycle)
                data = sender.protect(frame_id, data)
        return _stamp_crc(spec, data)

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        d = self.decoder.decode(frame_id, data)
        now_ns = max(now_ns, self.last_ns)  # ECU time never goes back
        self.last_ns = now_ns
        tx = self.ecu.step([d], now_ns)
        if self.ecu.waiting:  # the runner's wait timeout: handle the waiting frame now
            tx += self.ecu.flush(now_ns)
        return self._outputs(tx)

    def _outputs(self, tx: list) -> list[tuple[str, float, float]]:
        out: list[tuple[str, float, float]] = []
        for msg, sig in tx:
            self.applied += msg in self.acts
            for k, v in sig.items():
                limit = self.limit_N if k in ("ForceCmd", "AppliedForce") else math.inf
                out.append((k, float(v), self.limits.get(k, limit)))
        return out


class WheelTarget(EcuTarget):
    """A wheel ECU under 4WICS commands. Its own sensor frame goes out every 20 ms of
    fuzz time (its transmit path, which the fuzzer never writes); its applied force must
    stay within the calibration's actuator limit (not the DBC's wider signal range). Half
    of the authentic commands are re-stamped to answer the wheel's latest sensor frame
    (CycleIndex, SensorCounter), so the gate and the limits, not only the freshness
    check, see them; frames with its own sensor ID come from the bus like any other."""

    def __init__(self, wheel: str) -> None:
        from firmware_py.ecu.wheel import WheelEcu

        cal = load_calibration(default_calibration_path("4wics"))
        ecu = WheelEcu(wheel, "4wics", cal.limits, cal.control_period_ns)
        super().__init__(f"wheel_{wheel.lower()}", ecu, cal.limits.force_max_N,
                         acts=(f"WheelStatus_{wheel}",))
        db = get_database()
        self.period_ns = cal.control_period_ns
        self.cmd_id = db.spec(f"LocalCmd_{wheel}").frame_id
        self.sensor = f"WheelSensor_{wheel}"
        self.own = Encoder(ecu.dbc_node, keys=self._keys.for_nodes((ecu.dbc_node,)),
                           freshness=self.freshness)
        self.rng = random.Random(self.cmd_id)
        self.k = -1
        self.latest: tuple[int, int] | None = None  # (CycleIndex, AliveCounter)

    def _own_sensor(self, now_ns: int) -> list[tuple[str, float, float]]:
        out: list[tuple[str, float, float]] = []
        while (self.k + 1) * self.period_ns <= now_ns:
            self.k += 1
            counter = self.own.counters.peek(self.sensor)
            fid, data = self.own.encode(self.sensor, {
                "SprungAcc": 0.0, "UnsprungAcc": 0.0, "SuspDefl": 0.0, "SuspDeflRate": 0.0,
                "SprungAccY": 0.0, "CycleIndex": self.k % 16, "CycleCount": self.k})
            self.latest = (self.k % 16, counter)
            t = max(self.k * self.period_ns, self.last_ns)
            self.last_ns = t
            out += self._outputs(self.ecu.own_sensor(decode(fid, data), t))  # type: ignore[attr-defined]
        return out

    def authentic(self, frame_id: int, data: bytes) -> bytes:
        if frame_id == self.cmd_id and self.latest and self.rng.random() < 0.5:
            spec = self.db.spec(frame_id)
            if len(data) == spec.dlc:
                d = decode(frame_id, _stamp_crc(spec, data))
                if d.signals:
                    sig = {k: v for k, v in d.signals.items() if k != "CRC"}
                    sig["CycleIndex"], sig["SensorCounter"] = self.latest
                    with contextlib.suppress(ValueError):  # unencodable: keep it raw
                        _fid, data = encode(frame_id, sig, strict=False)
        return super().authentic(frame_id, data)

    def feed(self, frame_id: int, data: bytes, now_ns: int) -> list[tuple[str, float, float]]:
        return self._own_sensor(now_ns) + super().feed(frame_id, data, now_ns)


def wheel_target(wheel: str) -> EcuTarget:
    """The wheel ECU of ``wheel`` under 4WICS commands (:class:`WheelTarget`)."""
    return WheelTarget(wheel)


def local_target(wheel: str) -> EcuTarget:
    """The local controller ECU of ``wheel`` (shipped 4WICS calibration)."""
    from firmware_py.ecu.local import LocalEcu

    cal = load_calibration(default_calibration_path("4wics"))
    return EcuTarget(f"local_{wheel.lower()}", LocalEcu(wheel, cal),
                     cal.limits.force_max_N, acts=(f"LocalCmd_{wheel}",))


def center_target(speed_m_s: float = 60 / 3.6) -> EcuTarget:
    """The center ECU: its targets must be finite and within the range the DBC declares
    for them (``AccZ_x`` +/-20, ``AccY_x`` +/-10 m/s^2: what a local may receive)."""
    from firmware_py.ecu.center import CenterEcu

    cal = load_calibration(default_calibration_path("4wics"))
    db = get_database()
    limits = {sig: max(abs(lo), abs(hi)) for name in ("CenterTargetsZ", "CenterTargetsY")
              for sig, lo, hi, _tol in db.ranges(name) if sig.startswith("Acc")}
    return EcuTarget("center", CenterEcu(cal, speed_m_s), math.inf, limits,
                     acts=("CenterTargetsZ",))


def default_targets() -> list[FuzzTarget]:
    """Codec, the four wheel ECUs (4WICS commands), the four locals and the center."""
    out: list[FuzzTarget] = [CodecTarget()]
    out += [wheel_target(w) for w in WHEELS]
    out += [local_target(w) for w in WHEELS]
    out.append(center_target())
    return out


class FrameSource:
    """Random frames (see the module doc), aimed at ``ids`` half of the time; an
    authentic one is made so by ``authentic`` (the target's, see :class:`FuzzTarget`)."""

    def __init__(self, seed: int = 0, ids: Sequence[int] = (),
                 authentic: Callable[[int, bytes], bytes] | None = None) -> None:
        self.rng = random.Random(seed)
        db = get_database()
        self.specs = list(db.messages)
        self.by_id = {s.frame_id: s for s in self.specs}
        self.aim = [self.by_id[i] for i in ids if i in self.by_id] or self.specs
        self.authentic = authentic or CodecTarget(db).authentic

    def frame(self) -> tuple[int, bytes]:
        r = self.rng
        kind = r.random()
        if kind < 1 / 6:
            n = r.randint(0, 64)
            return r.getrandbits(11), r.randbytes(n)
        spec = r.choice(self.aim) if r.random() < 0.5 else r.choice(self.specs)
        if kind < 1 / 3:  # wrong length (a classic or an FD length)
            n = r.choice([k for k in (*range(9), 12, 16, 20, 24, 32) if k != spec.dlc])
            return spec.frame_id, r.randbytes(n)
        data = r.randbytes(spec.dlc)  # the message's real length
        if kind >= 2 / 3:  # authentic: MAC and CRC valid over random signals
            data = self.authentic(spec.frame_id, data)
        return spec.frame_id, data


@dataclass
class FuzzResult:
    target: str
    frames: int = 0
    outputs: int = 0  # actuator values checked
    escapes: int = 0  # exceptions out of feed
    violations: int = 0  # NaN/inf or beyond the limit
    applied: int = 0  # frames that made the target act (a command applied, sent)
    statuses: dict[str, int] = field(default_factory=dict)
    first_problem: str = ""
    seconds: float = 0.0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def as_dict(self) -> dict[str, object]:
        return {"target": self.target, "frames": self.frames, "outputs": self.outputs,
                "escapes": self.escapes, "violations": self.violations,
                "applied": self.applied,
                "frames_per_s": round(self.frames_per_s), "seconds": round(self.seconds, 3),
                "first_problem": self.first_problem}


def fuzz_target(target: FuzzTarget, frames: int, seed: int = 0) -> FuzzResult:
    """Feed ``frames`` random frames to ``target``; count escapes and limit violations."""
    src = FrameSource(seed, target.rx_ids, getattr(target, "authentic", None))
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
    res.applied = int(getattr(target, "applied", 0))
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
