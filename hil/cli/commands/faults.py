"""``fourwics faults``: the fault campaign, or the fuzzing benchmark.

``fourwics faults --out DIR [--quick]`` runs every fault kind against 4WICS HIL runs
(c-road; frame faults in lockstep, timing and process faults in real time) and writes
DIR/faults.json, DIR/faults.md and DIR/figures/*.png (force and travel of the affected
wheel around each fault); each run's log and outputs are in DIR/runs/NAME/. Exit code
0 when every fault passes its checks, 1 otherwise.

``fourwics faults --fuzz N [--json OUT]`` feeds N random frames (split over the
codec, the four wheel ECU and the four local controller input paths) and reports
frames/s, the total and any escaped exception or NaN / out-of-limit actuator value
(exit 1 if any).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from hil.cli import UserError


def register(subparsers: Any) -> None:
    """Add the ``faults`` subcommand."""
    p = subparsers.add_parser("faults", help="fault campaign on the HIL system, or fuzzing",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, metavar="DIR", help="campaign output directory")
    p.add_argument("--quick", action="store_true",
                   help="short version: two runs, 0.5 s per fault (about 1 min)")
    p.add_argument("--only", action="append", default=[], metavar="FAULT",
                   help="run only this fault case (repeatable), e.g. bitflip, kill_local")
    p.add_argument("--bus", default="auto", metavar="SPEC", help="bus spec (default auto)")
    p.add_argument("--seed", type=int, default=0, help="road and fault seed (default 0)")
    p.add_argument("--report-only", action="store_true",
                   help="do not run: judge the runs already in --out again")
    p.add_argument("--fuzz", type=int, metavar="N", help="fuzz benchmark with N frames in all")
    p.add_argument("--json", type=Path, metavar="OUT", help="--fuzz: write the results here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.fuzz is not None:
        return _fuzz(args)
    if args.out is None:
        raise UserError("give --out DIR (campaign) or --fuzz N (fuzz benchmark)")
    from hil.faults.campaign import run_campaign
    from hil.harness.orchestrator import OrchestratorError

    try:
        data = run_campaign(args.out, quick=args.quick, bus=args.bus, seed=args.seed,
                            only=args.only, report_only=args.report_only,
                            on_event=lambda s: print(f"fourwics faults: {s}", file=sys.stderr))
    except OrchestratorError as exc:
        raise UserError(str(exc)) from exc
    for r in data["faults"]:
        failed = ", ".join(k for k, v in r["checks"].items() if not v)
        print(f"  {'PASS' if r['pass'] else 'FAIL'} {r['fault']:<12} injected {r['injected']:>5}"
              f"  rejected {r['rejected']:>5}  safe {r['time_to_safe_ms']} ms"
              f"  recover {r['time_to_recover_ms']} ms  travel {r['max_travel_m']} m"
              f"  lost {r['frames_lost']}" + (f"  ({failed})" if failed else ""))
    print(f"{data['passed']} of {data['total']} faults pass; report: {args.out / 'faults.md'}")
    return 0 if data["passed"] == data["total"] else 1


def _fuzz(args: argparse.Namespace) -> int:
    from hil.faults.fuzz import default_targets, fuzz_target

    if args.fuzz < 1:
        raise UserError(f"--fuzz must be >= 1 frame, got {args.fuzz}")
    targets = default_targets()
    per = -(-args.fuzz // len(targets))
    results = []
    for k, t in enumerate(targets):
        r = fuzz_target(t, per, args.seed + k)
        results.append(r)
        print(f"  {r.target:<9} {r.frames:>9} frames  {r.frames_per_s:>8.0f} frames/s  "
              f"{r.outputs:>8} outputs checked  escapes {r.escapes}  violations "
              f"{r.violations}" + (f"  first: {r.first_problem}" if r.first_problem else ""))
    total = sum(r.frames for r in results)
    secs = sum(r.seconds for r in results)
    bad = sum(r.escapes + r.violations for r in results)
    print(f"fuzz: {total} frames in {secs:.1f} s ({total / secs:.0f} frames/s), "
          f"{bad} problems")
    if args.json:
        args.json.write_text(json.dumps({"total_frames": total, "seconds": secs,
                                         "frames_per_s": total / secs, "problems": bad,
                                         "targets": [r.as_dict() for r in results]}, indent=1))
    return 1 if bad else 0
