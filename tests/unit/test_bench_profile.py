"""The profile of an offline run: every second of own time lands in one area."""

from __future__ import annotations

import cProfile
import pstats

import pytest

from hil.bench import profile


def test_profile_runner_splits_the_run_into_the_project_areas() -> None:
    r = profile.profile_runner(duration_s=1.0)
    areas = {a["area"]: a for a in r["areas"]}
    assert sum(a["s"] for a in r["areas"]) == pytest.approx(r["profiled_s"])
    assert sum(a["share"] for a in r["areas"]) == pytest.approx(1.0)
    for name in ("MAC (HMAC-SHA256, freshness)", "codec (pack, unpack, E2E, checks)",
                 "plant: lateral tire loop", "plant: vertical (lifted blocks, numpy)",
                 "ECU applications (firmware_py/ecu, controllers, gates)"):
        assert areas[name]["s"] > 0.0, name
    shares = [a["share"] for a in r["areas"]]
    assert shares == sorted(shares, reverse=True)
    assert 0.0 < r["profiled_s"] <= r["profiled_wall_s"] * 1.05


def test_time_outside_the_project_goes_to_its_callers() -> None:
    from firmware_py.comm.secoc import MacKey

    key = MacKey(bytes(16))
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(2000):
        key.mac(b"x" * 30, 4)  # hashlib's time belongs to the MAC
    prof.disable()
    areas = profile.attribute(pstats.Stats(prof))
    mac = areas.pop("MAC (HMAC-SHA256, freshness)")
    assert mac > 0.0
    assert sum(areas.values()) < 0.2 * mac  # the rest: this test's own loop
