"""``fourwics bench``: per-cycle compute time of the controllers and the runner speed.

Records the measurements of an offline C-road run with 4WICS, replays them through the
center layer, the local layers (one, four in sequence, four in parallel worker
processes) and the centralized LQG, timing each step with ``time.perf_counter_ns``
(see :mod:`hil.bench.compute` for what each number means), and times 60 s of simulated C-road.
Timings are noisy: medians and p99 over the cycles.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hil.bench.compute import bench_steps, run_bench
from hil.cli import UserError
from hil.cli.commands.sim import write_json
from hil.cli.progress import progress_bar
from hil.harness.outputs import check_output


def register(subparsers: Any) -> None:
    """Add the ``bench`` subcommand."""
    p = subparsers.add_parser(
        "bench",
        help="per-cycle compute time: center, locals (sequential/parallel), centralized",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--cycles", type=int, default=2000, metavar="N",
                   help="control cycles to time (default %(default)s = 40 s of C-road)")
    p.add_argument("--runner-repeats", type=int, default=3, metavar="N",
                   help="60 s C-road runs for the runner speed (default %(default)s, 0 = skip)")
    p.add_argument("--codec-rounds", type=int, default=30, metavar="N",
                   help="timing samples per DBC message for the codec figures (default "
                        "%(default)s, 0 = skip)")
    p.add_argument("--no-parallel", action="store_true",
                   help="skip the four-process parallel measurement")
    p.add_argument("--seed", type=int, default=0, help="road seed (default 0)")
    p.add_argument("--online", action="store_true",
                   help="time online redesign rounds instead (paper Sect. 4.3: every layer "
                        "re-derives its models and Riccati solutions for a new sprung mass)")
    p.add_argument("--rounds", type=int, default=200, metavar="N",
                   help="online rounds (default %(default)s, the paper's)")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the results here")
    p.set_defaults(func=run)


def _us(x: float | None) -> str:
    return "-" if x is None else f"{x:8.1f}"


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; exit code 0 (targets that fail are reported, not an error)."""
    if args.online:
        return run_online(args)
    if args.cycles < 10:
        raise UserError(f"--cycles must be at least 10, got {args.cycles}")
    if args.runner_repeats < 0:
        raise UserError(f"--runner-repeats must be >= 0, got {args.runner_repeats}")
    if args.codec_rounds < 0:
        raise UserError(f"--codec-rounds must be >= 0, got {args.codec_rounds}")
    if args.json:
        check_output(args.json, "--json")  # before minutes of work, not after
    print(f"recording {args.cycles} cycles of C-road with 4WICS and timing the controllers "
          "...", file=sys.stderr, flush=True)
    parallel = not args.no_parallel
    with progress_bar(bench_steps(parallel, args.runner_repeats, args.codec_rounds), "bench",
                      "step") as bar:
        begun: list[str] = []

        def step(label: str) -> None:  # a phase begins: the one before it is done
            bar.update(1 if begun else 0)
            begun.append(label)
            bar.set_postfix_str(label)

        r = run_bench(args.cycles, parallel=parallel, runner_repeats=args.runner_repeats,
                      seed=args.seed, on_step=step, codec_rounds=args.codec_rounds)
        bar.update(1)
    if args.json:
        write_json(args.json, r)
    print(f"per control cycle over {r['cycles']} cycles (us)   median      p99")
    rows = [("center layer", "center"), ("one local layer (FR)", "local"),
            ("4 locals sequential", "locals_sequential"),
            ("4 locals parallel (4 procs)", "locals_parallel"),
            ("  same incl. barrier sync", "locals_parallel_sync"),
            ("4 locals ideal parallel", "locals_ideal_parallel"),
            ("centralized LQG", "centralized"), ("4WICS whole cycle, 1 proc", "hierarchical")]
    for label, key in rows:
        print(f"  {label:32s} {_us(r.get(key + '_us'))} {_us(r.get(key + '_p99_us'))}")
    red = r["reduction_percent"]
    paper = r["paper"]
    print(f"(center + locals) / centralized: parallel {_ratio(r['ratio_4wics_to_centralized'])}"
          f", sequential {_ratio(r['ratio_4wics_sequential_to_centralized'])}, ideal parallel "
          f"{_ratio(r['ratio_4wics_ideal_parallel_to_centralized'])}")
    print(f"reduction vs centralized: parallel {_pct(red['parallel'])}, sequential "
          f"{_pct(red['sequential'])}, ideal parallel {_pct(red['ideal_parallel'])}; paper "
          f"{paper['reduction_percent']:.1f} % ({paper['4wics_ms_per_cycle']:.2f} ms vs "
          f"{paper['traditional_ms_per_cycle']:.2f} ms per cycle, MATLAB)")
    c = r.get("codec")
    if c is not None:
        print(f"codec, one frame encoded + decoded with E2E, mean over {len(c['messages'])} "
              f"messages: plan {c['plan_us']:.2f} us, cantools {c['cantools_us']:.2f} us "
              f"(ratio {c['ratio']:.2f})")
    w = r["runner_60s_c_road_4wics_wall_s"]
    if w is not None:
        print(f"offline runner, 60 s of C-road with 4WICS in process: {w:.2f} s "
              f"({60.0 / w:.0f}x real time)")
    for key, tg in r["targets"].items():
        status = "SKIP" if tg["pass"] is None else ("PASS" if tg["pass"] else "FAIL")
        m = tg["measured"]
        print(f"  {status} {key}: {'-' if m is None else f'{m:.3g}'} ({tg['threshold']})")
    if args.json:
        print(f"wrote {args.json}")
    return 0


def _ratio(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f} %"


def run_online(args: argparse.Namespace) -> int:
    """``--online``: the redesign rounds (:mod:`hil.bench.online`), JSON key ``online``."""
    from hil.bench.online import run_online_bench

    if args.rounds < 1:
        raise UserError(f"--rounds must be at least 1, got {args.rounds}")
    print(f"timing {args.rounds} online redesign rounds (center, four locals, centralized; "
          "then the locals in four processes) ...", file=sys.stderr, flush=True)
    o = run_online_bench(args.rounds, parallel=not args.no_parallel)
    if args.json:
        write_json(args.json, {"format": "fourwics-bench", "online": o})
    print(f"online redesign, median per round over {o['rounds']} rounds (us)")
    for label, key in (("center (m_ci, split, reference)", "center_us"),
                       ("slowest local (model, Riccati)", "local_us"),
                       ("4 locals sequential", "locals_sequential_us"),
                       ("4 locals in 4 processes", "locals_parallel_measured_us"),
                       ("centralized (full model, Riccati)", "centralized_us")):
        print(f"  {label:36s} {_us(o.get(key))}")
    t = o["totals_for_200_rounds_s"]
    pp = o["paper"]
    print(f"(center + slowest local) / centralized {o['ratio_parallel']:.3f} (target <= 0.294), "
          f"sequential {o['ratio_sequential']:.3f} (target <= 0.5), measured parallel "
          f"{_ratio(o['ratio_parallel_measured'])}")
    print(f"200 rounds: 4WICS {t['4wics_parallel']:.3f} s parallel / "
          f"{t['4wics_sequential']:.3f} s sequential, centralized {t['centralized']:.3f} s; "
          f"paper {pp['4wics_s']} s / {pp['traditional_s']} s (ratio {pp['ratio']:.3f}, MATLAB)")
    if args.json:
        print(f"wrote {args.json}")
    return 0
