"""The passive / centralized / 4WICS comparison of the paper's Sect. 4, from offline runs.

:func:`run_compare` drives the three controllers over one road (the same realisation
for all), :func:`compare_report` turns the runs into the ``compare.json`` document
(per-controller metrics, reductions against the passive car, the paper's Table 2 form
and the issue's targets with pass/fail), :func:`compare_markdown` into
``compare.md``, and :func:`write_figures` draws the paper's figures (bump: Figs. 5-8
time series; random road: Fig. 9 road and Figs. 10-13 acceleration PSDs).

Signs and definitions: ``reduction_vs_passive_percent = (passive - x) / passive * 100``
(positive is better); the Table 2 ``comparison_percent = (4WICS - Traditional) /
Traditional * 100`` with the centralized LQG as the paper's "traditional active
vibration control"; ``ratio_4wics_to_centralized_preview`` is 4WICS / the fair baseline
(the centralized LQG with the same preview) on every metric.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from design.full_vehicle import CentralWeights
from firmware_py.signals import WHEELS
from hil.analysis.ride import TABLE2_SIGNALS, psd, settling_time, table2_comparison
from hil.sim.offline import CONTROLLERS, SimConfig, SimResult, result_metrics, run_offline
from plant_sim.params import PAPER, VehicleParams
from plant_sim.roads import BumpRoad, Road, make_road

RMS_SIGNALS: tuple[str, ...] = ("driver", "heave", "pitch", "roll", "lateral", "yaw")
UNITS = {"driver": "m/s^2", "heave": "m/s^2", "pitch": "rad/s^2", "roll": "rad/s^2",
         "lateral": "m/s^2", "yaw": "rad/s^2"}
FIGURE_TITLES = {"driver": "Driver acceleration", "heave": "Bounce (heave) acceleration",
                 "pitch": "Pitch acceleration", "roll": "Roll acceleration"}
PAPER_FIGURES = {"bump": {"driver": 5, "heave": 6, "pitch": 7, "roll": 8},
                 "road": {"driver": 10, "heave": 11, "pitch": 12, "roll": 13}}
STYLE = {"4wics": ("tab:blue", "-", "4WICS"),
         "centralized": ("tab:red", ":", "centralized (traditional)"),
         "centralized-preview": ("tab:purple", (0, (5, 1, 1, 1)),
                                 "centralized with preview (fair baseline)"),
         "passive": ("0.5", "--", "passive"),
         "locals-only": ("tab:green", "-.", "locals only (center targets 0)")}
CONTRIBUTION_SIGNALS = ("driver", "heave", "pitch", "roll")

# Issue targets (random road, 4WICS against the passive car) and the paper's bump figures
TARGET_DRIVER_REDUCTION_PCT = 35.0
TARGET_BODY_REDUCTION_PCT = 10.0
PAPER_SETTLING_S = 0.5
PAPER_RECOVERY_RATE = 1.25
PSD_BAND_HZ = (0.5, 20.0)


@dataclass
class CompareRuns:
    """The three runs over one road, with their wall times (s)."""

    scenario: str
    road: Road
    params: VehicleParams
    results: dict[str, SimResult]
    wall_s: dict[str, float]


def run_compare(scenario: str, *, speed_kmh: float | None = None,
                duration_s: float | None = None, seed: int = 0,
                params: VehicleParams = PAPER,
                runner: Callable[..., tuple[SimResult, float]] | None = None,
                sensor_noise: bool = True) -> CompareRuns:
    """Run passive, centralized and 4WICS on the same road (``sensor_noise``: the
    sensors' noise, seeded by ``seed``, or the paper's ideal sensors).

    ``runner(cfg, road=...) -> (result, wall_s)`` runs one configuration (the CLI passes
    one with progress output); the default calls :func:`run_offline` and times it.
    """
    base = SimConfig(scenario=scenario, controller="passive", speed_kmh=speed_kmh,
                     duration_s=duration_s, seed=seed, params=params,
                     sensor_noise=sensor_noise)
    road = make_road(scenario, speed_kmh=speed_kmh, duration_s=base.resolved_duration_s,
                     seed=seed, params=params)
    results: dict[str, SimResult] = {}
    walls: dict[str, float] = {}
    for name in CONTROLLERS:
        cfg = dataclasses.replace(base, controller=name)
        if runner is None:
            import time

            t0 = time.perf_counter()
            results[name] = run_offline(cfg, road=road)
            walls[name] = time.perf_counter() - t0
        else:
            results[name], walls[name] = runner(cfg, road=road)
    return CompareRuns(scenario, road, params, results, walls)


def _reduction(passive: float | None, x: float | None) -> float | None:
    if passive is None or x is None or passive == 0.0:
        return None
    return (passive - x) / passive * 100.0


def _is_bump(runs: CompareRuns) -> bool:
    return isinstance(runs.road, BumpRoad)


def _settling_after_excitation(runs: CompareRuns) -> dict[str, dict[str, float | None]]:
    """Bump only: settling time (s) after the rear wheels leave the bump (5 % of peak)."""
    if not isinstance(runs.road, BumpRoad):
        return {}
    t_end = runs.road.rear_end_s()
    out: dict[str, dict[str, float | None]] = {}
    for name, res in runs.results.items():
        vals: dict[str, float | None] = {}
        for sig in TABLE2_SIGNALS:
            st = settling_time(res.series[sig], res.t_s, 0.05, t_end)
            vals[sig] = None if math.isinf(st) else st
        out[name] = vals
    return out


def _target(description: str, measured: Any, threshold: str, passed: bool | None,
            note: str = "", **extra: Any) -> dict[str, Any]:
    return {"description": description, "measured": measured, "threshold": threshold,
            "pass": passed, "note": note, **extra}


def evaluate_targets(runs: CompareRuns, controllers: Mapping[str, Mapping[str, Any]],
                     reductions: Mapping[str, Mapping[str, float | None]]) -> dict[str, Any]:
    """The issue's targets for this scenario, each with the measured value and pass/fail."""
    p = runs.params
    t: dict[str, Any] = {}
    ours = controllers["4wics"]
    if not _is_bump(runs):
        red = reductions["4wics"]
        rd = red["driver"]
        t["driver_rms_reduction"] = _target(
            "4WICS driver RMS acceleration reduction vs passive", rd,
            f">= {TARGET_DRIVER_REDUCTION_PCT:g} %",
            rd is not None and rd >= TARGET_DRIVER_REDUCTION_PCT, unit="%")
        for sig in ("heave", "pitch", "roll"):
            r = red[sig]
            t[f"{sig}_rms_reduction"] = _target(
                f"4WICS {sig} RMS acceleration reduction vs passive", r,
                f">= {TARGET_BODY_REDUCTION_PCT:g} %",
                r is not None and r >= TARGET_BODY_REDUCTION_PCT, unit="%")
    travel = {n: m["max_travel_m"] for n, m in controllers.items()}
    t["travel_within_limit"] = _target(
        "4WICS max abs suspension travel", travel["4wics"], f"<= {p.travel_limit_m:g} m",
        travel["4wics"] <= p.travel_limit_m, unit="m", all_controllers=travel)
    tire = {n: m["max_tire_deflection_m"] for n, m in controllers.items()}
    t["tire_deflection_within_limit"] = _target(
        "4WICS max abs tire deflection", tire["4wics"], f"<= {p.tire_deflection_limit_m:g} m",
        tire["4wics"] <= p.tire_deflection_limit_m, unit="m", all_controllers=tire)
    lift = {n: int(sum(m["lift_off_steps"])) for n, m in controllers.items()}
    lift_wheels = {n: list(m["lift_off_steps"]) for n, m in controllers.items()}
    dt_ms = 1e3 / float(ours["fs_hz"])
    note = (f"per wheel FR, FL, RR, RL: passive {lift_wheels['passive']}, centralized "
            f"{lift_wheels['centralized']}, 4WICS {lift_wheels['4wics']} steps of "
            f"{dt_ms:g} ms.")
    if lift["passive"] > 0:
        note += (" The paper's light rear corners (Table 1: m_c = 730 kg, rear quarter mass "
                 f"{p.decoupled_masses_kg[2]:.0f} kg) lift off even with the passive car "
                 f"({lift['passive']} steps)")
        if lift["4wics"] > 0:
            note += (", so on this vehicle and road 'no lift-off' is not met by the passive "
                     f"car either; 4WICS has {lift['4wics'] / lift['passive']:.2f}x and the "
                     f"centralized LQG {lift['centralized'] / lift['passive']:.2f}x the passive "
                     "car's lift-off steps.")
        else:
            note += "; 4WICS prevents it."
    t["no_lift_off"] = _target("4WICS tire lift-off steps (all wheels)", lift["4wics"], "== 0",
                               lift["4wics"] == 0, note=note, unit="steps",
                               all_controllers=lift)
    road = runs.road
    if isinstance(road, BumpRoad):
        rr = dict(ours.get("recovery_rate", {}))
        st = ours.get("settling_time_s", {})
        finite = [v for v in rr.values() if v is not None]
        worst = max(finite) if len(finite) == len(rr) and finite else None
        after = _settling_after_excitation(runs)
        cen = controllers["centralized"].get("settling_time_s", {})
        faster = [s for s in st if st[s] is not None and cen.get(s) is not None
                  and st[s] < cen[s]]
        note = ("settling = time from the bump start (front wheels) until |a| stays within "
                "5 % of its peak; recovery rate = settling / 0.4 s pulse. The rear wheels "
                f"leave the bump {road.rear_end_s() - road.config.start_s:.2f} s "
                "after the start, so a settling below that is impossible with this "
                "definition. 4WICS settles faster than centralized for: "
                f"{', '.join(faster) if faster else 'no signal'}.")
        t["bump_recovery_rate"] = _target(
            "4WICS bump recovery rate (slowest of driver, heave, pitch, roll)", worst,
            f"<= {PAPER_RECOVERY_RATE:g} (paper: settles in {PAPER_SETTLING_S:g} s)",
            worst is not None and worst <= PAPER_RECOVERY_RATE, note=note,
            per_signal=rr, settling_time_s=st,
            settling_after_rear_wheels_leave_s=after.get("4wics", {}),
            centralized_settling_time_s=cen)
    t.update(_issue9_targets(runs, controllers))
    t["all_pass"] = all(v["pass"] for v in t.values() if isinstance(v, dict))
    return t


