"""Pure fault logic: which frames to drop, hold, copy, corrupt or invent, and when.

No I/O and no clock of its own: every call gets ``now_ns`` (the caller's monotonic
time), so the engine is tested with plain values and python-can ``virtual`` buses. The
bus wrapper (:mod:`hil.faults.injector`) does the sending and waiting.

Run time: a fault's ``start``/``dur`` count from the road start, which the engine takes
to be the first frame of a control-rate message (DBC cycle time <= 20 ms; only the
running road produces those). ``realtime``: run time is ``now_ns`` minus that instant.
``lockstep``: run time is ``(n - 1) * period`` at the ``n``-th frame of that first
control message (one per control cycle), so faults land on the same cycles whatever
the wall-clock pace.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import can

from firmware_py.comm.codec import get_database
from hil.faults.spec import FaultSpec

CONTROL_CYCLE_MS = 20  # messages at this rate or faster mark the running road


@dataclass
class FaultCounts:
    """What one fault did: frames it looked at (matching, while active) and changed."""

    matched: int = 0
    injected: int = 0  # frames dropped, held, copied, corrupted, replaced or generated


class RunClock:
    """Run time (s since the road start) from the frames seen; -inf before the road."""

    def __init__(self, *, lockstep: bool = False, period_ns: int = 20_000_000) -> None:
        self.lockstep = lockstep
        self.period_ns = period_ns
        db = get_database()
        self._control_ids = frozenset(s.frame_id for s in db.messages
                                      if s.cycle_time_ms <= CONTROL_CYCLE_MS)
        self.t0_ns: int | None = None
        self._ref_id: int | None = None
        self._ref_count = 0

    def observe(self, frame_id: int, now_ns: int) -> float:
        """Account one frame; returns the run time in s."""
        if self._ref_id is None and frame_id in self._control_ids:
            self._ref_id = frame_id
            if self.t0_ns is None:  # not preset (a restarted node gets the run's t0)
                self.t0_ns = now_ns
        if frame_id == self._ref_id:
            self._ref_count += 1
        return self.now_s(now_ns)

    def now_s(self, now_ns: int) -> float:
        if self.t0_ns is None:
            return -math.inf
        if self.lockstep:
            return (self._ref_count - 1) * self.period_ns / 1e9
        return (now_ns - self.t0_ns) / 1e9


def _copy(msg: can.Message, data: bytes | bytearray | None = None,
          arbitration_id: int | None = None) -> can.Message:
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id if arbitration_id is None else arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame, channel=msg.channel,
        dlc=len(msg.data) if data is None else len(data),
        data=bytes(msg.data if data is None else data),
        # a frame longer than 8 bytes can only be FD; a shortened FD frame stays FD
        is_fd=msg.is_fd or len(msg.data if data is None else data) > 8,
        bitrate_switch=msg.bitrate_switch)


def flip_bits(data: bytes, n: int, rng: random.Random) -> bytes:
    """``data`` with ``n`` distinct random bits inverted (n capped at its bit count)."""
    nbits = 8 * len(data)
    if nbits == 0:
        return data
    out = list(data)  # byte values: corrupting a payload, not packing signals
    for bit in rng.sample(range(nbits), min(n, nbits)):
        out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


class _Fault:
    """State of one spec inside the engine."""

    def __init__(self, spec: FaultSpec, index: int) -> None:
        self.spec = spec
        self.rng = random.Random(spec.seed * 1000 + index)
        self.ids = frozenset(spec.ids)
        self.counts = FaultCounts()
        self.held: can.Message | None = None  # reorder
        self.history: dict[int, deque[tuple[int, can.Message]]] = {}  # replay
        self.next_gen_ns: int | None = None  # unknown: next generated frame
        dlc = {s.frame_id: s.dlc for s in get_database().messages}
        self.bad_len = {i: (spec.length if spec.length is not None else max(dlc.get(i, 8) - 1, 0))
                        for i in spec.ids}

    def applies(self, direction: str, msg: can.Message, t_s: float) -> bool:
        s = self.spec
        if s.direction != direction or msg.arbitration_id not in self.ids or not s.active(t_s):
            return False
        self.counts.matched += 1
        return s.pct >= 100.0 or self.rng.random() * 100.0 < s.pct

    def remember(self, msg: can.Message, now_ns: int) -> None:
        if self.spec.kind != "replay" or msg.arbitration_id not in self.ids:
            return
        h = self.history.setdefault(msg.arbitration_id, deque())
        h.append((now_ns, _copy(msg)))
        keep_ns = int(self.spec.age_s * 1e9) + 1_000_000_000
        while h and now_ns - h[0][0] > keep_ns:
            h.popleft()

    def old_frame(self, frame_id: int, now_ns: int) -> can.Message | None:
        age_ns = int(self.spec.age_s * 1e9)
        best = None
        for t, m in self.history.get(frame_id, ()):
            if now_ns - t >= age_ns:
                best = m
            else:
                break
        return best

    def apply(self, msg: can.Message, now_ns: int) -> list[tuple[int, can.Message]]:
        """The frames to emit instead of ``msg``: (release time ns, frame)."""
        s = self.spec
        kind = s.kind
        c = self.counts
        if kind == "drop":
            c.injected += 1
            return []
        if kind == "delay":
            c.injected += 1
            return [(now_ns + int(s.delay_ms * 1e6), msg)]
        if kind == "duplicate":
            c.injected += 1
            return [(now_ns, msg), (now_ns, _copy(msg))]
        if kind == "reorder":
            if self.held is None:
                self.held = msg
                return []
            held, self.held = self.held, None
            c.injected += 1
            return [(now_ns, msg), (now_ns, held)]
        if kind == "bitflip":
            c.injected += 1
            return [(now_ns, _copy(msg, flip_bits(bytes(msg.data), s.bits, self.rng)))]
        if kind == "replay":
            old = self.old_frame(msg.arbitration_id, now_ns)
            if old is None:
                return [(now_ns, msg)]
            c.injected += 1
            return [(now_ns, _copy(old))]
        if kind == "dlc":
            n = self.bad_len[msg.arbitration_id]
            data = bytes(msg.data)[:n].ljust(n, b"\0")
            c.injected += 1
            return [(now_ns, _copy(msg, data))]
        return [(now_ns, msg)]


class FaultEngine:
    """All frame faults of one node's bus, applied in spec order."""

    def __init__(self, specs: Sequence[FaultSpec], *, lockstep: bool = False,
                 period_ns: int = 20_000_000) -> None:
        bad = [s.kind for s in specs if not s.is_frame_fault]
        if bad:
            raise ValueError(f"not frame faults (run by the orchestrator): {', '.join(bad)}")
        self.faults = [_Fault(s, i) for i, s in enumerate(specs)]
        self.clock = RunClock(lockstep=lockstep, period_ns=period_ns)

    def on_frame(self, direction: str, msg: can.Message,
                 now_ns: int) -> list[tuple[int, can.Message]]:
        """Frames to pass on for one frame sent (``tx``) or received (``rx``) at ``now_ns``,
        each with its release time (ns, same clock); [] drops it."""
        t_s = self.clock.observe(msg.arbitration_id, now_ns)
        out = [(now_ns, msg)]
        for f in self.faults:
            nxt: list[tuple[int, can.Message]] = []
            for release, m in out:
                if f.applies(direction, m, t_s):
                    f.remember(m, now_ns)  # replay: record before replacing
                    nxt.extend((max(r, release), x) for r, x in f.apply(m, now_ns))
                else:
                    f.remember(m, now_ns)
                    nxt.append((release, m))
            out = nxt
        return out

    def generated(self, now_ns: int) -> list[can.Message]:
        """Frames the engine invents (``unknown``) that are due at ``now_ns``."""
        out: list[can.Message] = []
        t_s = self.clock.now_s(now_ns)
        for f in self.faults:
            s = f.spec
            if s.kind != "unknown" or not s.active(t_s):
                continue
            period_ns = int(1e9 / s.rate_hz)
            if f.next_gen_ns is None:
                f.next_gen_ns = now_ns
            n = 0
            while f.next_gen_ns <= now_ns and n < 1000:
                data = bytes(f.rng.getrandbits(8) for _ in range(8))
                out.append(can.Message(arbitration_id=s.frame_id, data=data,
                                       is_extended_id=False))
                f.counts.injected += 1
                f.next_gen_ns += period_ns
                n += 1
        return out

    def next_generated_ns(self, now_ns: int) -> int | None:
        """When :meth:`generated` next has a frame (None: no generator active now)."""
        t_s = self.clock.now_s(now_ns)
        times = [f.next_gen_ns if f.next_gen_ns is not None else now_ns
                 for f in self.faults if f.spec.kind == "unknown" and f.spec.active(t_s)]
        return min(times) if times else None

    def report(self) -> list[dict[str, object]]:
        """Per fault: its spec and counts (JSON-ready)."""
        return [{"spec": f.spec.text or f.spec.kind, "kind": f.spec.kind,
                 "node": f.spec.node, "matched": f.counts.matched,
                 "injected": f.counts.injected} for f in self.faults]
