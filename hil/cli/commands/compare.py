"""``fourwics compare``: passive, centralized (with and without preview), 4WICS and locals-only
over the same road (paper Sect. 4).

Writes ``DIR/compare.json`` (metrics per controller, reductions against the passive
car, the paper's Table 2 form, the issue's targets with pass/fail), ``DIR/compare.md``
and PNG figures like the paper's: for ``bump`` the driver, bounce, pitch and roll
accelerations over time (Figs. 5-8), for random roads their PSDs (Figs. 10-13) and the
road under each wheel (Fig. 9).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.cli.commands.sim import add_run_arguments, config_from_args, simulate, write_json
from hil.reports.offline import compare_markdown, compare_report, run_compare, write_figures
from hil.sim.offline import SimConfig, SimResult


def register(subparsers: Any) -> None:
    """Add the ``compare`` subcommand."""
    p = subparsers.add_parser(
        "compare",
        help="run passive, centralized, centralized-preview, 4WICS and locals-only; JSON, "
             "Markdown report and figures",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_run_arguments(p)
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the comparison; exit code 0 (targets that fail are reported, not an error)."""
    cfg = config_from_args(args, "passive")  # validates the shared options

    def runner(c: SimConfig, road: Any) -> tuple[SimResult, float]:
        return simulate(c, args.quiet, label=f"compare {c.scenario} {c.controller}", road=road)

    runs = run_compare(cfg.scenario, speed_kmh=cfg.speed_kmh, duration_s=cfg.duration_s,
                       seed=cfg.seed, params=cfg.params, runner=runner,
                       sensor_noise=cfg.sensor_noise)
    for r in runs.results.values():
        if r.delay_warning:
            print(r.delay_warning, file=sys.stderr)
    report = compare_report(runs)
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create {out}: {exc.strerror or exc}") from exc
    figures = [] if args.no_figures else write_figures(runs, out)
    report["figures"] = [p.name for p in figures]
    write_json(out / "compare.json", report)
    (out / "compare.md").write_text(compare_markdown(report, figures))
    c = report["controllers"]
    red = report["reduction_vs_passive_percent"]
    print(f"{report['scenario']} at {report['speed_kmh']:.1f} km/h, {report['duration_s']:g} s "
          f"(wall {sum(report['wall_time_s'].values()):.2f} s for {len(c)} runs)")
    print(f"{'':20s} {'driver':>8s} {'heave':>8s} {'pitch':>8s} {'roll':>8s} {'Wk drv':>8s}")
    for name in c:
        r = c[name]["rms"]
        print(f"{name:20s} {r['driver']:8.4f} {r['heave']:8.4f} {r['pitch']:8.4f} "
              f"{r['roll']:8.4f} {c[name]['weighted_rms_driver']:8.4f}")
    for name in red:
        r = red[name]
        print(f"{name + ' %':20s} " + " ".join(
            f"{r[k]:8.1f}" for k in ("driver", "heave", "pitch", "roll", "weighted_rms_driver")))
    if "center_contribution" in report:
        print(report["center_contribution"]["sentence"])
    fair = report.get("ratio_4wics_to_centralized_preview")
    if fair:
        print("4WICS / centralized-preview: " + ", ".join(
            f"{k} {fair['rms'][k]:.3f}" for k in ("driver", "heave", "pitch", "roll"))
            + f", max travel {fair['max_travel_m']:.3f}")
    for key, tg in report["targets"].items():
        if isinstance(tg, dict):
            m = tg["measured"]
            ms = f"{m:.4g}" if isinstance(m, float) else str(m)
            print(f"  {'PASS' if tg['pass'] else 'FAIL'} {key}: {ms} ({tg['threshold']})")
    print(report["summary"])
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'} and {len(figures)} figures")
    return 0