TARGET_CENTER_MEAN_RATIO = 0.90
TARGET_SETTLE_AFTER_REAR_S = 0.5


def _issue9_targets(runs: CompareRuns, controllers: Mapping[str, Mapping[str, Any]]
                    ) -> dict[str, Any]:
    """The center layer's contribution, 4WICS vs centralized and road holding vs passive."""
    t: dict[str, Any] = {}
    if "locals-only" not in controllers:
        return t
    cc = center_contribution(controllers)
    ratios = cc["rms_ratio"]
    bump = _is_bump(runs)
    if not bump:
        t["center_mean_rms_ratio"] = _target(
            "4WICS / locals-only, mean of the driver, heave, pitch, roll RMS ratios",
            cc["mean_rms_ratio"], f"<= {TARGET_CENTER_MEAN_RATIO:g}",
            cc["mean_rms_ratio"] is not None
            and cc["mean_rms_ratio"] <= TARGET_CENTER_MEAN_RATIO, per_signal=ratios)
    t["center_no_ratio_above_1"] = _target(
        "4WICS / locals-only, largest single RMS ratio (driver, heave, pitch, roll)",
        cc["max_rms_ratio"], "<= 1.0",
        cc["max_rms_ratio"] is not None and cc["max_rms_ratio"] <= 1.0, per_signal=ratios)
    ours, cen, pas = controllers["4wics"], controllers["centralized"], controllers["passive"]
    if not bump:
        worse = [s for s in ("driver", "heave", "pitch") if ours["rms"][s] > cen["rms"][s]]
        t["no_worse_than_centralized"] = _target(
            "4WICS driver, heave and pitch RMS no worse than the centralized LQG",
            {s: ours["rms"][s] / cen["rms"][s] for s in ("driver", "heave", "pitch")},
            "each ratio <= 1.0", not worse,
            note=("worse on: " + ", ".join(worse)) if worse else "")
        dyn_o, dyn_p = ours["dynamic_tire_load_ratio"], pas["dynamic_tire_load_ratio"]
        bad = [w for w in dyn_o if dyn_o[w] > dyn_p[w]]
        t["tire_load_no_worse_than_passive"] = _target(
            "4WICS dynamic tire load RMS / static load no worse than passive at every corner",
            dyn_o, "each <= passive", not bad, passive=dyn_p,
            note=("worse at: " + ", ".join(bad)) if bad else "")
        lo, lp = int(sum(ours["lift_off_steps"])), int(sum(pas["lift_off_steps"]))
        t["lift_off_no_more_than_passive"] = _target(
            "4WICS tire lift-off steps no more than passive's", lo, f"<= {lp} (passive)",
            lo <= lp)
    else:
        after = _settling_after_excitation(runs).get("4wics", {})
        vals = [v for v in after.values()]
        worst = None if any(v is None for v in vals) or not vals else max(
            v for v in vals if v is not None)
        t["bump_settled_after_rear_wheels_leave"] = _target(
            "4WICS settling after the rear wheels leave the bump (slowest of driver, heave, "
            "pitch, roll; 5 % of peak)", worst, f"<= {TARGET_SETTLE_AFTER_REAR_S:g} s",
            worst is not None and worst <= TARGET_SETTLE_AFTER_REAR_S, per_signal=after)
    return t


