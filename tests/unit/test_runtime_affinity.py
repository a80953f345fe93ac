"""CPU affinity specs of the node processes and the report's real-time section."""

from __future__ import annotations

import pytest

from hil.reports.hil_run import realtime_section
from hil.runtime.affinity import parse_affinity
from hil.runtime.config import RunConfig


def test_auto_puts_the_hardware_apart_from_the_controllers() -> None:
    got = parse_affinity("auto", n_cpus=2)
    assert got["plant"] == got["logger"] == (0,)
    assert got["center"] == got["local_fr"] == (1,)
    assert parse_affinity("auto", n_cpus=1) == {}
    assert parse_affinity("") == {}


def test_named_nodes_prefixes_and_ranges() -> None:
    got = parse_affinity("plant=0;local_*=0-1", n_cpus=2)
    assert got == {"plant": (0,), **{f"local_{w}": (0, 1) for w in ("fr", "fl", "rr", "rl")}}


@pytest.mark.parametrize(("spec", "match"), [("plant", "NAME=CPUS"), ("plant=9", "CPUs 0-1"),
                                             ("wheel=0", "unknown node"),
                                             ("plant=1-0", "bad CPU range")])
def test_bad_specs_are_refused(spec: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_affinity(spec, n_cpus=2)


def test_run_config_checks_the_affinity() -> None:
    with pytest.raises(ValueError, match="unknown node"):
        RunConfig(cpu_affinity="gpu=0")


def _proc(prio: int, notes: list[str] | None = None) -> dict[str, object]:
    return {"node_stats": {"realtime": {"sched_fifo_priority": prio, "affinity": [],
                                        "notes": notes or []}}}


def test_realtime_section_says_when_fifo_was_not_permitted() -> None:
    cfg = RunConfig()
    fifo = realtime_section({"plant": _proc(52), "center": _proc(51)}, cfg)
    assert fifo["mode"] == "SCHED_FIFO" and fifo["nodes"]["plant"]["sched_fifo_priority"] == 52
    plain = realtime_section({"plant": _proc(0, ["SCHED_FIFO 52 not applied: EPERM"])}, cfg)
    assert plain["mode"].startswith("plain scheduling (SCHED_FIFO not permitted")
    part = realtime_section({"plant": _proc(52), "center": _proc(0)}, cfg)
    assert part["mode"] == "partly SCHED_FIFO (center plain)"
    off = realtime_section({"plant": _proc(0)}, RunConfig(realtime_priority=0))
    assert off["mode"].startswith("plain scheduling (not asked")
