"""The ``fourwics sim`` JSON document of one offline run (shared by ``sim`` and ``sweep``).

:func:`sim_report` is the one place that turns a :class:`hil.sim.offline.SimResult` into
the report: the run configuration (resolved defaults, nominal vehicle fingerprint,
payload), the calibration version, the ride metrics (:func:`hil.sim.offline.result_metrics`)
and the event counts. ``fourwics sweep`` stores exactly this document per case.
"""

from __future__ import annotations

from typing import Any

from hil.sim.offline import SimConfig, SimResult, keys_label, result_metrics
from plant_sim.params import fingerprint
from plant_sim.roads import BUMP_SPEED_KMH, C_ROAD_SPEED_KMH


def config_dict(cfg: SimConfig) -> dict[str, Any]:
    """The run configuration as JSON data (resolved defaults, vehicle fingerprint)."""
    return {
        "scenario": cfg.scenario,
        "controller": cfg.controller,
        "speed_kmh": speed_kmh(cfg),
        "duration_s": cfg.resolved_duration_s,
        "seed": cfg.seed,
        "plant_dt_s": cfg.plant_dt_s,
        "vehicle_name": cfg.params.name,
        "vehicle_fingerprint": fingerprint(cfg.params),
        "payload_kg": cfg.payload_kg,
        "calibration_path": None if cfg.calibration_path is None else str(cfg.calibration_path),
        "sensor_noise": cfg.sensor_noise,
    }


def events_dict(res: SimResult) -> dict[str, Any]:
    """Bump-stop and lift-off step counts per wheel (plant steps of ``plant_dt_s``)."""
    dt = res.config.plant_dt_s
    return {
        "wheels": ["FR", "FL", "RR", "RL"],
        "bump_stop_steps": list(res.bump_stop_steps),
        "lift_off_steps": list(res.lift_off_steps),
        "bump_stop_s": [n * dt for n in res.bump_stop_steps],
        "lift_off_s": [n * dt for n in res.lift_off_steps],
        "bump_stop_total_steps": int(sum(res.bump_stop_steps)),
        "lift_off_total_steps": int(sum(res.lift_off_steps)),
        "min_tire_load_N": float(res.series["tire_load_N"].min()),
    }


def sim_report(res: SimResult, wall_s: float) -> dict[str, Any]:
    """The ``fourwics sim`` JSON document."""
    cfg = config_dict(res.config)
    cfg["apply_delay_s"] = res.apply_delay_s  # D_apply as run (given, or the calibration's)
    cfg["design_input_delay_s"] = res.design_input_delay_s  # what the gains were designed for
    cfg["delay_warning"] = res.delay_warning
    return {
        "format": "fourwics-sim",
        "config": cfg,
        "calibration_version": res.calibration_version,
        "keys": keys_label(res.config),
        "metrics": result_metrics(res),
        "events": events_dict(res),
        "wall_time_s": wall_s,
    }


def speed_kmh(cfg: SimConfig) -> float:
    """The speed a run uses (the scenario default when ``--speed`` was not given)."""
    if cfg.speed_kmh is not None:
        return float(cfg.speed_kmh)
    return BUMP_SPEED_KMH if cfg.scenario == "bump" else C_ROAD_SPEED_KMH