def compare_report(runs: CompareRuns) -> dict[str, Any]:
    """The ``compare.json`` document (see the module docstring for the definitions)."""
    controllers = {n: result_metrics(r) for n, r in runs.results.items()}
    for n, r in runs.results.items():
        controllers[n]["reference_cost"] = reference_cost(r)
    reductions: dict[str, dict[str, float | None]] = {}
    pm = controllers["passive"]
    for name in [n for n in controllers if n != "passive"]:
        m = controllers[name]
        red = {s: _reduction(pm["rms"].get(s), m["rms"].get(s)) for s in RMS_SIGNALS}
        red["weighted_rms_driver"] = _reduction(pm["weighted_rms_driver"],
                                                m["weighted_rms_driver"])
        reductions[name] = red
    any_res = runs.results["4wics"]
    report: dict[str, Any] = {
        "format": "fourwics-compare",
        "scenario": runs.scenario,
        "road": runs.road.name,
        "speed_kmh": runs.road.speed_m_s * 3.6,
        "duration_s": any_res.config.resolved_duration_s,
        "seed": any_res.config.seed,
        "vehicle": runs.params.name,
        "calibration_versions": {n: r.calibration_version for n, r in runs.results.items()},
        "sensor_noise": any_res.config.sensor_noise,
        # D_apply as run and the input delay each calibration was designed for (ms)
        "apply_delay_ms": {n: r.apply_delay_s * 1e3 for n, r in runs.results.items()},
        "design_input_delay_ms": {n: None if r.design_input_delay_s is None
                                  else r.design_input_delay_s * 1e3
                                  for n, r in runs.results.items()},
        "wall_time_s": dict(runs.wall_s),
        "controllers": controllers,
        "reduction_vs_passive_percent": reductions,
        "table2": table2_comparison(controllers["4wics"], controllers["centralized"],
                                    name_a="4wics", name_b="traditional"),
        "table2_vs_passive": table2_comparison(controllers["4wics"], controllers["passive"],
                                               name_a="4wics", name_b="passive"),
    }
    if _is_bump(runs):
        report["settling_after_rear_wheels_leave_s"] = _settling_after_excitation(runs)
    if "locals-only" in controllers:
        report["center_contribution"] = center_contribution(controllers)
    if FAIR_BASELINE in controllers:
        report["ratio_4wics_to_centralized_preview"] = metric_ratios(
            controllers["4wics"], controllers[FAIR_BASELINE])
    report["targets"] = evaluate_targets(runs, controllers, reductions)
    report["summary"] = centralized_vs_4wics_sentence(report)
    return report


