"""The transport floor: a ping-pong with an idle echo on python-can virtual and udp_multicast."""

from __future__ import annotations

import pytest

from hil.harness.orchestrator import pick_udp_port
from hil.harness.transport_floor import measure_transport_floor
from hil.reports.hil_run import floor_lines, floor_section


def test_floor_on_virtual_answers_every_ping() -> None:
    floor = measure_transport_floor("virtual:floor-test", pings=30, interval_s=0.001)
    assert floor["answered"] == 30 and floor["lost"] == 0
    hop, rtt = floor["one_hop_us"], floor["round_trip_us"]
    assert 0 < hop["p50"] <= hop["p99"] <= hop["max"]
    assert hop["p99"] == pytest.approx(rtt["p99"] / 2)
    assert "thread" in floor["method"]


def test_floor_on_udp_multicast_between_two_processes() -> None:
    spec = f"udp_multicast:239.74.163.2@{pick_udp_port()}"
    floor = measure_transport_floor(spec, pings=40)
    assert "process" in floor["method"]
    assert floor["answered"] >= 36  # a shared machine may lose a pong past 50 ms
    assert 0 < floor["one_hop_us"]["p50"] < 50_000  # very loose: not a speed target


def test_floor_with_a_bad_ping_count_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 1 ping"):
        measure_transport_floor("virtual:x", pings=0)


def test_chains_are_reported_against_the_floor_p99() -> None:
    floor = {"bus": "virtual:x", "pings": 10, "answered": 10, "priority": 0,
             "sched_fifo": False, "one_hop_us": {"p50": 100.0, "p99": 200.0, "max": 300.0}}
    chains = {"sensor_to_command": {"FR": {"p99_us": 600.0}, "FL": {"p99_us": 400.0}},
              "command_to_applied": {"FR": {"p99_us": None}}}
    sec = floor_section(floor, chains)
    r = sec["ratio_to_floor_p99"]
    assert r["sensor_to_command"]["by_wheel"] == {"FR": 3.0, "FL": 2.0}
    assert r["sensor_to_command"]["worst"] == 3.0
    assert r["command_to_applied"]["worst"] is None
    text = "\n".join(floor_lines(sec))
    assert "p99 200 us" in text and "| sensor_to_command | 3.0 |" in text
    assert floor_section(None, chains)["measured"] is False
