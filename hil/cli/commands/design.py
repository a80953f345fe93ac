"""``fourwics design``: re-design the 4WICS and centralized (with and without preview)
calibrations for a vehicle.

Runs :func:`design.calibrate.write_calibrations` (local LQG / H-infinity, center
reference model, centralized LQG, centralized LQG with preview), every design for the
input delay D_apply it will run with, and prints each calibration's version, its delay,
the spectral radius of its coupled closed loop (with that delay; a design above the
limit is refused) and its worst Riccati residual. Without
``--out`` the shipped files in ``firmware_py/calibration/`` are rewritten, which is only
allowed for the paper's parameter set (another vehicle's calibrations would make every
default run refuse them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
import warnings
from pathlib import Path
from typing import Any

from firmware_py.calibration import DEFAULT_APPLY_DELAY_S
from hil.cli import UserError
from plant_sim.params import PAPER, fingerprint, load_params


def register(subparsers: Any) -> None:
    """Add the ``design`` subcommand."""
    p = subparsers.add_parser(
        "design",
        help="re-design the calibrations and print versions and closed-loop spectral radii",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--params", metavar="FILE",
                   help="paper (Table 1, default), paper-loaded (Table 1 + four 75 kg "
                        "occupants) or a JSON file of overrides")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output directory (default: the shipped firmware_py/calibration)")
    p.add_argument("--preview-lookahead", type=float, default=0.0, metavar="M",
                   help="range of the road-preview sensor ahead of the front axle in m "
                        "(default 0, the paper: the front road now); needs --out")
    p.add_argument("--apply-delay-ms", type=float, metavar="MS",
                   help="D_apply the calibrations run with and are designed for: a whole "
                        "number of 1 ms ticks within the period (default: the shipped "
                        f"{DEFAULT_APPLY_DELAY_S * 1e3:g} ms); another than the default "
                        "needs --out")
    p.set_defaults(func=run)


def summarize(path: Path) -> list[str]:
    """Version and closed-loop spectral radii of one written calibration file."""
    cal = json.loads(path.read_text())
    lines = [f"{path}: {cal['calibration_version']} (vehicle {cal['vehicle_name']}, "
             f"{cal['vehicle_fingerprint'][:12]})"]
    check = cal.get("design_check", {})
    if "coupled_closed_loop_spectral_radius" in check:
        lines.append(f"  designed for D_apply {cal['design_input_delay_s'] * 1e3:g} ms (runs "
                     f"at {cal['apply_delay_s'] * 1e3:g} ms): coupled closed loop "
                     f"({check['coupled_closed_loop']}) spectral radius "
                     f"{check['coupled_closed_loop_spectral_radius']:.6f} (limit "
                     f"{check['coupled_radius_limit']:g})")
    if cal["kind"] == "4wics":
        for wheel, loc in cal["local"].items():
            gamma = f", gamma {loc['gamma']:.4g}" if "gamma" in loc else ""
            lines.append(f"  local {wheel}: {loc['strategy']}, closed-loop spectral radius "
                         f"{loc['closed_loop_spectral_radius']:.6f}{gamma}")
        if "full_vehicle_closed_loop_spectral_radius" in cal:
            lines.append("  four locals on the full vehicle: closed-loop spectral radius "
                         f"{cal['full_vehicle_closed_loop_spectral_radius']:.6f}")
        center_check = cal.get("center", {}).get("design_check")
        if center_check:
            se = cal["center"]["step_e"]
            lines.append(f"  center step E (gain {se['gain']:g}, leak {se['leak']:g}) on the "
                         f"coupled car: spectral radius "
                         f"{center_check['step_e_closed_loop_spectral_radius']:.6f}")
            r = center_check["rms_ratio_with_step_e_vs_zero_targets"]
            lines.append("  center vs zero targets on the design road (RMS ratio): " + ", ".join(
                f"{k} {v:.3f}" for k, v in r.items()))
    elif cal["kind"] == "centralized-preview":
        cp = cal["centralized_preview"]
        lines.append(f"  centralized LQG with preview ({cp['n_front']} front, {cp['n_rear']} rear "
                     f"road samples): closed-loop spectral radius "
                     f"{cal['closed_loop_spectral_radius']:.6f}")
    else:
        lines.append(f"  centralized LQG: closed-loop spectral radius "
                     f"{cal['closed_loop_spectral_radius']:.6f}")
    if "riccati_worst_relative_residual" in check:
        lines.append(f"  Riccati equations: {len(check['riccati_relative_residuals'])}, worst "
                     f"relative residual {check['riccati_worst_relative_residual']:.1e} (limit "
                     f"{check['riccati_residual_limit']:g})")
    return lines


def run(args: argparse.Namespace) -> int:
    """Design and write both calibrations; exit code 0."""
    from design.calibrate import DesignSettings, write_calibrations
    from firmware_py.calibration import CALIBRATION_DIR

    params = load_params(args.params)
    out: Path = args.out if args.out is not None else CALIBRATION_DIR
    if args.out is None and fingerprint(params) != fingerprint(PAPER):
        raise UserError(f"vehicle {params.name!r} is not the paper's parameter set: pass --out "
                        "DIR instead of overwriting the shipped calibrations")
    la = args.preview_lookahead
    if not (la >= 0.0 and la <= 20.0):
        raise UserError(f"--preview-lookahead must be within 0..20 m, got {la}")
    if la > 0.0 and args.out is None:
        raise UserError("--preview-lookahead needs --out DIR (the shipped calibrations are "
                        "the paper's, without look-ahead)")
    delay_s = DEFAULT_APPLY_DELAY_S if args.apply_delay_ms is None else args.apply_delay_ms / 1e3
    settings = DesignSettings(preview_lookahead_m=la)
    if not (math.isfinite(delay_s) and 0.0 <= delay_s <= settings.control_period_s
            and abs(round(delay_s * 1e3) - delay_s * 1e3) < 1e-9):
        raise UserError(f"--apply-delay-ms must be a whole number of 1 ms ticks within the "
                        f"{settings.control_period_s * 1e3:g} ms period, got "
                        f"{args.apply_delay_ms}")
    if abs(delay_s - DEFAULT_APPLY_DELAY_S) > 1e-12 and args.out is None:
        raise UserError("--apply-delay-ms needs --out DIR (the shipped calibrations are "
                        f"designed for the default {DEFAULT_APPLY_DELAY_S * 1e3:g} ms)")
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paths = write_calibrations(params, out, dataclasses.replace(
                settings, apply_delay_s=delay_s))
    except RuntimeError as exc:  # the design module reports unstable or failed syntheses
        raise UserError(f"design failed for vehicle {params.name!r}: {exc}") from exc
    except OSError as exc:
        raise UserError(f"cannot write calibrations to {out}: {exc.strerror or exc}") from exc
    for path in paths:
        for line in summarize(path):
            print(line)
    print(f"designed in {time.perf_counter() - t0:.1f} s")
    return 0
