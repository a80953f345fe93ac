"""``fourwics sweep``: ``fourwics sim`` over a grid of roads, speeds, payloads, seeds, controllers.

Every case is exactly the run ``fourwics sim --scenario ROAD --speed KMH --payload-kg KG
--seed N --controller NAME [--duration S]`` computes; its whole ``sim --json`` document is
kept in ``DIR/cases/`` (one file per case, written atomically), so a rerun of the same
command skips the finished cases and an interrupted sweep loses nothing.

Writes ``DIR/sweep.json`` ({"rows": [...]}, one row per case in grid order),
``DIR/sweep.csv`` (the same rows flattened; ``DIR/sweep.parquet`` too, same columns,
when pyarrow is installed: the ``parquet`` extra), ``DIR/sweep.md`` (per road, speed and
payload: median and spread over seeds of the driver RMS ratios 4WICS/passive,
4WICS/centralized and 4WICS/centralized-preview) and heatmaps
``DIR/heatmap_vs_BASELINE_payload_KGkg.png``.

Engines: a local process pool (``--workers``, default one per core), or a Dask
cluster with ``--scheduler tcp://HOST:PORT`` (needs ``pip install 'fourwics[cluster]'``
here and on the workers; start one single-threaded worker per core with
``OPENBLAS_NUM_THREADS=1 dask worker tcp://HOST:PORT --nthreads 1``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hil.cli import UserError
from hil.cli.commands.sim import add_sensor_noise_argument
from hil.cli.progress import progress_bar
from hil.harness.outputs import check_output
from hil.sim import offline
from hil.sim.sweep import (
    ROAD_HELP,
    SweepGrid,
    SweepInterrupted,
    check_grid,
    connect_scheduler,
    default_workers,
    parse_controllers,
    parse_payloads,
    parse_roads,
    parse_seeds,
    parse_speeds,
    run_sweep,
)
from plant_sim.params import load_params


def register(subparsers: Any) -> None:
    """Add the ``sweep`` subcommand."""
    p = subparsers.add_parser(
        "sweep",
        help="offline runs over a grid of roads, speeds, payloads, seeds and controllers",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--roads", default="iso-C", metavar="LIST",
                   help=f"comma-separated: {ROAD_HELP} (default %(default)s)")
    p.add_argument("--speeds", default="60", metavar="KMH,...",
                   help="vehicle speeds in km/h (default %(default)s)")
    p.add_argument("--payload-kg", default="0", metavar="KG,...",
                   help="masses added to the simulated body at the seat position; the "
                        "controllers keep the nominal calibration (default %(default)s)")
    p.add_argument("--seeds", default="0", metavar="LIST",
                   help="road seeds: numbers and ranges, e.g. 0-9 or 0-4,10 (default %(default)s)")
    p.add_argument("--controllers", default=None, metavar="LIST",
                   help="comma-separated, from " + ", ".join(offline.CONTROLLERS)
                        + " (default: all of them)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated time per case in s (default: as sim, 3 for bump, 60 else)")
    p.add_argument("--params", metavar="FILE",
                   help="nominal vehicle parameter JSON (default: the paper's Table 1)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--workers", type=int, metavar="N",
                   help=f"local worker processes (default: one per core, here "
                        f"{default_workers()})")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the cases on this Dask distributed scheduler instead")
    p.add_argument("--scheduler-timeout", type=float, default=5.0, metavar="S",
                   help="wait this long for the scheduler and a worker (default %(default)s)")
    add_sensor_noise_argument(p)
    p.add_argument("--no-figures", action="store_true", help="skip the heatmap PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def grid_from_args(args: argparse.Namespace) -> SweepGrid:
    """The validated grid (UserError on bad input), checked before any case runs."""
    try:
        controllers = parse_controllers(args.controllers or ",".join(offline.CONTROLLERS))
        grid = SweepGrid(parse_roads(args.roads), parse_speeds(args.speeds),
                         parse_payloads(args.payload_kg), parse_seeds(args.seeds),
                         controllers, args.duration, load_params(args.params),
                         args.sensor_noise == "on")
        check_grid(grid)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    return grid


def run(args: argparse.Namespace) -> int:
    """Run the sweep; exit code 0, or 1 when some cases failed (the others are kept)."""
    grid = grid_from_args(args)
    if args.workers is not None and args.scheduler:
        raise UserError("--workers sizes the local pool; with --scheduler the cluster's "
                        "workers run the cases")
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    check_output(args.out, "--out", directory=True)  # before any case, leaves nothing
    client = None
    if args.scheduler:  # an unreachable scheduler is an error before anything is written
        try:
            client = connect_scheduler(args.scheduler, timeout_s=args.scheduler_timeout)
        except ValueError as exc:
            raise UserError(str(exc)) from exc
    try:
        return _run(args, grid, workers, client)
    finally:
        if client is not None:
            client.close()


def _run(args: argparse.Namespace, grid: SweepGrid, workers: int, client: Any) -> int:
    out: Path = args.out

    def bar(total: int, done: int) -> Any:  # cases done / total with an ETA on a terminal
        return progress_bar(total, "sweep", "case", quiet=args.quiet, initial=done)

    try:
        doc = run_sweep(grid, out, workers, client, scheduler=args.scheduler or "",
                        figures=not args.no_figures, progress=bar)
    except SweepInterrupted as exc:
        print(f"fourwics sweep: {exc}; rerun the same command to resume", file=sys.stderr)
        raise
    except OSError as exc:
        raise UserError(f"cannot write to {out}: {exc.strerror or exc}") from exc
    failed = doc["failed"]
    print(f"{doc['cases_total']} cases: {doc['cases_run']} run, {doc['cases_skipped']} "
          f"already done, {len(failed)} failed, in {doc['wall_time_s']:.1f} s wall, "
          f"{doc['cases_cpu_time_s']:.1f} s CPU in the cases ({doc['engine']})")
    print(f"wrote {out / 'sweep.json'}, sweep.csv, {'sweep.parquet, ' if doc['parquet'] else ''}"
          f"sweep.md and {len(doc['figures'])} heatmaps")
    if failed:
        print(f"fourwics sweep: {len(failed)} case(s) failed, e.g. {failed[0]['case']}: "
              f"{failed[0]['error']}", file=sys.stderr)
        return 1
    return 0