FAIR_BASELINE = "centralized-preview"  # the same road information as 4WICS, one LQ cost
NOT_RATIOS = frozenset({"fs_hz", "center_clipped_fraction"})  # settings, not performance


def reference_cost(res: SimResult, w: CentralWeights | None = None) -> dict[str, float]:
    """The one cost of a run (per second, the plant's 1 kHz signals): the integrand every
    centralized design minimises, ``q_driver z_p''^2 + q_heave z_c''^2 + q_pitch theta''^2 +
    q_roll phi''^2 + q_travel sum travel^2 + q_tire sum tire deflection^2 + r_force sum
    F^2`` (:class:`design.full_vehicle.CentralWeights`), its time mean; per term too."""
    w = w or CentralWeights()
    s = res.plant.series
    terms = {
        "driver": w.q_driver * float(np.mean(s["driver"] ** 2)),
        "heave": w.q_heave * float(np.mean(s["heave"] ** 2)),
        "pitch": w.q_pitch * float(np.mean(s["pitch"] ** 2)),
        "roll": w.q_roll * float(np.mean(s["roll"] ** 2)),
        "travel": w.q_travel * float(np.mean(np.sum(s["travel_m"] ** 2, axis=1))),
        "tire": w.q_tire * float(np.mean(np.sum(s["tire_deflection_m"] ** 2, axis=1))),
        "force": w.r_force * float(np.mean(np.sum(s["force_N"] ** 2, axis=1))),
    }
    return {"total": sum(terms.values()), **terms}


