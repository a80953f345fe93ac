"""``fourwics tradeoff``: driver RMS against road holding over a sweep of the road-holding weight.

Re-designs every calibration (4WICS: locals and the center's feed-forward; the centralized
LQG without and with preview) for each tire-deflection weight ``q_tire`` of their costs,
runs 4WICS, the locals-only ablation, centralized and centralized-preview over the same
road, and writes ``DIR/tradeoff.json`` and ``DIR/tradeoff.png`` (driver RMS against the
worst corner's dynamic tire load RMS / static load and against the max suspension travel,
passive marked). About 10 s of design and four runs a weight.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.cli.commands.sim import add_sensor_noise_argument, write_json
from plant_sim.params import load_params


def register(subparsers: Any) -> None:
    """Add the ``tradeoff`` subcommand."""
    p = subparsers.add_parser(
        "tradeoff", help="comfort vs road holding: sweep the road-holding weight, Pareto figure",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--weights", default="5e3,1e4,2e4,4e4,8e4", metavar="Q,Q,...",
                   help="the one cost's tire-deflection weight q_tire per m^2, for every "
                        "design (default %(default)s; shipped: 2e4)")
    p.add_argument("--scenario", default="c-road", metavar="NAME",
                   help="road (default %(default)s)")
    p.add_argument("--duration", type=float, default=60.0, metavar="S",
                   help="simulated time per run in s (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="road random seed (default 0)")
    p.add_argument("--params", metavar="FILE",
                   help="paper (default), paper-loaded or a JSON file of overrides")
    add_sensor_noise_argument(p)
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
                           progress=lambda m: print(m, file=sys.stderr, flush=True),
                           sensor_noise=args.sensor_noise == "on")
    except RuntimeError as exc:
        raise UserError(f"design failed: {exc}") from exc
    if not doc["points"]:
        raise UserError("no weight could be designed: " + "; ".join(
            f"{f['q_tire']:g}: {f['error']}" for f in doc["failed"]))
    out: Path = args.out
    write_json(out / "tradeoff.json", doc)
    fig = write_tradeoff_figure(doc, out / "tradeoff.png")
    pv = doc["passive"]
    print("driver RMS / worst-corner dynamic tire load ratio / max travel (m) / the one cost")
    names = doc["controllers"]
    print(f"{'q_tire':>8s} " + " ".join(f"{n:>29s}" for n in names))
    for p in doc["points"]:
        print(f"{p['q_tire']:8.3g} " + " ".join(
            f"{p[n]['driver_rms']:6.4f}/{p[n]['worst_dynamic_tire_load_ratio']:6.4f}/"
            f"{p[n]['max_travel_m']:.4f}/{p[n]['reference_cost']:.3f}".rjust(29)
            for n in names))
    print(f"{'passive':>8s} {pv['driver_rms']:6.4f}/{pv['worst_dynamic_tire_load_ratio']:6.4f}/"
          f"{pv['max_travel_m']:.4f}/{pv['reference_cost']:.3f}")
    print(f"wrote {out / 'tradeoff.json'} and {fig}")
    return 0
