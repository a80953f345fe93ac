"""The one calibration loader: a calibration checked against the vehicle it runs on.

Every runner loads its calibration here (the offline runner, the HIL nodes, the
command line for firmware bundles): the file (given, or the shipped one of its kind),
validated and frozen by :func:`firmware_py.calibration.load_calibration`, refused unless
it was designed for this vehicle (the parameter set's fingerprint) and is of the kind
the controller needs. The loop settings a calibration implies (control period, preview
look-ahead) are read here too.
"""

from __future__ import annotations

from pathlib import Path

from firmware_py.calibration import Calibration, default_calibration_path, load_calibration
from firmware_py.comm.codec import get_database
from firmware_py.ecu.table import calibration_kind
from plant_sim.params import VehicleParams, fingerprint, load_params


def calibration_for(kind: str, params: VehicleParams, path: str | Path | None = None
                    ) -> Calibration:
    """The calibration of ``kind`` (``4wics``, ``centralized``) at ``path`` (default: the
    shipped file), checked against vehicle ``params`` and the kind; ValueError (one line)."""
    return load_calibration(path or default_calibration_path(kind), fingerprint(params), kind)


def vehicle_of(params_path: str | None) -> tuple[str, str]:
    """``(fingerprint, name)`` of the vehicle parameter file ``params_path`` (None: the
    paper set): what a firmware bundle's calibration is checked against."""
    params = load_params(params_path)
    return fingerprint(params), params.name


def controller_calibration(controller: str, params: VehicleParams,
                           path: str | Path | None = None) -> Calibration | None:
    """The calibration controller configuration ``controller`` needs (None: passive)."""
    kind = calibration_kind(controller)
    return None if kind is None else calibration_for(kind, params, path)


def control_period_ns(cal: Calibration | None) -> int:
    """The control period: the calibration's; without one (passive) the sensor frames'
    DBC cycle time."""
    if cal is not None:
        return cal.control_period_ns
    return get_database().spec("WheelSensor_FR").cycle_time_ns


def preview_lookahead_m(cal: Calibration | None) -> float:
    """How far ahead of the front axle the preview sensor looks (m): a calibration designed
    for a look-ahead sensor gets one in the simulation too (0: the paper's sensor)."""
    if cal is not None and cal.centralized_preview is not None:
        return cal.centralized_preview.lookahead_m
    return cal.center.preview.lookahead_m if cal is not None and cal.center else 0.0


def delay_warning(version: str | None, apply_delay_s: float,
                  design_input_delay_s: float | None) -> str | None:
    """One warning line when a run applies its commands at another D_apply than the input
    delay its calibration ``version`` was designed for (None: they agree, or passive)."""
    if design_input_delay_s is None or abs(apply_delay_s - design_input_delay_s) <= 1e-9:
        return None
    return (f"warning: D_apply {apply_delay_s * 1e3:g} ms, but calibration {version} was "
            f"designed for an input delay of {design_input_delay_s * 1e3:g} ms: its loop is "
            "not the one it was designed for")
