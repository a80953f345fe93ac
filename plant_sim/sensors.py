"""The car's sensors as a simulation sees them: their white measurement noise, seeded per run.

Every measurement a sensor ECU sends at a control instant is the plant's value plus a
zero-mean Gaussian error of the standard deviation below (one independent draw per
signal and sample). The values are those the controllers' Kalman filters and the
H-infinity design assume (:class:`design.quarter_car.LocalWeights` and
:class:`design.full_vehicle.CentralWeights` take their defaults from
:data:`SENSOR_NOISE`; a test checks that the shipped calibrations were designed for it):
a MEMS accelerometer on the body corner and in the body IMU, a wider-range one on the
wheel carrier, a ride-height sensor for the suspension deflection. The road preview is
not perturbed here (its sensor model is a preview sensor's, not a chassis sensor's).

The draws of a run are one table made from the run's seed (:class:`SensorNoiseSource`):
the offline runner, the lockstep plant and the real-time plant read the same row at the
same control cycle, so they send the same bytes. Imports nothing of the ECUs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
# per wheel (sprung, unsprung, deflection, deflection rate, lateral) x 4, then the body
# IMU (heave, lateral, driver seat, pitch, roll, yaw)
N_WHEEL_CHANNELS = 5
N_BODY_CHANNELS = 6
N_CHANNELS = 4 * N_WHEEL_CHANNELS + N_BODY_CHANNELS
# a stream of its own beside the road's (SeedSequence(seed).spawn): the same seed gives
# the same road with or without sensor noise
NOISE_STREAM = 0x5E5


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviation of each sensor's white measurement noise, per sample (SI)."""

    sprung_acc_m_s2: float = 0.05  # body-corner vertical accelerometer
    unsprung_acc_m_s2: float = 0.2  # wheel-carrier accelerometer (4x the body's range)
    susp_defl_m: float = 5e-4  # ride-height sensor, 0.5 mm
    susp_defl_rate_m_s: float = 0.01  # its differentiated rate
    lateral_acc_m_s2: float = 0.05  # body-corner lateral accelerometer
    body_acc_m_s2: float = 0.05  # IMU heave, lateral and seat accelerations
    body_rot_acc_rad_s2: float = 0.05  # IMU pitch, roll and yaw accelerations

    def __post_init__(self) -> None:
        for name, v in self.__dict__.items():
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"sensor noise {name} must be >= 0, got {v}")

    def sigmas(self) -> FloatArray:
        """The standard deviation of every channel, in :data:`N_CHANNELS` order."""
        wheel = [self.sprung_acc_m_s2, self.unsprung_acc_m_s2, self.susp_defl_m,
                 self.susp_defl_rate_m_s, self.lateral_acc_m_s2]
        body = [self.body_acc_m_s2, self.body_acc_m_s2, self.body_acc_m_s2,
                self.body_rot_acc_rad_s2, self.body_rot_acc_rad_s2, self.body_rot_acc_rad_s2]
        return np.array(wheel * 4 + body, dtype=np.float64)


SENSOR_NOISE = SensorNoise()  # the car's sensors (the designs' noise model)
SENSOR_NOISE_CHOICES = ("on", "off")  # the command line's --sensor-noise


class SensorNoiseSource:
    """The noise of one run: ``n_cycles`` rows of :data:`N_CHANNELS` draws from ``seed``
    (``noise`` None: ideal sensors, every row zero)."""

    def __init__(self, noise: SensorNoise | None, seed: int, n_cycles: int) -> None:
        self.noise = noise
        if noise is None:
            self.table = np.zeros((n_cycles, N_CHANNELS))
        else:
            ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, NOISE_STREAM])
            draws = np.random.default_rng(ss).standard_normal((n_cycles, N_CHANNELS))
            self.table = draws * noise.sigmas()[None, :]

    @property
    def enabled(self) -> bool:
        return self.noise is not None

    def row(self, k: int) -> tuple[float, ...] | None:
        """Cycle ``k``'s errors as Python floats in :data:`N_CHANNELS` order (None: ideal
        sensors, or a cycle beyond the table)."""
        if self.noise is None or not 0 <= k < len(self.table):
            return None
        return tuple(float(v) for v in self.table[k])


def noise_for(setting: str | bool | None) -> SensorNoise | None:
    """The sensor noise of a run setting: ``on``/True (default) the car's, ``off``/False
    ideal sensors (the paper's); ValueError for anything else."""
    if setting is None or setting is True or setting == "on":
        return SENSOR_NOISE
    if setting is False or setting == "off":
        return None
    raise ValueError(f"sensor noise must be on or off, got {setting!r}")
