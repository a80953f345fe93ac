"""``fourwics tradeoff``: driver RMS against road holding over a sweep of the road-holding weight.

Re-designs the 4WICS calibration (locals and the center's feed-forward) for each local
tire-deflection weight ``q_tire``, runs 4WICS and the locals-only ablation over the same
road, and writes ``DIR/tradeoff.json`` and ``DIR/tradeoff.png`` (driver RMS against the
worst corner's dynamic tire load RMS / static load, passive marked). About 10 s a weight.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.cli.commands.sim import write_json
from plant_sim.params import load_params


def register(subparsers: Any) -> None:
    """Add the ``tradeoff`` subcommand."""
    p = subparsers.add_parser(
        "tradeoff", help="comfort vs road holding: sweep the road-holding weight, Pareto figure",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--weights", default="2e4,3e4,4e4,6e4,1e5", metavar="Q,Q,...",
                   help="local q_tire values per m^2 (default %(default)s; shipped 6e4)")
    p.add_argument("--scenario", default="c-road", metavar="NAME",
                   help="road (default %(default)s)")
    p.add_argument("--duration", type=float, default=60.0, metavar="S",
                   help="simulated time per run in s (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="road random seed (default 0)")
    p.add_argument("--params", metavar="FILE",
                   help="paper (default), paper-loaded or a JSON file of overrides")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep; exit code 0."""
    from hil.sim.tradeoff import run_tradeoff, write_tradeoff_figure

    try:
        weights = [float(w) for w in args.weights.split(",") if w.strip()]
    except ValueError as exc:
        raise UserError(f"--weights must be numbers separated by commas: {exc}") from exc
    if not weights or any(not w > 0.0 for w in weights):
        raise UserError("--weights must be numbers > 0")
    if not args.duration > 0.0:
        raise UserError(f"--duration must be > 0 s, got {args.duration}")
    params = load_params(args.params)
    try:
        doc = run_tradeoff(weights, params=params, scenario=args.scenario,
                           duration_s=args.duration, seed=args.seed,
                           progress=lambda m: print(m, file=sys.stderr, flush=True))
    except RuntimeError as exc:
        raise UserError(f"design failed: {exc}") from exc
    if not doc["points"]:
        raise UserError("no weight could be designed: " + "; ".join(
            f"{f['q_tire']:g}: {f['error']}" for f in doc["failed"]))
    out: Path = args.out
    write_json(out / "tradeoff.json", doc)
    fig = write_tradeoff_figure(doc, out / "tradeoff.png")
    pv = doc["passive"]
    print(f"{'q_tire':>8s} {'4wics drv':>10s} {'worst dyn':>10s} {'locals drv':>11s} "
          f"{'worst dyn':>10s}")
    for p in doc["points"]:
        a, b = p["4wics"], p["locals-only"]
        print(f"{p['q_tire']:8.3g} {a['driver_rms']:10.4f} "
              f"{a['worst_dynamic_tire_load_ratio']:10.4f} {b['driver_rms']:11.4f} "
              f"{b['worst_dynamic_tire_load_ratio']:10.4f}")
    print(f"{'passive':>8s} {pv['driver_rms']:10.4f} {pv['worst_dynamic_tire_load_ratio']:10.4f}")
    print(f"wrote {out / 'tradeoff.json'} and {fig}")
    return 0
