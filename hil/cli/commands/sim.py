"""``fourwics sim``: one offline co-simulation run, metrics as JSON and a short summary.

The plant runs at 1 kHz and the chosen controller at 50 Hz in one process
(:func:`hil.sim.offline.run_offline`: the HIL's ECU applications, every frame through the
codec, no bus). ``--mcap FILE`` logs those frames like the HIL logger does (log time =
the simulated send time; metadata ``fourwics.run`` with an equivalent lockstep run
configuration, so ``fourwics replay`` and ``analyze`` read it). The JSON holds the
ride metrics (:func:`hil.sim.offline.result_metrics`), the run configuration, the
calibration version and the event counts (bump-stop and tire lift-off steps).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.harness.outputs import check_output
from hil.reports.sim import sim_report
from hil.sim.offline import CONTROLLERS, SimConfig, SimResult, run_offline
from plant_sim.params import load_params
from plant_sim.sensors import SENSOR_NOISE_CHOICES

SCENARIO_HELP = "bump, c-road, iso-A..iso-H or csv:PATH (a measured profile)"
PROGRESS_MIN_S = 10.0  # simulated seconds above which a run shows progress on stderr


def register(subparsers: Any) -> None:
    """Add the ``sim`` subcommand."""
    p = subparsers.add_parser(
        "sim",
        help="one offline run (plant + controller in one process), metrics as JSON",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_run_arguments(p)
    p.add_argument("--controller", default="4wics", metavar="NAME",
                   help=f"{', '.join(CONTROLLERS)} (default %(default)s)")
    p.add_argument("--calibration", type=Path, metavar="FILE",
                   help="calibration JSON (default: the shipped one for the controller)")
    p.add_argument("--apply-delay-ms", type=float, metavar="MS",
                   help="D_apply: a command of cycle k acts from t_k + MS (a whole number of "
                        "1 ms plant ticks, at most one period; default: the calibration's "
                        "apply_delay_s, as in the HIL)")
    p.add_argument("--payload-kg", type=float, default=0.0, metavar="KG",
                   help="mass added to the simulated body at the seat position; the "
                        "controllers keep the nominal calibration (default 0)")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the metrics here")
    p.add_argument("--mcap", type=Path, metavar="FILE",
                   help="log every frame of the run to this MCAP file (like the HIL's run.mcap)")
    p.set_defaults(func=run)


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``sim`` and ``compare``."""
    p.add_argument("--scenario", default="c-road", metavar="NAME",
                   help=f"{SCENARIO_HELP} (default %(default)s)")
    p.add_argument("--speed", type=float, metavar="KMH",
                   help="vehicle speed in km/h (default: 30 for bump, 60 for roads)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated time in s (default: 3 for bump, 60 for roads)")
    p.add_argument("--seed", type=int, default=0, help="road random seed (default 0)")
    p.add_argument("--params", metavar="FILE",
                   help="paper (Table 1, default), paper-loaded (Table 1 + four 75 kg "
                        "occupants) or a JSON file of overrides")
    keys = p.add_mutually_exclusive_group()
    keys.add_argument("--keys", type=Path, metavar="FILE",
                      help="SecOC key file the senders' MACs use (default: a fresh random "
                           "set in memory; with --mcap written beside the log, mode 0600, "
                           "for fourwics replay)")
    keys.add_argument("--development-keys", action="store_true",
                      help="the public development set (reproducible MAC bytes)")
    add_sensor_noise_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def add_sensor_noise_argument(p: argparse.ArgumentParser) -> None:
    """``--sensor-noise on|off`` (sim, compare, sweep, tradeoff, hil)."""
    p.add_argument("--sensor-noise", choices=SENSOR_NOISE_CHOICES, default="on",
                   help="the sensors' measurement noise (plant_sim.sensors, the noise the "
                        "designs assume; seeded by the run's seed); off: the paper's ideal "
                        "sensors (default %(default)s)")


def _finite_option(value: float | None, name: str, unit: str, allow_zero: bool = False
                   ) -> float | None:
    if value is None:
        return None
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise UserError(f"--{name} must be a finite number {bound} {unit}, got {value}")
    return value


def config_from_args(args: argparse.Namespace, controller: str,
                     calibration: Path | None = None, apply_delay_ms: float | None = None,
                     payload_kg: float = 0.0) -> SimConfig:
    """Validated :class:`SimConfig` from the command line (UserError on bad input)."""
    speed = _finite_option(args.speed, "speed", "km/h")
    duration = _finite_option(args.duration, "duration", "s")
    delay = _finite_option(apply_delay_ms, "apply-delay-ms", "ms", allow_zero=True)
    payload = _finite_option(payload_kg, "payload-kg", "kg", allow_zero=True)
    if calibration is not None and not calibration.is_file():
        raise UserError(f"calibration file not found: {calibration}")
    if calibration is not None and controller == "passive":
        raise UserError("the passive controller takes no --calibration")
    params = load_params(args.params)
    keys = getattr(args, "keys", None)
    if keys is not None:
        from firmware_py.comm.keys import load_keys

        load_keys(keys)  # KeyFileError (ValueError): one line, exit 2
    return SimConfig(scenario=args.scenario, controller=controller, speed_kmh=speed,
                     keys_path=keys,
                     development_keys=bool(getattr(args, "development_keys", False)),
                     duration_s=duration, seed=args.seed, params=params,
                     calibration_path=calibration,
                     apply_delay_s=None if delay is None else delay * 1e-3,
                     payload_kg=payload or 0.0,
                     sensor_noise=getattr(args, "sensor_noise", "on") == "on")


