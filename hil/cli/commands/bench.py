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
from hil.bench.online import DEFAULT_MPY_ROUNDS, DEFAULT_ROUNDS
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
    p.add_argument("--sim-repeats", type=int, default=3, metavar="N",
                   help="whole `fourwics sim` processes (60 s C-road, 4WICS) for their median "
                        "wall time (default %(default)s, 0 = skip)")
    p.add_argument("--sweep-workers", type=int, default=0, metavar="N",
                   help="also time the 200-case sweep benchmark with N workers (minutes; "
                        "the target is for 2; default 0 = skip)")
    p.add_argument("--profile", action="store_true",
                   help="also profile the in-process run (cProfile) and the sim process's "
                        "phases and imports (JSON key profile)")
    p.add_argument("--no-parallel", action="store_true",
                   help="skip the four-process parallel measurement")
    p.add_argument("--seed", type=int, default=0, help="road seed (default 0)")
    p.add_argument("--online", action="store_true",
                   help="time online redesign rounds instead (paper Sect. 4.3: every layer "
                        "re-derives its models and Riccati solutions for a new sprung mass)")
    p.add_argument("--rounds", type=int, default=DEFAULT_ROUNDS, metavar="N",
                   help="online rounds on CPython (default %(default)s; totals are also "
                        "given for the paper's 200)")
    p.add_argument("--micropython-rounds", type=int, default=DEFAULT_MPY_ROUNDS, metavar="N",
                   help="online rounds under MicroPython (WebAssembly, Node; default "
                        "%(default)s, 0 = skip; a centralized round takes about 20 s there)")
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
    if args.sim_repeats < 0:
        raise UserError(f"--sim-repeats must be >= 0, got {args.sim_repeats}")
    if args.sweep_workers < 0:
        raise UserError(f"--sweep-workers must be >= 0, got {args.sweep_workers}")
    if args.json:
        check_output(args.json, "--json")  # before minutes of work, not after
    print(f"recording {args.cycles} cycles of C-road with 4WICS and timing the controllers "
          "...", file=sys.stderr, flush=True)
    parallel = not args.no_parallel
    with progress_bar(bench_steps(parallel, args.runner_repeats, args.codec_rounds,
                                  args.sim_repeats, args.sweep_workers, args.profile),
                      "bench", "step") as bar:
        begun: list[str] = []

        def step(label: str) -> None:  # a phase begins: the one before it is done
            bar.update(1 if begun else 0)
            begun.append(label)
            bar.set_postfix_str(label)

        r = run_bench(args.cycles, parallel=parallel, runner_repeats=args.runner_repeats,
                      seed=args.seed, on_step=step, codec_rounds=args.codec_rounds,
                      sim_repeats=args.sim_repeats, sweep_workers=args.sweep_workers,
                      profile=args.profile)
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
    w = r["sim_process_60s_c_road_4wics_wall_s"]
    if w is not None:
        print(f"the same as a whole `fourwics sim` process: {w:.2f} s (median of "
              f"{len(r['sim_process_wall_s_all'])})")
    sw = r.get("sweep_200")
    if sw is not None:
        print(f"200-case sweep, {sw['workers']} workers: {sw['wall_s']:.1f} s")
    prof = r.get("profile")
    if prof is not None:
        print("where the in-process run's time goes (cProfile, own time by area):")
        for row in prof["runner"]["areas"]:
            print(f"  {row['share'] * 100:5.1f} %  {row['area']}")
        print("the sim process's phases (s):")
        for phase, sec in prof["sim_process"]["phases"].items():
            print(f"  {sec:6.3f}  {phase}")
    print(f"build: {r['build']['build']}")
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
    if args.micropython_rounds < 0:
        raise UserError(f"--micropython-rounds must be >= 0, got {args.micropython_rounds}")
    if args.json:
        check_output(args.json, "--json")
    print(f"timing {args.rounds} online redesign rounds on CPython (center, four locals, "
          f"centralized; then the locals in four processes) and {args.micropython_rounds} "
          "under MicroPython ...", file=sys.stderr, flush=True)
    o = run_online_bench(args.rounds, parallel=not args.no_parallel,
                         micropython_rounds=args.micropython_rounds)
    if args.json:
        write_json(args.json, {"format": "fourwics-bench", "online": o})
    fl, cp, mp_ = o["flops"], o["cpython"], o["micropython"]
    print(f"online redesign, per round (medians; CPython over {o['rounds']} rounds, "
          f"MicroPython over {0 if mp_ is None else mp_['rounds']}), solver: "
          f"{o['architectures']['4wics']['solver']}")
    print(f"  {'':30s} {'Mflop':>8s} {'CPython ms':>11s} {'MicroPython ms':>15s}")

    def row(label: str, flops: float, key: str) -> None:
        c = cp[key] / 1e3
        m = "-" if mp_ is None else f"{mp_[key] / 1e3:15.1f}"
        print(f"  {label:30s} {flops / 1e6:8.3f} {c:11.2f} {m:>15s}")

    row("center", fl["center"], "center_us")
    row("slowest local", max(fl["local"].values()), "slowest_local_us")
    row("4WICS sequential", fl["sequential"], "sequential_us")
    row("4WICS parallel (1 ECU/wheel)", fl["parallel"], "parallel_us")
    row("centralized", fl["centralized"], "centralized_us")
    r = o["ratios"]
    mr = r["micropython"]
    print(f"4WICS / centralized: flops sequential {r['flops']['sequential']:.3f}, parallel "
          f"{r['flops']['parallel']:.3f}; CPython sequential {r['cpython']['sequential']:.3f}, "
          f"parallel {r['cpython']['parallel']:.3f}, four processes "
          f"{_ratio(r['cpython']['parallel_4proc'])} ({o['environment']['cpu_count']} cores)")
    if mr is None:
        print(f"MicroPython: {o['micropython_note']}")
    else:
        print(f"MicroPython: sequential {mr['sequential']:.3f} (target <= 0.5), parallel "
              f"{mr['parallel']:.3f} (target <= 0.294); paper {o['paper']['ratio']:.3f} "
              "(MATLAB)")
    print(f"load average before/after: {o['environment']['load_average_before']} / "
          f"{o['environment']['load_average_after']}")
    if args.json:
        print(f"wrote {args.json}")
    return 0
