"""The one plant cycle: sensors, frames, wheel ECU step, forces at t_k + D_apply, advance;
and the ECU runner core's frame rules (CAN FD by length, Status clamping)."""

from __future__ import annotations

import numpy as np
import pytest

from hil.runtime.ecu_runner import can_message, status_signals
from plant_sim.cycle import Forces, PlantCycle
from plant_sim.loop import PlantLoop, Sample
from plant_sim.params import PAPER
from plant_sim.roads import make_road

SPC = 20  # plant steps per control cycle (1 ms steps, 20 ms cycles)


class _Ecus:
    """An ECU side that records the order of the steps and answers cycle k with k * 100 N."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.calls: list[tuple[str, int]] = []
        self.samples: list[Sample] = []
        self.stop_at = stop_at

    def send_sensors(self, k: int, sample: Sample) -> None:
        self.calls.append(("sensors", k))
        self.samples.append(sample)

    def actuate(self, k: int) -> Forces | None:
        self.calls.append(("actuate", k))
        if k == self.stop_at:
            return None
        f = 100.0 * k
        return (f, f, f, f)


def _loop(n_cycles: int = 4) -> PlantLoop:
    road = make_road("c-road", duration_s=n_cycles * 0.02, seed=1, params=PAPER)
    return PlantLoop(PAPER, road, n_cycles, SPC)


@pytest.mark.parametrize("delay", [0, 5, SPC])
def test_forces_act_from_the_instant_plus_the_apply_delay(delay: int) -> None:
    ecus = _Ecus()
    res = PlantCycle(_loop(), ecus, apply_delay_ticks=delay).run()
    assert ecus.calls == [(step, k) for k in range(4) for step in ("sensors", "actuate")]
    force = res.series["force_N"][:, 0]
    assert force.size == 4 * SPC
    for k in range(4):
        period = force[k * SPC:(k + 1) * SPC]
        before = 100.0 * (k - 1) if k else 0.0  # the previous cycle's force, until t_k + D
        assert np.all(period[:delay] == before) and np.all(period[delay:] == 100.0 * k)


def test_a_stopped_ecu_side_ends_the_run_and_the_sensors_see_the_state() -> None:
    ecus = _Ecus(stop_at=2)
    res = PlantCycle(_loop(), ecus).run()
    assert res.t_s.size == 2 * SPC  # cycles 0 and 1 integrated, cycle 2 stopped
    assert ecus.samples[0].travel_m == (0.0, 0.0, 0.0, 0.0)  # at rest before the road
    assert ecus.samples[1].travel_m != (0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="within the control period"):
        PlantCycle(_loop(), ecus, apply_delay_ticks=SPC + 1)


def test_frames_longer_than_8_bytes_are_can_fd_and_status_is_clamped() -> None:
    assert not can_message(0x100, bytes(8)).is_fd
    fd = can_message(0x100, bytes(12))
    assert fd.is_fd and fd.bitrate_switch and fd.timestamp > 0
    assert can_message(0x100, bytes(8), timestamp=0.0).timestamp == 0.0
    assert status_signals(2, 70_000_000_000, 70_000, 0x1FF) == {
        "State": 2, "ComputeTimeUs": 65535, "DeadlineMisses": 65535, "Faults": 0xFF}
    assert status_signals(1, -5, -1, 3) == {"State": 1, "ComputeTimeUs": 0,
                                            "DeadlineMisses": 0, "Faults": 3}
