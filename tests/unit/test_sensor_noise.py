"""The simulated sensor ECUs' noise: the designs' values, seeded per run, the same bytes in
every runner, off for the paper's ideal sensors."""

from __future__ import annotations

import numpy as np
import pytest

from hil.rig.sensors import measurements
from hil.sim.offline import SimConfig, run_offline
from plant_sim.sensors import (
    N_CHANNELS,
    SENSOR_NOISE,
    SensorNoise,
    SensorNoiseSource,
    noise_for,
)


def test_the_table_is_a_function_of_the_seed() -> None:
    a, b = SensorNoiseSource(SENSOR_NOISE, 7, 3000), SensorNoiseSource(SENSOR_NOISE, 7, 3000)
    assert np.array_equal(a.table, b.table)
    assert not np.array_equal(a.table, SensorNoiseSource(SENSOR_NOISE, 8, 3000).table)
    # a longer run draws the same first rows (the real-time plant and offline agree)
    assert np.array_equal(SensorNoiseSource(SENSOR_NOISE, 7, 10).table, a.table[:10])
    assert a.table.shape == (3000, N_CHANNELS)
    std = a.table.std(axis=0) / SENSOR_NOISE.sigmas()
    assert np.all(np.abs(std - 1.0) < 0.1)  # each channel at its stated standard deviation
    assert SensorNoiseSource(None, 7, 5).row(3) is None and a.row(3000) is None


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="on or off"):
        noise_for("maybe")
    with pytest.raises(ValueError, match=">= 0"):
        SensorNoise(susp_defl_m=-1.0)
    assert noise_for("off") is None and noise_for(True) is SENSOR_NOISE


def test_measurements_add_each_channel_to_its_signal() -> None:
    seen = []
    run_offline(SimConfig(scenario="bump", controller="passive", duration_s=0.1,
                          sensor_noise=False), on_cycle=lambda k, m, f: seen.append(m))
    row = tuple(float(i) for i in range(N_CHANNELS))
    from plant_sim.loop import Sample

    s = Sample((0.0,) * 4, (0.0,) * 4, (0.0,) * 4, (0.0,) * 4, (0.0,) * 4, 0.0, 0.0, 0.0, 0.0,
               0.0, 0.0, (0.0,) * 4, (False,) * 4, (False,) * 4)
    m = measurements(s, row)
    assert m.wheels[1].as_vector() == (5.0, 6.0, 7.0, 8.0) and m.wheels[3].sprung_acc_y_m_s2 == 19
    assert (m.body.acc_z_m_s2, m.body.yaw_acc_rad_s2) == (20.0, 25.0)
    assert m.preview.z_fr_m == 0.0  # the preview sensor is not a chassis sensor
    assert len(seen) == 5


def test_offline_runs_are_seeded_and_noise_off_is_ideal() -> None:
    def sensor_bytes(noise: bool, seed: int = 0) -> list[bytes]:
        out: list[bytes] = []
        # the public development keys: the frames' MACs the same in every run
        run_offline(SimConfig(scenario="c-road", controller="4wics", duration_s=0.4, seed=seed,
                              sensor_noise=noise, development_keys=True),
                    on_frame=lambda t, s, fid, data: out.append(data) if fid == 0x090 else None)
        return out

    on, again, off = sensor_bytes(True), sensor_bytes(True), sensor_bytes(False)
    assert on == again and len(on) == 20  # WheelSensor_FR, one per cycle
    assert sum(a != b for a, b in zip(on, off, strict=True)) >= 18
