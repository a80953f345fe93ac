"""Status Faults bits: decoded by name, timed, split into road window and start/stop;
the node side: no faults while READY, status frames a full period apart from the start."""

from __future__ import annotations

import time

import numpy as np

from firmware_py.comm.codec import NodeState
from hil.analysis.faults import decode_faults, fault_summary, fault_text
from hil.runtime.config import RunConfig
from hil.runtime.ecu_runner import STATUS_PERIOD_NS
from hil.runtime.node import NodeBase


def test_bits_are_named_per_node_kind() -> None:
    assert decode_faults("CENTER", 15) == [f"LocalReport_{w} missing"
                                          for w in ("FR", "FL", "RR", "RL")]
    assert decode_faults("LOCAL_FR", 0b1001) == ["target stale", "force limited"]
    assert decode_faults("WHEEL_RL", 0x21) == ["command timeout", "wheel lift off"]
    assert decode_faults("BODY", 0x80) == ["bit 7"]


def test_faults_outside_the_road_window_are_kept_apart() -> None:
    t0 = 1_000_000_000
    times = t0 + np.array([0, 500, 1000, 1500, 2000]) * 1_000_000  # ns
    faults = np.array([15, 0, 2, 0, 15])
    states = np.array([1, 2, 2, 2, 2])
    s = fault_summary("CENTER", faults, times, t0, (times[1], times[3]), states,
                      {1: "READY", 2: "RUNNING"})
    assert [e["name"] for e in s["during_road"]] == ["LocalReport_FL missing"]
    assert s["during_road"][0]["first_s"] == 1.0 and s["during_road"][0]["frames"] == 1
    outside = {e["name"]: e for e in s["outside_road"]}
    assert outside["LocalReport_FR missing"]["frames"] == 2
    assert outside["LocalReport_FR missing"]["states"] == ["READY", "RUNNING"]
    text = fault_text(s)
    assert text.startswith("faults: LocalReport_FL missing (1 frame, 1.00-1.00 s)")
    assert "outside it" in text
    assert fault_text({"during_road": [], "outside_road": []}) == "no faults during the road"


class _Recorder:
    def __init__(self) -> None:
        self.sent: list[tuple[str, int, int]] = []

    def send_status(self, node: str, state: NodeState, compute_ns: int, misses: int,
                    faults: int, extra: object = None) -> None:
        self.sent.append((node, int(state), faults))


class _Node(NodeBase):
    name = "center"

    def status_faults(self, dbc_node: str) -> int:
        return 15  # every report missing


def test_ready_node_reports_no_faults_running_node_does() -> None:
    node = _Node(RunConfig())
    node.io = _Recorder()  # type: ignore[assignment]
    node.state = NodeState.READY
    node.send_status()
    node.state = NodeState.RUNNING
    node.send_status()
    assert node.io.sent == [("CENTER", int(NodeState.READY), 0),  # type: ignore[attr-defined]
                            ("CENTER", int(NodeState.RUNNING), 15)]


def test_first_status_period_is_a_full_period() -> None:
    node = _Node(RunConfig())
    t = time.monotonic_ns()
    assert node.status_wall_due()
    assert not node.status_wall_due()
    gap = node.status_schedule.next_ns - t
    assert 0.9 * STATUS_PERIOD_NS < gap < 1.1 * STATUS_PERIOD_NS  # was half a period
