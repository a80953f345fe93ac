"""Portable frame layer of an ECU node (runs unchanged on CPython and MicroPython).

What :class:`firmware_py.ecu.frames.FrameEcu` does around an ECU application, for the
portable cores (:class:`~firmware_py.local_core.LocalCore`) and without cantools: the
compiled codec plan (:mod:`firmware_py.comm.plan`, its message tables emitted as a
module of literals), alive counters, the E2E CRC, the MACs of the node's pair keys
(:mod:`firmware_py.comm.secoc`) with one freshness manager, and ``Status_<NODE>``
every status period. Decoding follows the codec's order: the MAC first (a failure is
BAD_MAC and leaves the counters alone), then length, CRC, range and counter.

``config`` (JSON-ready, written by the MicroPython build): ``node`` (DBC node),
``status_period_ns``, ``keys`` (``[[sender, receiver, hex key], ...]``), ``auth``
(``{id: layout}``, the portable message layouts of :mod:`firmware_py.comm.secoc`,
``A_*``), ``state`` (the non-volatile SecOC state, None: a first start) and
``state_path`` (where a board keeps it; its ``main.py`` writes it when due).

Portable subset: no dataclasses, enums, f-strings or typing at runtime.
"""

from binascii import unhexlify

try:
    from firmware_py.comm import plan as rt
    from firmware_py.comm.secoc import COUNT, Authenticator, Freshness, FreshnessError, MacKey
except ImportError:  # pragma: no cover - MicroPython: the modules sit side by side
    import plan as rt  # type: ignore[no-redef]
    from secoc import (  # type: ignore[no-redef]
        COUNT,
        Authenticator,
        Freshness,
        FreshnessError,
        MacKey,
    )

try:  # noqa: SIM105 - only for the type comments; MicroPython has no typing
    from typing import Any, Optional  # noqa: F401
except ImportError:  # pragma: no cover
    pass

COUNTER_MOD = 16
CYCLE_MAX = 0xFFFFFFFF  # secoc.CYCLE_MAX: the last cycle of a trip
BAD_MAC = "bad_mac"
BAD_DLC = "bad_dlc"
BAD_CRC = "bad_crc"
OUT_OF_RANGE = "out_of_range"
REPEATED = "repeated"
SKIPPED = "skipped"
OK = "ok"


class FrameCodec:
    """Decoder and encoder of one DBC node over the plan ``messages`` (a tuple of
    message plans); ``config["state"]``: its non-volatile SecOC state (None: a first
    start)."""

    def __init__(self, messages, config):
        # type: (tuple, dict) -> None
        self.node = config["node"]
        self.by_id = rt.by_id(messages)
        self.by_name = rt.by_name(messages)
        keys = {}
        for sender, receiver, key in config["keys"]:
            keys[(sender, receiver)] = MacKey(unhexlify(key))
        entries = {}
        for fid, a in config["auth"].items():
            entries[int(fid)] = a
        self.freshness = Freshness()
        if config.get("state"):
            self.freshness.load(config["state"])
        self.auth = Authenticator(entries, keys, (self.node,), self.freshness)
        self.reset()

    def reset(self):
        # type: () -> None
        self.freshness.reset()
        self.freshness.observe(0)  # a run starts at cycle 0 (as the HIL's FrameIO)
        self.rx_last = {}  # type: dict
        self.tx_next = {}  # type: dict

    def decode(self, fid, data):
        # type: (int, bytes) -> dict
        """A frame dict ``{"name", "ok", "counter", "signals", "status"}``."""
        msg = self.by_id[fid]
        name = msg[rt.M_NAME]
        fv = None
        if fid in self.auth.verify and len(data) == msg[rt.M_LEN] and rt.crc_ok(msg, data):
            fv = self.auth.check(fid, data)
            if fv is None:
                return {"name": name, "ok": False, "counter": None, "signals": {},
                        "status": BAD_MAC}
        if len(data) != msg[rt.M_LEN]:
            return {"name": name, "ok": False, "counter": None, "signals": {},
                    "status": BAD_DLC}
        if not rt.crc_ok(msg, data):
            return {"name": name, "ok": False, "counter": None, "signals": {},
                    "status": BAD_CRC}
        sigs = msg[rt.M_SIGNALS]
        values = [0] * len(sigs)
        n_bad = rt.decode_into(msg, data, values)
        signals = {}
        for i in range(len(sigs)):
            signals[sigs[i][rt.S_NAME]] = values[i]
        counter = values[msg[rt.M_COUNTER]]
        last = self.rx_last.get(fid)
        self.rx_last[fid] = counter
        status = OK
        if last is not None:
            delta = (counter - last) % COUNTER_MOD
            if delta == 0:
                status = REPEATED
            elif delta != 1:
                status = SKIPPED
        if n_bad:
            status = OUT_OF_RANGE
        ok = status in (OK, SKIPPED)
        if ok and fv is not None:
            self.auth.accept(fid, fv)
        return {"name": name, "ok": ok, "counter": counter, "signals": signals,
                "status": status}

    def encode(self, name, signals):
        # type: (str, dict) -> Optional[tuple]
        """``(id, data)`` with counter, MACs and CRC; None when a value is NaN or there
        is no freshness value (not sent, its alive counter unused)."""
        msg = self.by_name[name]
        sigs = msg[rt.M_SIGNALS]
        values = [0] * len(sigs)
        counter = self.tx_next.get(name, 0)
        for i in range(len(sigs)):
            s = sigs[i][rt.S_NAME]
            if i == msg[rt.M_COUNTER]:
                values[i] = counter
            elif i != msg[rt.M_CRC_SIGNAL]:
                values[i] = signals.get(s, 0)  # MAC signals: filled below
        count = signals.get("CycleCount")
        if count is not None and not 0 <= count <= CYCLE_MAX:
            return None
        if rt.limit(msg, values, True) >= 0:
            return None
        buf = rt.encode_into(msg, values, bytearray(msg[rt.M_LEN]))
        fid = msg[rt.M_ID]
        e = self.auth.entries.get(fid)
        if e is not None:
            if e[9] == COUNT and count is not None:
                self.freshness.observe(count)
            try:
                buf = self.auth.protect(fid, bytes(buf))
            except FreshnessError:
                return None
            buf[e[2]] = rt.e2e_crc(msg, buf)
        self.tx_next[name] = (counter + 1) % COUNTER_MOD
        return fid, bytes(buf)