class Progress:
    """Simulated time on stderr (ten updates on a TTY, else four lines)."""

    def __init__(self, label: str, total_s: float) -> None:
        self.label = label
        self.total_s = total_s
        self.tty = sys.stderr.isatty()
        self.next_s = 0.0

    def _show(self, t_s: float, end: str) -> None:
        text = f"{self.label}: {t_s:6.1f} / {self.total_s:.1f} s simulated"
        print(("\r" + text) if self.tty else text, end=end if self.tty else "\n",
              file=sys.stderr, flush=True)

    def __call__(self, t_s: float) -> None:
        if t_s + 1e-9 >= self.next_s:
            self.next_s = t_s + self.total_s / (10.0 if self.tty else 4.0)
            self._show(t_s, "")

    def finish(self) -> None:
        self._show(self.total_s, "\n")


def progress_printer(label: str, total_s: float, quiet: bool) -> Progress | None:
    """A progress callback for runs of at least ``PROGRESS_MIN_S`` simulated seconds."""
    if quiet or total_s < PROGRESS_MIN_S:
        return None
    return Progress(label, total_s)


def simulate(cfg: SimConfig, quiet: bool = False, label: str | None = None,
             **kwargs: Any) -> tuple[SimResult, float]:
    """Run with progress on stderr; returns the result and the wall time (s)."""
    show = progress_printer(label or f"{cfg.scenario} {cfg.controller}",
                            cfg.resolved_duration_s, quiet)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = run_offline(cfg, progress=show, **kwargs)
    wall = time.perf_counter() - t0
    if show is not None:
        show.finish()
    return res, wall


def summary_lines(report: dict[str, Any]) -> list[str]:
    c, m, e = report["config"], report["metrics"], report["events"]
    rms = m["rms"]
    lines = [
        f"{c['scenario']} / {c['controller']} at {c['speed_kmh']:.1f} km/h, "
        f"{c['duration_s']:g} s simulated in {report['wall_time_s']:.2f} s "
        f"(calibration {report['calibration_version'] or '-'})",
        "RMS driver {:.4f} m/s^2 (Wk-weighted {:.4f}), heave {:.4f} m/s^2, pitch {:.4f} rad/s^2, "
        "roll {:.4f} rad/s^2".format(rms["driver"], m["weighted_rms_driver"], rms["heave"],
                                     rms["pitch"], rms["roll"]),
        f"max travel {m['max_travel_m']:.4f} m, max tire deflection "
        f"{m['max_tire_deflection_m']:.4f} m",
        f"1 ms steps with a lifted tire: {_per_wheel(e, 'lift_off_steps')}; at a bump "
        f"stop: {_per_wheel(e, 'bump_stop_steps')}",
        "(RMS values are over the 1 kHz plant signal; the HIL report's are over the 50 Hz "
        "samples sent on CAN, so they differ slightly for the same run)",
    ]
    if "recovery_rate" in m:
        rr = m["recovery_rate"]
        lines.append("recovery rate (settling / pulse) " + ", ".join(
            f"{k} {'not settled' if v is None else f'{v:.2f}'}" for k, v in rr.items()))
    return lines


def _per_wheel(events: dict[str, Any], key: str) -> str:
    """``FR 0, FL 0, RR 12, RL 3`` from the events' per-wheel counts."""
    return ", ".join(f"{w} {n}" for w, n in zip(events["wheels"], events[key], strict=True))


def write_json(path: Path, data: dict[str, Any]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from exc


def run(args: argparse.Namespace) -> int:
    """Run one simulation; exit code 0."""
    if args.controller not in CONTROLLERS:
        raise UserError(f"unknown controller {args.controller!r}; choose from "
                        f"{', '.join(CONTROLLERS)}")
    cfg = config_from_args(args, args.controller, args.calibration, args.apply_delay_ms,
                           args.payload_kg)
    if args.json:
        check_output(args.json, "--json")
    if args.mcap:
        from hil.sim.offline import open_frame_log

        check_output(args.mcap, "--mcap")
        if cfg.keys_path is None and not cfg.development_keys:
            # the log is replayable: its random keys go beside it (mode 0600)
            from dataclasses import replace

            from firmware_py.comm.keys import provision_keys

            cfg = replace(cfg, keys_path=provision_keys(
                args.mcap.with_name(args.mcap.stem + ".keys.json"), f"sim {args.mcap.name}"))
        try:
            log = open_frame_log(args.mcap, cfg, params_path=args.params)
        except OSError as exc:
            raise UserError(f"cannot write {args.mcap}: {exc.strerror or exc}") from exc
        with log:
            res, wall = simulate(cfg, args.quiet, on_frame=log.write)
    else:
        res, wall = simulate(cfg, args.quiet)
    report = sim_report(res, wall)
    if res.delay_warning:
        print(res.delay_warning, file=sys.stderr)
    if args.json:
        write_json(args.json, report)
    for line in summary_lines(report):
        print(line)
    if args.json:
        print(f"wrote {args.json}")
    if args.mcap:
        print(f"wrote {args.mcap}" + (f" (keys {cfg.keys_path})" if cfg.keys_path else ""))
    return 0
