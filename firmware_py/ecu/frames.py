"""Frame-level ECU: raw CAN frames in, raw CAN frames out, around any ECU application.

:class:`FrameEcu` is what one ECU node does between its bus driver and its bus driver:
decode the frames it receives (E2E CRC, alive counters, the MACs addressed to it, with
its pair keys and one freshness manager shared by its decoder and encoder, as the HIL's
``FrameIO``), step the ECU application frame by frame, encode what it answers, and send
``Status_<NODE>`` every status period of ECU time. Time is the ``t_ns`` argument (ECU
time, ns); nothing here reads a clock or does I/O.

One step (:meth:`FrameEcu.step`) is what happens at one instant, the lockstep HIL's rule:
the node's own frames first (a wheel's sensor frame, :meth:`FrameEcu.transmit`), then
every frame in arrival order; then a frame still held for its partner is released
(``flush``, the lockstep runner's wall-time release) and the ECU ticks once without
frames (a wheel re-checks staleness); then the status frame when due. Frames of
messages the node does not receive are dropped by ID before decoding. A frame the ECU
wants to send but cannot encode (NaN) is not sent and is counted in
:attr:`FrameEcu.encode_errors`, as ``FrameIO`` does. ``Status_<NODE>.ComputeTimeUs`` and
``DeadlineMisses`` are 0: a frame-level ECU measures no time (the host does).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from firmware_py.calibration import Calibration, default_calibration_path, load_calibration
from firmware_py.comm.auth import sync_message, trip_sources
from firmware_py.comm.codec import CodecError, Decoder, Encoder, decode, get_database
from firmware_py.comm.secoc import Freshness, KeyRing
from firmware_py.ecu.base import Ecu, Tx
from firmware_py.ecu.table import NODES, build_ecu, calibration_kind
from firmware_py.ecu.table import node as table_node
from firmware_py.ecu.wheel import WheelEcu
from firmware_py.signals import WHEELS

Frame = tuple[int, bytes]  # (standard CAN id, data bytes)
STATUS_PERIOD_NS = get_database().spec("Status_CENTER").cycle_time_ns  # 500 ms (DBC)
SYNC_PERIOD_NS = get_database().spec("TripSync_BODY").cycle_time_ns  # 500 ms (DBC)
WHEEL_NODES = tuple(f"wheel_{w.lower()}" for w in WHEELS)


def frame_nodes() -> tuple[str, ...]:
    """Nodes a frame-level ECU can be built for: the controller nodes and the wheels."""
    return (*(n.name for n in NODES if n.ecu is not None), *WHEEL_NODES)


class FrameEcu:
    """ECU application ``ecu`` behind its codec, with the node's SecOC pair ``keys``
    (no default: a key set is always chosen by the caller) and its non-volatile SecOC
    ``state`` (:meth:`firmware_py.comm.secoc.Freshness.state`, None: a first start).

    A freshness source (a wheel: ``WHEEL_x``) starts a new trip at every power-on
    (:meth:`reset`) and sends its ``TripSync_<NODE>`` at its first instant, then every
    500 ms. A wheel's own sensor frame comes through :meth:`transmit` (its transmit
    path); the same ID from the bus is counted as an attack by the wheel ECU, never
    used. :attr:`persist_due` says when :meth:`state` must be written to non-volatile
    memory (the caller's I/O) before the next frame goes out.
    """

    def __init__(self, ecu: Ecu, keys: KeyRing, status_period_ns: int = STATUS_PERIOD_NS,
                 state: dict | None = None) -> None:
        if not isinstance(keys, KeyRing):
            raise TypeError("FrameEcu needs the node's KeyRing (there is no default key set)")
        self.ecu = ecu
        dbc_node = ecu.dbc_node
        self.freshness = Freshness()
        if state is not None:
            self.freshness.load(state)
        self.decoder = Decoder(keys=keys, nodes=(dbc_node,), freshness=self.freshness)
        self.encoder = Encoder(dbc_node, keys=keys, freshness=self.freshness)
        db = get_database()
        self.sources = tuple(s for s in trip_sources(db) if s == dbc_node)
        db.warm([*db.tx_allowlist(dbc_node), *ecu.rx_messages])
        self.rx_ids = frozenset(db.spec(n).frame_id for n in ecu.rx_messages)
        self.status_msg = f"Status_{dbc_node}"
        self.status_period_ns = status_period_ns
        self.reset()

    @property
    def persist_due(self) -> bool:
        return self.freshness.persist_due

    def state(self) -> dict:
        """The non-volatile SecOC state (trips, highest accepted freshness values)."""
        return self.freshness.state()

    def reset(self) -> None:
        """Power-on: the ECU, its counters and its volatile freshness (a run starts at
        cycle 0, as ``FrameIO``: a frame of cycle 0 is verified before the first sensor
        frame); a freshness source begins its next trip."""
        self.ecu.reset()
        self.decoder.reset()
        self.encoder.reset()
        self.freshness.observe(0)
        for source in self.sources:
            self.freshness.start_trip(source)
        self._next_status_ns: int | None = None
        self._next_sync_ns: int | None = None
        self.encode_errors = 0

    def _encode(self, tx: Iterable[Tx], out: list[Frame]) -> None:
        for name, signals in tx:
            try:
                out.append(self.encoder.encode(name, signals, strict=False))
            except CodecError:  # NaN, a missing signal, no freshness value: not sent
                self.encode_errors += 1

    def _sync(self, t_ns: int, out: list[Frame]) -> None:
        nxt = self._next_sync_ns
        if not self.sources or (nxt is not None and t_ns < nxt):
            return
        self._next_sync_ns = (t_ns if nxt is None else nxt) + SYNC_PERIOD_NS
        self._encode([(sync_message(s), {"TripCounter": self.freshness.trips[s]})
                      for s in self.sources], out)

    def transmit(self, message: str, signals: dict, t_ns: int, out: list[Frame]) -> None:
        """The node's own frame (a wheel: its ``WheelSensor_x``) goes out at ``t_ns``;
        the ECU application sees it as sent (its own transmit path)."""
        self._sync(t_ns, out)
        n = len(out)
        self._encode([(message, signals)], out)
        own = getattr(self.ecu, "own_sensor", None)
        if own is None or len(out) == n:
            return
        fid, data = out[-1]
        self._encode(own(decode(fid, data), t_ns), out)

    def receive(self, frame_id: int, data: bytes, t_ns: int, out: list[Frame]) -> None:
        """One received frame at ECU time ``t_ns``; what the ECU answers goes to ``out``."""
        if frame_id not in self.rx_ids:
            return
        self._encode(self.ecu.step([self.decoder.decode(frame_id, data)], t_ns), out)

    def end_step(self, t_ns: int, out: list[Frame]) -> None:
        """After the instant's frames: release a held frame, tick, status when due."""
        ecu = self.ecu
        self._sync(t_ns, out)
        if ecu.waiting:
            self._encode(ecu.flush(t_ns), out)
        self._encode(ecu.step([], t_ns), out)
        nxt = self._next_status_ns
        if nxt is None or t_ns >= nxt:
            self._next_status_ns = (t_ns if nxt is None else nxt) + self.status_period_ns
            st = ecu.status(t_ns)
            self._encode([(self.status_msg, {**st, "ComputeTimeUs": 0,
                                             "DeadlineMisses": 0})], out)

    def step(self, frames: Sequence[Frame], t_ns: int,
             transmit: Sequence[tuple[str, dict]] = ()) -> list[Frame]:
        """One instant: the node's own frames ``transmit`` (name, signals) sent first,
        then ``frames`` received (arrival order) at ECU time ``t_ns``; the frames to
        send, in order."""
        out: list[Frame] = []
        for message, signals in transmit:
            self.transmit(message, signals, t_ns, out)
        for frame_id, data in frames:
            self.receive(frame_id, data, t_ns, out)
        self.end_step(t_ns, out)
        return out


def node_calibration(name: str, controller: str | None = None) -> Calibration:
    """The shipped calibration node ``name`` runs with in ``controller`` (default: the
    node's first configuration; a wheel: 4wics)."""
    config = controller or node_controller(name)
    kind = calibration_kind(config)
    if kind is None:
        raise ValueError(f"node {name!r} runs no calibration in {config!r}")
    return load_calibration(default_calibration_path(kind), None, kind)


def node_controller(name: str) -> str:
    """The default configuration of node ``name`` (a wheel: 4wics)."""
    if name in WHEEL_NODES:
        return "4wics"
    return table_node(name).controllers[0]


def build_frame_ecu(name: str, keys: KeyRing, cal: Calibration | None = None,
                    controller: str | None = None, speed_m_s: float | None = None,
                    state: dict | None = None) -> FrameEcu:
    """The frame-level ECU of node ``name`` (a controller node or ``wheel_fr``..``wheel_rl``)
    with the lockstep semantics (a local waits for its cycle's target until the instant
    ends), its ``keys`` and non-volatile ``state``; ``speed_m_s``: the center's speed
    (default: the calibration's design speed)."""
    if name not in frame_nodes():
        raise ValueError(f"unknown node {name!r}; nodes: {', '.join(frame_nodes())}")
    config = controller or node_controller(name)
    cal = cal or node_calibration(name, config)
    ecu: Ecu
    if name in WHEEL_NODES:
        ecu = WheelEcu(name[-2:].upper(), config, cal.limits, cal.control_period_ns)
    else:
        speed = cal.design_speed_m_s if speed_m_s is None else speed_m_s
        ecu = build_ecu(table_node(name), cal, speed, controller=config)
    return FrameEcu(ecu, keys.for_nodes((ecu.dbc_node,)), state=state)