class FrameNode:
    """A portable core (``step(frames, now_ns)``, ``open_ns``, ``flush(now_ns)``,
    ``state``) behind a :class:`FrameCodec`; ``faults(now_ns)`` gives
    ``Status_<NODE>.Faults``. :meth:`step` is one instant, as ``FrameEcu.step``."""

    def __init__(self, core, codec, faults, status_period_ns):
        # type: (Any, FrameCodec, Any, int) -> None
        self.core = core
        self.codec = codec
        self.faults = faults
        self.status_period_ns = status_period_ns
        self.status_msg = "Status_" + codec.node
        self.rx_ids = set()
        for name in core.health:
            self.rx_ids.add(codec.by_name[name][rt.M_ID])
        self.reset()

    def reset(self):
        # type: () -> None
        self.core.reset()
        self.codec.reset()
        self.next_status_ns = None  # type: Optional[int]
        self.bad_ns = None  # type: Optional[int]
        self.encode_errors = 0

    def _send(self, tx, out):
        # type: (list, list) -> None
        for name, signals in tx:
            f = self.codec.encode(name, signals)
            if f is None:
                self.encode_errors += 1
            else:
                out.append(f)

    def step(self, frames, now_ns):
        # type: (list, int) -> list
        out = []  # type: list
        core = self.core
        for fid, data in frames:
            if fid not in self.rx_ids:
                continue
            d = self.codec.decode(fid, data)
            if not d["ok"]:
                self.bad_ns = now_ns
            self._send(core.step([d], now_ns), out)
        if core.open_ns is not None:  # a cycle still gathering its inputs
            self._send(core.flush(now_ns), out)
        self._send(core.step([], now_ns), out)
        nxt = self.next_status_ns
        if nxt is None or now_ns >= nxt:
            self.next_status_ns = (now_ns if nxt is None else nxt) + self.status_period_ns
            self._send([(self.status_msg, {
                "State": core.state, "ComputeTimeUs": 0, "DeadlineMisses": 0,
                "Faults": self.faults(self, now_ns) & 0xFF})], out)
        return out


def local_faults(node, now_ns):
    # type: (Any, int) -> int
    """``Status_LOCAL_x.Faults`` (as ``LocalEcu.faults``): bit 0 target stale, 1 sensor
    stale, 2 wheel status stale, 3 force limited, 4 a bad frame within a status period."""
    core = node.core
    h = core.health
    bad = node.bad_ns is not None and now_ns - node.bad_ns <= node.status_period_ns
    return (int(not h["CenterTargetsZ"].valid(now_ns))
            | int(not h[core.sensor_msg].valid(now_ns)) << 1
            | int(not h["WheelStatus_" + core.wheel].valid(now_ns)) << 2
            | int(core.limited) << 3 | int(bad) << 4)
