"""``fourwics hil --out DIR``: one HIL run as separate OS processes on a python-can bus.

Checks everything first (options, vehicle parameters, road, calibration, bus, the
output folder): bad input exits 2 with one line, before any process starts or any file
is written. Then starts the logger, the controller nodes (except those named by
``--external``: run them yourself on the same bus, on this host or another one) and the
plant; shows the simulated time while it runs; stops everything when the plant is done
(or on Ctrl-C); writes the report. The run folder:

  DIR/run.mcap  DIR/report.json  DIR/report.md  DIR/plots/*.png
  DIR/nodes/    node internals (run_config.json, processes.json, NAME.log, *.stats.json)

report.json ``run.status`` is completed, crashed or interrupted; only a completed run
can pass its targets. A run into a folder holding an earlier run removes that run's
files first (only those, by name); a non-empty folder without a run is refused.
Exit code 0 when the run completed (targets are reported, not enforced), 1 when a node
crashed, 130 when interrupted, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from firmware_py.ecu.table import calibration_kind, transmitting_dbc_nodes
from hil.cli import UserError
from hil.cli.commands.sim import SCENARIO_HELP, add_sensor_noise_argument
from hil.cli.progress import progress_bar
from hil.harness.orchestrator import (
    OrchestratorError,
    OrchestratorOptions,
    prepare_run,
    run_hil,
)
from hil.harness.run_folder import MCAP_NAME, PROCESSES_NAME
from hil.runtime.config import CLOCKS, CONTROLLERS, DEVELOPMENT_WARNING, NODE_NAMES, RunConfig
from plant_sim.loop import default_duration_s


def register(subparsers: Any) -> None:
    """Add the ``hil`` subcommand."""
    p = subparsers.add_parser(
        "hil",
        help="run plant, controllers and logger as separate processes on a CAN bus",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory (run.mcap, report.json, report.md, plots/)")
    p.add_argument("--scenario", default="c-road", metavar="NAME",
                   help=f"{SCENARIO_HELP} (default %(default)s)")
    p.add_argument("--controller", default="4wics", metavar="NAME",
                   help=f"{', '.join(CONTROLLERS)} (default %(default)s)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated seconds (default: 3 for bump, 60 for c-road)")
    p.add_argument("--speed", type=float, metavar="KMH", help="vehicle speed (scenario default)")
    p.add_argument("--bus", default="auto", metavar="SPEC",
                   help="auto (vcan0 if up, else udp_multicast on a run-unique port) or "
                        "INTERFACE:CHANNEL, e.g. udp_multicast:239.0.0.1@45000, socketcan:vcan0")
    p.add_argument("--clock", default="realtime", metavar="CLOCK",
                   help=f"{' or '.join(CLOCKS)} (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="road random seed (default 0)")
    p.add_argument("--external", action="append", default=[], metavar="NAME",
                   help="a controller node run outside this command (repeatable)")
    p.add_argument("--params", metavar="FILE", help="vehicle parameter overrides (JSON)")
    p.add_argument("--calibration", metavar="FILE", help="controller calibration JSON")
    keys = p.add_mutually_exclusive_group()
    keys.add_argument("--keys", metavar="FILE",
                      help="SecOC key file of every node (the ECUs' freshness state is kept "
                           "beside it, FILE.state/); default: a fresh random key set for "
                           "this run, DIR/secoc/keys.json (mode 0600)")
    keys.add_argument("--development-keys", action="store_true",
                      help="the public development key set (anyone can forge frames; every "
                           "status line and the report say so)")
    p.add_argument("--startup-timeout", type=float, default=RunConfig.startup_timeout_s,
                   metavar="S", help="seconds the plant waits for every controller's (and "
                   "--external node's) first status frame (default %(default)g)")
    p.add_argument("--logger-timeout", type=float,
                   default=OrchestratorOptions.logger_ready_timeout_s, metavar="S",
                   help="seconds to wait for the logger to open the bus and its log before "
                        "anything else starts (default %(default)g; a slow board needs more)")
    p.add_argument("--lockstep-timeout-ms", type=float, default=200.0, metavar="MS",
                   help="lockstep: wall time the plant waits for a cycle's commands")
    p.add_argument("--rt-priority", type=int, default=RunConfig.realtime_priority, metavar="N",
                   help="realtime: SCHED_FIFO priority of the nodes where permitted, else "
                        f"normal scheduling (default {RunConfig.realtime_priority}; 0: off)")
    p.add_argument("--schedule", default=RunConfig.schedule, metavar="NAME",
                   help="realtime: time-triggered (the plant sends each frame at its DBC "
                        "release: body 0 ms, wheel sensors +1 ms) or burst (all at the "
                        "control instant); default %(default)s. Either way every command "
                        "acts at t_k + D_apply (the calibration's apply_delay_s)")
    p.add_argument("--topology", default="auto", metavar="NAME",
                   help="single (one bus), split (chassis bus + one bus per corner, each "
                        "message on its DBC bus; udp_multicast PORT..PORT+4, vcan0..vcan4) or "
                        "auto (split where the bus has them, measured faster; single with "
                        "--external nodes, which start on one bus by default); default auto")
    p.add_argument("--cpu-affinity", default="", metavar="SPEC",
                   help="realtime: pin nodes to CPUs: auto (plant and logger on the first "
                        "CPU, controllers on the last) or NAME=CPUS;... (e.g. "
                        "'plant=0;local_*=1'); default: no pinning")
    add_sensor_noise_argument(p)
    p.add_argument("--no-offline", action="store_true",
                   help="skip the offline reference run in the report")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--report-only", action="store_true",
                   help="do not run: rebuild the report of an earlier run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="inject a fault (repeatable): KIND[:key=value,...], e.g. "
                        "drop:ids=LocalCmd_FR,pct=50,start=5,dur=2; kinds: drop, delay, "
                        "duplicate, reorder, bitflip, replay, unknown, dlc, kill, spoof, "
                        "babble, cpuhog (keys: README 'Fault injection', hil/faults/spec.py)")
    p.add_argument("--fault-file", action="append", default=[], metavar="FILE",
                   help="fault scenario: one SPEC a line, or JSON {\"faults\": [SPEC, ...]}")
    p.set_defaults(func=run)


def build_config(args: argparse.Namespace) -> RunConfig:
    """The RunConfig of the arguments; ValueError (exit 2) for bad input."""
    for name in args.external:
        if name not in NODE_NAMES:
            raise UserError(f"unknown node {name!r} for --external; nodes: "
                            f"{', '.join(NODE_NAMES)}")
    for opt, value in (("--startup-timeout", args.startup_timeout),
                       ("--logger-timeout", args.logger_timeout)):
        if not value > 0:
            raise UserError(f"{opt} must be > 0 s, got {value:g}")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 s, got {args.duration:g}")
    duration = args.duration or default_duration_s(args.scenario)
    cal = args.calibration
    if cal is not None and not Path(cal).is_file():
        raise UserError(f"no such calibration file: {cal}")
    if args.keys is not None:
        from firmware_py.comm.keys import load_keys

        load_keys(args.keys, transmitting_dbc_nodes(args.controller))  # one line, exit 2
    return RunConfig(
        scenario=args.scenario, controller=args.controller, speed_kmh=args.speed,
        duration_s=duration, seed=args.seed, clock=args.clock, bus=args.bus,
        out_dir=str(args.out), params_path=args.params,
        calibration_4wics=cal if calibration_kind(args.controller) == "4wics" else None,
        calibration_centralized=cal if calibration_kind(args.controller) in (
            "centralized", "centralized-preview")
        else None,
        external=tuple(dict.fromkeys(args.external)),
        lockstep_timeout_ms=args.lockstep_timeout_ms,
        startup_timeout_s=args.startup_timeout,
        realtime_priority=args.rt_priority,
        schedule=args.schedule,
        cpu_affinity=args.cpu_affinity,
        topology=args.topology,
        keys_path=None if args.keys is None else str(Path(args.keys).resolve()),
        sensor_noise=args.sensor_noise == "on",
        development_keys=bool(getattr(args, "development_keys", False)),
    )


class _Progress:
    """Simulated seconds as a tqdm bar on a TTY (updated every 0.5 s); events as lines.

    Off a TTY (a log file, CI) there is no bar: only the few event lines.
    """

    def __init__(self, quiet: bool, duration_s: float, tag: str = "") -> None:
        self.quiet = quiet
        self.tag = tag  # said on every line (the public development keys)
        self.bar = progress_bar(duration_s, "simulated", "s", quiet=quiet,
                                bar_format="{desc} {n:.1f}/{total:g} s |{bar}| "
                                           "wall {elapsed} {postfix}")

    def __call__(self, sim_s: float, duration_s: float, wall_s: float) -> None:
        if not self.bar.disable and sim_s >= self.bar.n:
            self.bar.update(sim_s - self.bar.n)

    def done(self) -> None:
        self.bar.close()

    def event(self, text: str) -> None:
        if not self.quiet:
            line = f"fourwics hil: {self.tag}{text}"
            if self.bar.disable:
                print(line, file=sys.stderr, flush=True)
            else:
                self.bar.write(line, file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run (or with --report-only re-report) one HIL session; returns the exit code."""
    from hil.reports.hil_run import summary_lines, write_no_log_report, write_report
    from hil.sim.offline import offline_reference

    reference = None if args.no_offline else offline_reference

    out: Path = args.out
    if args.report_only:
        if not (out / MCAP_NAME).is_file():
            raise UserError(f"no {MCAP_NAME} in {out}")
        report = write_report(out, reference=reference, plots=not args.no_plots)
        print("\n".join(summary_lines(report)))
        return 0 if report["run"]["status"] == "completed" else 1
    cfg = build_config(args)
    from hil.faults import run as faults_run

    specs = faults_run.collect_specs(args.fault, args.fault_file)  # ValueError: exit 2
    try:
        cfg = prepare_run(cfg)
    except OrchestratorError as exc:
        raise UserError(str(exc)) from exc
    progress = _Progress(args.quiet, cfg.duration_s,
                         f"[{DEVELOPMENT_WARNING}] " if cfg.development_keys else "")
    if cfg.development_keys:
        print(f"fourwics hil: {DEVELOPMENT_WARNING}", file=sys.stderr, flush=True)
    _warn_delay(cfg)
    options = faults_run.fault_options(specs, cfg, OrchestratorOptions(
        progress_interval_s=0.5, logger_ready_timeout_s=args.logger_timeout))
    try:
        outcome = run_hil(cfg, options, on_progress=progress, on_event=progress.event)
    except OrchestratorError as exc:
        raise UserError(str(exc)) from exc
    finally:
        progress.done()
    if specs:
        summary = faults_run.fault_summary(Path(cfg.out_dir), specs, options)
        print("\n".join(faults_run.summary_lines(summary)))
    facts = outcome.to_dict()
    (Path(cfg.out_dir) / PROCESSES_NAME).write_text(json.dumps(facts, indent=1) + "\n")
    run_info = {k: v for k, v in facts.items() if k != "processes"}
    run_info["duration_s"] = cfg.duration_s
    if outcome.status == "interrupted":
        print(f"fourwics hil: {outcome.message}", file=sys.stderr)
    elif outcome.status != "completed":
        print(f"fourwics hil: node {outcome.failed_node} failed: {outcome.message}",
              file=sys.stderr)
        _print_exit_codes(outcome.processes())
    if not outcome.ok:
        # a partial log: report what it holds, quickly (no offline run, no plots), and
        # say in the report's first lines that the run did not complete
        try:
            write_report(out, processes=outcome.processes(), plots=False,
                         run=run_info)
        except (ValueError, OSError, KeyError, IndexError) as exc:  # a log cut short
            write_no_log_report(out, run_info, outcome.processes(), str(exc) or repr(exc))
        print(f"fourwics hil: report ({outcome.status} run, not a result): "
              f"{out / 'report.md'}", file=sys.stderr)
        return 130 if outcome.status == "interrupted" else 1
    if not args.quiet:
        progress.event("writing the report" + ("" if args.no_offline else
                                                " (with the offline reference run)"))
    report = write_report(out, reference=reference,
                          processes=outcome.processes(), plots=not args.no_plots, run=run_info)
    print("\n".join(summary_lines(report)))
    print(f"  report: {out / 'report.md'}")
    return 0


def _warn_delay(cfg: RunConfig) -> None:
    """One line on stderr when the run's D_apply is not the delay its gains were designed
    for (the report records both)."""
    from hil.rig.calibration import controller_calibration, delay_warning
    from plant_sim.params import load_params

    cal = controller_calibration(cfg.controller, load_params(cfg.params_path),
                                 cfg.calibration_4wics or cfg.calibration_centralized)
    text = None if cal is None else delay_warning(cal.calibration_version, cal.apply_delay_s,
                                                  cal.design_input_delay_s)
    if text:
        print(f"fourwics hil: {text}", file=sys.stderr)


def _print_exit_codes(processes: dict[str, Any]) -> None:
    for name, p in processes.items():
        if not p.get("external"):
            print(f"  {name:<12} exit code {p.get('exit_code')}"
                  + ("  (killed after timeout)" if p.get("killed") else ""), file=sys.stderr)