def metric_ratios(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """``a / b`` for every numeric metric both runs have, the tree's shape kept (per-wheel
    lists element by element); None where ``b`` is zero (e.g. no lift-off at all)."""

    def ratio(x: Any, y: Any) -> Any:
        if isinstance(x, Mapping) and isinstance(y, Mapping):
            return {k: ratio(x[k], y[k]) for k in x if k in y and k not in NOT_RATIOS}
        if isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
            return [ratio(u, v) for u, v in zip(x, y, strict=True)]
        if isinstance(x, int | float) and isinstance(y, int | float) and not isinstance(
                x, bool) and not isinstance(y, bool):
            return float(x) / float(y) if y else None
        return None

    out = ratio(a, b)
    assert isinstance(out, dict)
    return {k: v for k, v in out.items() if v is not None}


def _fair_rows(r: Mapping[str, Any]) -> list[list[Any]]:
    """The headline rows of :func:`metric_ratios`' result for ``compare.md``."""
    rows: list[list[Any]] = [[f"RMS {s}", r.get("rms", {}).get(s)] for s in RMS_SIGNALS]
    for key, label in (("weighted_rms_driver", "Wk-weighted driver RMS"),
                       ("max_travel_m", "max travel"),
                       ("max_tire_deflection_m", "max tire deflection"),
                       ("force_rms_N", "force RMS")):
        rows.append([label, r.get(key)])
    for w, v in r.get("dynamic_tire_load_ratio", {}).items():
        rows.append([f"dyn. tire load {w}", v])
    for w, v in zip(WHEELS, r.get("lift_off_steps", []), strict=False):
        rows.append([f"lift-off steps {w}", v])
    for s, v in r.get("settling_time_s", {}).items():
        rows.append([f"settling {s}", v])
    rows.append(["the one cost (reference_cost.total)", r.get("reference_cost", {}).get("total")])
    return rows


def center_contribution(controllers: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """What the center layer's targets add: RMS ratios 4WICS / locals-only (< 1 is a gain)."""
    a, b = controllers["4wics"], controllers["locals-only"]
    ratios = {s: (a["rms"][s] / b["rms"][s] if b["rms"][s] else None)
              for s in CONTRIBUTION_SIGNALS}
    finite = [r for r in ratios.values() if r is not None]
    mean = sum(finite) / len(finite) if finite else None
    dyn_a, dyn_b = a["dynamic_tire_load_ratio"], b["dynamic_tire_load_ratio"]
    dyn = {w: (dyn_a[w] / dyn_b[w] if dyn_b[w] else None) for w in dyn_a}
    if mean is None:
        sentence = "center contribution undefined (zero RMS)"
    else:
        verdict = ("improves" if mean < 1.0 and max(finite) <= 1.0 else
                   "worsens" if min(finite) >= 1.0 else "mixes")
        sentence = (f"The center layer {verdict} ride over the locals alone: 4WICS / "
                    "locals-only RMS " + ", ".join(
                        f"{s} {r:.3f}" for s, r in ratios.items() if r is not None)
                    + f" (mean {mean:.3f}).")
    return {"rms_ratio": ratios, "mean_rms_ratio": mean,
            "max_rms_ratio": max(finite) if finite else None,
            "dynamic_tire_load_ratio_ratio": dyn, "sentence": sentence,
            "definition": "RMS(4wics) / RMS(locals-only) per signal; locals-only is 4WICS "
                          "with the center's targets at zero and the locals unchanged"}


def centralized_vs_4wics_sentence(report: Mapping[str, Any]) -> str:
    """One honest sentence on how 4WICS compares with the centralized LQG, from the numbers."""
    c = report["controllers"]
    parts = []
    for sig in ("driver", "heave", "pitch", "roll"):
        a, b = c["4wics"]["rms"][sig], c["centralized"]["rms"][sig]
        if b:
            parts.append(f"{sig} {(a - b) / b * 100.0:+.1f} %")
    wa, wb = c["4wics"]["weighted_rms_driver"], c["centralized"]["weighted_rms_driver"]
    wpct = (wa - wb) / wb * 100.0 if wb else float("nan")
    diffs = [float(p.split()[1]) for p in parts]
    better = sum(1 for d in diffs if d < 0.0)
    if diffs and max(abs(d) for d in diffs) < 5.0:
        verdict = (f"4WICS and the centralized LQG perform about the same (within 5 %; 4WICS "
                   f"lower on {better} of {len(diffs)} body RMS signals)")
    elif better == len(diffs):
        verdict = f"4WICS is better than the centralized LQG on all {len(diffs)} body RMS signals"
    elif better == 0:
        verdict = "4WICS is worse than the centralized LQG on every body RMS signal"
    else:
        verdict = (f"4WICS is mixed against the centralized LQG (lower on {better} of "
                   f"{len(diffs)} body RMS signals)")
    return (f"{report['scenario']}: {verdict}: 4WICS vs centralized {', '.join(parts)}, "
            f"Wk-weighted driver {wpct:+.1f} %. Both active controllers are far below the "
            "passive car; the paper's claim that 4WICS is clearly better than traditional "
            "control is reproduced only where the numbers above say so.")


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------

def _f(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return str(x)
        return f"{x:.{digits}f}"
    if isinstance(x, list):
        return "[" + ", ".join(_f(v, digits) for v in x) + "]"
    if isinstance(x, dict):
        return ", ".join(f"{k} {_f(v, digits)}" for k, v in x.items())
    return str(x)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(_f(v) if not isinstance(v, str) else v for v in r) + " |"
            for r in rows]
    return out + [""]


def compare_markdown(report: Mapping[str, Any], figures: Sequence[Path] = ()) -> str:
    """``compare.md``: RMS per controller, reductions, Table 2, targets with PASS/FAIL."""
    c = report["controllers"]
    names = [n for n in CONTROLLERS if n in c]
    lines = [f"# Offline comparison: {report['scenario']}", "",
             f"Road {report['road']} at {report['speed_kmh']:.1f} km/h, "
             f"{report['duration_s']:g} s, seed {report['seed']}, vehicle "
             f"{report['vehicle']}; calibrations "
             + ", ".join(f"{n} {v}" for n, v in report["calibration_versions"].items() if v)
             + ".", "", "## RMS per controller", ""]
    rows: list[list[Any]] = [[f"{s} ({UNITS[s]})", *(c[n]["rms"][s] for n in names)]
                             for s in RMS_SIGNALS]
    rows.append(["Wk-weighted driver (m/s^2)", *(c[n]["weighted_rms_driver"] for n in names)])
    rows.append(["max travel (m)", *(c[n]["max_travel_m"] for n in names)])
    rows.append(["max tire deflection (m)", *(c[n]["max_tire_deflection_m"] for n in names)])
    rows.append(["force RMS (N)", *(c[n].get("force_rms_N") for n in names)])
    rows.append(["lift-off steps", *(int(sum(c[n]["lift_off_steps"])) for n in names)])
    rows.append(["dyn. tire load / static, worst corner",
                 *(max(c[n]["dynamic_tire_load_ratio"].values()) for n in names)])
    rows.append(["the one cost (per s, see README)",
                 *(c[n].get("reference_cost", {}).get("total") for n in names)])
    if report["scenario"] == "bump" or "settling_time_s" in c["4wics"]:
        for s in TABLE2_SIGNALS:
            rows.append([f"settling {s} (s)", *(c[n].get("settling_time_s", {}).get(s)
                                                  for n in names)])
    lines += _table(["signal", *names], rows)
    lines += ["## Reduction vs passive (%, positive is better)", ""]
    red = report["reduction_vs_passive_percent"]
    keys = [*RMS_SIGNALS, "weighted_rms_driver"]
    lines += _table(["controller", *keys],
                    [[n, *(red[n].get(k) for k in keys)] for n in names if n in red])
    if "center_contribution" in report:
        cc = report["center_contribution"]
        lines += ["## Center layer contribution (4WICS / locals-only, < 1 is a gain)", ""]
        lines += _table(["signal", "ratio"], [[s, r] for s, r in cc["rms_ratio"].items()]
                        + [["mean", cc["mean_rms_ratio"]],
                           ["dyn. tire load " + "/".join(cc["dynamic_tire_load_ratio_ratio"]),
                            list(cc["dynamic_tire_load_ratio_ratio"].values())]])
        lines += [cc["sentence"], ""]
        clip = c["4wics"].get("center_clipped_fraction")
        if clip:
            lines += ["3-sigma bounds (running estimate): fraction of rounds clipped per "
                      "pre-estimate: " + ", ".join(f"{k} {v * 100:.2f} %"
                                                  for k, v in clip.items()) + ".", ""]
    if "ratio_4wics_to_centralized_preview" in report:
        lines += ["## 4WICS / centralized-preview (the fair baseline, < 1: 4WICS lower)", "",
                  "centralized-preview is the centralized LQG (same cost, measurements and "
                  "noise) with the road 4WICS's center gets: the preview of the front road "
                  "and, wheelbase / speed later, the rear. Every metric's ratio is in "
                  "`compare.json` (`ratio_4wics_to_centralized_preview`); - where the "
                  "baseline's value is 0.", ""]
        lines += _table(["metric", "4WICS / centralized-preview"],
                        _fair_rows(report["ratio_4wics_to_centralized_preview"]))
    lines += ["## Table 2 form: band RMS at 1..10 Hz (4WICS vs traditional = centralized)", "",
              "Comparison % = (4WICS - Traditional) / Traditional; negative is better.", ""]
    t2 = report["table2"]["band_rms"]
    rows = []
    for hz in [str(k) for k in range(1, 11)]:
        for label, key in (("4WICS", "4wics"), ("Traditional", "traditional"),
                           ("Comparison %", "comparison_percent")):
            rows.append([f"{hz} Hz" if label == "4WICS" else "", label,
                         *(t2.get(s, {}).get(hz, {}).get(key) for s in TABLE2_SIGNALS)])
    lines += _table(["band", "", "driver", "vertical (heave)", "pitch", "roll"], rows)
    lines += ["## Targets", ""]
    rows = []
    for key, tg in report["targets"].items():
        if not isinstance(tg, dict):
            continue
        rows.append([key, tg["description"], tg["measured"], tg["threshold"],
                     "PASS" if tg["pass"] else "FAIL"])
    lines += _table(["target", "what", "measured", "threshold", "result"], rows)
    for key, tg in report["targets"].items():
        if isinstance(tg, dict) and tg.get("note"):
            lines.append(f"- {key}: {tg['note']}")
    lines += ["", "## Centralized vs 4WICS", "", report["summary"], ""]
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures] + [""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

def write_figures(runs: CompareRuns, out_dir: Path) -> list[Path]:
    """PNG figures like the paper's; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    bump = _is_bump(runs)
    order = [n for n in ("passive", "centralized", "centralized-preview", "locals-only", "4wics")
             if n in runs.results]
    for sig in TABLE2_SIGNALS:
        fig, ax = plt.subplots(figsize=(7.0, 3.6))
        for name in order:
            res = runs.results[name]
            color, ls, label = STYLE[name]
            if bump:
                ax.plot(res.t_s, res.series[sig], color=color, ls=ls, lw=1.2, label=label)
            else:
                f, p = psd(res.series[sig], res.fs_hz)
                keep = (f >= PSD_BAND_HZ[0]) & (f <= PSD_BAND_HZ[1])
                ax.loglog(f[keep], p[keep], color=color, ls=ls, lw=1.2, label=label)
        n = PAPER_FIGURES["bump" if bump else "road"][sig]
        if bump:
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"{sig} acceleration ({UNITS[sig]})")
            name_png = f"bump_{sig}.png"
        else:
            ax.set_xlim(*PSD_BAND_HZ)
            ax.set_xlabel("frequency (Hz)")
            ax.set_ylabel(f"PSD (({UNITS[sig]})^2/Hz)")
            name_png = f"psd_{sig}.png"
        ax.set_title(f"{FIGURE_TITLES[sig]} ({runs.road.name}; cf. paper Fig. {n})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / name_png
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    res = runs.results["4wics"]
    fig, axes = plt.subplots(4, 1, figsize=(7.0, 6.0), sharex=True)
    for i, (ax, wheel) in enumerate(zip(axes, ("FR", "FL", "RR", "RL"), strict=True)):
        ax.plot(res.t_s, res.road_z_m[:, i] * 1e3, lw=0.7)
        ax.set_ylabel(f"{wheel} (mm)")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"Road height under each wheel ({runs.road.name} at "
                      f"{runs.road.speed_m_s * 3.6:.0f} km/h; cf. paper Fig. 9)")
    fig.tight_layout()
    path = out_dir / ("bump_road.png" if bump else "road_profile.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths
