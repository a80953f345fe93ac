"""What a bundle does before it runs its ECU: listen for a twin, set the receive filters.

A firmware bundle runs :class:`~hil.runtime.ecu_runner.EcuRunner` (the runner of the HIL
controller node) on a target with python-can, msgpack and cantools only. Before it
sends anything it listens (:func:`bus_owner_check`): a frame with one of its own IDs
means another node already sends them, and it refuses to start.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import can

from firmware_py.comm.codec import get_database
from hil.runtime.ecu_runner import POLL_S

LISTEN_CYCLES = 2  # startup listen: this many cycle times of the node's slowest TX message


class StartupRefusedError(Exception):
    """The runner must not start (the message is one line for the user)."""


def listen_time_s(dbc_node: str) -> float:
    """Startup listen window: ``LISTEN_CYCLES`` x the longest DBC cycle time of the node's
    TX messages (its status frame, 500 ms: 1 s), so a running twin is heard at least once."""
    db = get_database()
    return LISTEN_CYCLES * max(db.spec(n).cycle_time_ns for n in db.tx_allowlist(dbc_node)) / 1e9


def bus_owner_check(bus: can.BusABC, dbc_node: str, listen_s: float,
                    clock: Callable[[], float] = time.monotonic) -> None:
    """Listen ``listen_s`` s for frames with ``dbc_node``'s TX IDs; refuse if one is heard.

    The bus must pass those IDs (the runner opens it with its RX and TX filters).
    """
    db = get_database()
    own = {db.spec(n).frame_id: n for n in db.tx_allowlist(dbc_node)}
    end = clock() + listen_s
    while (left := end - clock()) > 0:
        msg = bus.recv(min(left, POLL_S))
        if msg is not None and not msg.is_extended_id and msg.arbitration_id in own:
            raise StartupRefusedError(
                f"another node already sends {own[msg.arbitration_id]} "
                f"(0x{msg.arbitration_id:03X}) on this bus; stop it before starting "
                f"{dbc_node}")


def receive_filters(dbc_node: str, rx: Iterable[str], with_own: bool) -> list[Any]:
    """Receive filters: the RX messages (``with_own``: and the node's TX IDs, to listen)."""
    db = get_database()
    names = set(rx) | (set(db.tx_allowlist(dbc_node)) if with_own else set())
    return db.filters_for(names)
