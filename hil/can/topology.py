"""Bus topology of a run: one bus (``single``) or the car's buses (``split``).

``split`` is how a car wires it: a chassis bus (body ECU, center, the locals' chassis
side, logger) and one bus per corner (its local, its wheel ECU, logger). The DBC assigns
every message to its bus (the ``Bus`` enum attribute; its choices are the buses, in
order); a process is on the buses its DBC nodes send or receive on, the logger on all.
A frame then wakes only the processes on its bus.

Each bus is its own python-can bus, derived from the run's one ``--bus`` spec by the bus
index ``i`` (chassis 0, corner_FR 1, ... in the DBC's order):
``udp_multicast:GROUP@PORT`` -> port ``PORT + i``; ``socketcan:vcanN`` -> ``vcan(N+i)``
(``can0`` -> ``can0..can4``); ``virtual:NAME`` -> ``virtual:NAME.BUS``.

A process on several buses gets one :class:`MultiBus` (a :class:`can.BusABC`): it
receives from all (``select`` on the sockets; ``Message.channel`` set to the bus name,
so the logger writes it on each frame) and sends each frame on its message's bus.
"""

from __future__ import annotations

import select
import time
from typing import Any

import can

from firmware_py.comm import codec
from firmware_py.comm.codec import CanDatabase
from firmware_py.ecu.table import NODE_BY_NAME
from hil.can.bus import netdev_up, open_bus, resolve_bus_spec, udp_spec

TOPOLOGIES = ("auto", "single", "split")
DEFAULT_UDP_PORT = 43113  # python-can udp_multicast's default port
BUS_ATTRIBUTE = "Bus"


def bus_names(db: CanDatabase | None = None) -> tuple[str, ...]:
    """The buses of the split topology, in the DBC's order (chassis first)."""
    database = db or codec.get_database()
    assert database.db.dbc is not None
    return tuple(database.db.dbc.attribute_definitions[BUS_ATTRIBUTE].choices)


def message_buses(db: CanDatabase | None = None) -> dict[str, str]:
    """Every message's bus (the DBC's ``Bus`` attribute, its default where unset)."""
    database = db or codec.get_database()
    names = bus_names(database)
    assert database.db.dbc is not None
    default = database.db.dbc.attribute_definitions[BUS_ATTRIBUTE].default_value
    out: dict[str, str] = {}
    for spec in database.messages:
        attrs = spec.message.dbc.attributes if spec.message.dbc is not None else {}
        a = attrs.get(BUS_ATTRIBUTE)
        value = default if a is None else a.value
        out[spec.name] = names[value] if isinstance(value, int) else str(value)
    return out


def process_buses(process: str, db: CanDatabase | None = None) -> tuple[str, ...]:
    """The buses process ``process`` (a node-table name) is on, in bus order; the logger
    is on every bus."""
    database = db or codec.get_database()
    names = bus_names(database)
    if process == "logger":
        return names
    nodes = set(NODE_BY_NAME[process].dbc_nodes)
    where = message_buses(database)
    used = {where[s.name] for s in database.messages
            if nodes & set(s.senders) or nodes & set(s.receivers)}
    return tuple(b for b in names if b in used)


def bus_spec(base: str, index: int, name: str) -> str:
    """The spec of bus ``index`` (named ``name``) derived from the run's ``base`` spec."""
    r = resolve_bus_spec(base)
    if r.interface == "udp_multicast":
        port = int(r.kwargs.get("port", DEFAULT_UDP_PORT))
        return udp_spec(port + index, r.channel or "")
    if r.interface == "socketcan":
        ch = r.channel or "vcan0"
        stem = ch.rstrip("0123456789")
        num = int(ch[len(stem):] or 0)
        return f"socketcan:{stem}{num + index}"
    if r.interface == "virtual":
        return f"virtual:{r.channel or 'fourwics'}.{name}"
    raise ValueError(f"split topology needs udp_multicast, socketcan or virtual, not "
                     f"{r.interface}; use --topology single")


def resolve_topology(topology: str, base: str) -> str:
    """``single`` or ``split`` for ``topology`` on bus ``base``. ``auto`` (the default):
    split where the bus has its five buses (udp_multicast, virtual; socketcan when the
    four interfaces after the named one exist), else single."""
    if topology not in TOPOLOGIES:
        raise ValueError(f"unknown topology {topology!r}; choose from {', '.join(TOPOLOGIES)}")
    if topology != "auto":
        return topology
    r = resolve_bus_spec(base)
    if r.interface in ("udp_multicast", "virtual"):
        return "split"
    if r.interface == "socketcan":
        devs = [bus_spec(base, i, n).split(":", 1)[1] for i, n in enumerate(bus_names())]
        return "split" if all(netdev_up(d) for d in devs) else "single"
    return "single"


def topology_specs(base: str, db: CanDatabase | None = None) -> dict[str, str]:
    """``{bus name: spec}`` of the split topology on ``base``."""
    return {name: bus_spec(base, i, name) for i, name in enumerate(bus_names(db))}


class MultiBus(can.BusABC):
    """Several python-can buses as one: receive from all, in receive-time order, and
    send on the message's bus.

    ``buses``: ``{bus name: bus}``; ``route``: frame id -> bus name (ids not in it go on
    the first bus). A received frame's ``channel`` is its bus name.
    """

    def __init__(self, buses: dict[str, can.BusABC], route: dict[int, str],
                 **kwargs: Any) -> None:
        if not buses:
            raise ValueError("MultiBus needs at least one bus")
        self.buses = buses
        self._first = next(iter(buses))
        self._route = route
        self._names = {id(b): n for n, b in buses.items()}
        # one frame read ahead per bus: frames leave in receive-time order across the
        # buses (a backlog read bus by bus in turns would reorder cycles)
        self._heads: dict[str, Any] = {}
        self._fds: dict[int, str] | None = {}
        for n, b in buses.items():
            try:
                fd = b.fileno()
            except (NotImplementedError, AttributeError):
                fd = -1
            if fd is None or fd < 0:
                self._fds = None  # e.g. python-can virtual: poll instead
                break
            self._fds[fd] = n
        self.channel_info = "multi: " + ", ".join(buses)
        super().__init__(channel=",".join(buses), **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.buses[self._route.get(msg.arbitration_id, self._first)].send(msg, timeout)

    def _fill(self, timeout: float | None, stamped: bool) -> None:
        """Take the head frame of every bus that has one queued and no head yet (waiting
        up to ``timeout`` s when no bus has a head)."""
        wait = 0.0 if self._heads else timeout
        if self._fds is None:  # polling buses
            ready = [n for n in self.buses if n not in self._heads]
        else:
            fds = [fd for fd, n in self._fds.items() if n not in self._heads]
            if not fds:
                return
            r, _, _ = select.select(fds, [], [], wait)
            ready = [self._fds[fd] for fd in r]
        for name in ready:
            bus = self.buses[name]
            got = bus.recv_stamped(0.0) if stamped else bus.recv(0.0)  # type: ignore[attr-defined]
            if got is not None:
                self._heads[name] = got
        if not self._heads and self._fds is None and wait:  # wait a little, once
            time.sleep(min(wait, 0.001))

    def _pop(self, stamped: bool) -> Any:
        """The head with the earliest receive time (None: no head)."""
        if not self._heads:
            return None
        heads = self._heads
        name = min(heads, key=lambda n: heads[n][1] if stamped else heads[n].timestamp)
        got = heads.pop(name)
        (got[0] if stamped else got).channel = name
        return got

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._fill(timeout, stamped=False)
        return self._pop(stamped=False), True  # each child filtered already

    @property
    def stamped(self) -> bool:
        """Every bus keeps the sender's time (:meth:`recv_stamped` available)."""
        return all(hasattr(b, "recv_stamped") for b in self.buses.values())

    @property
    def kernel_stamps(self) -> bool:
        """Every bus stamps frames in the kernel (socketcan)."""
        return all(type(b).__name__ == "SocketcanBus" for b in self.buses.values())

    def recv_stamped(self, timeout: float | None
                     ) -> tuple[can.Message, float, float | None] | None:
        """Like :meth:`hil.can.udp_stamped.UdpStampedBus.recv_stamped`, from any bus."""
        self._fill(timeout, stamped=True)
        got: tuple[can.Message, float, float | None] | None = self._pop(stamped=True)
        return got

    def fileno(self) -> int:
        raise NotImplementedError("a MultiBus has several sockets")

    def shutdown(self) -> None:
        super().shutdown()
        for b in self.buses.values():
            b.shutdown()


def open_process_bus(base: str, process: str, topology: str,
                     can_filters: list[dict[str, Any]] | None = None,
                     opener: Any = None) -> can.BusABC:
    """The bus of ``process``: ``open_bus(base)`` in the single topology, a MultiBus of
    its buses in the split one (``can_filters`` on each; ``opener(spec)`` opens a bus,
    default :func:`hil.can.bus.open_bus`)."""
    topology = resolve_topology(topology, base)
    if opener is None:
        def opener(spec: str) -> can.BusABC:
            return open_bus(spec, can_filters=can_filters)
    if topology == "single":
        return opener(base)
    specs = topology_specs(base)
    opened: dict[str, can.BusABC] = {}
    try:
        for name in process_buses(process):
            opened[name] = opener(specs[name])
    except Exception:
        for b in opened.values():
            b.shutdown()
        raise
    db = codec.get_database()
    where = message_buses(db)
    route = {db.spec(m).frame_id: b for m, b in where.items()}
    return MultiBus(opened, route)
