"""``fourwics firmware build|bench --node NODE``: deployable bundles of a controller node.

``build --out DIR`` writes ``DIR/NODE.pyz``: one runnable zipapp with the ECU application
(firmware_py), the lean runner, the DBC, the node's frozen calibration and a manifest
(versions, SHA-256 of every part, calibration id, DBC hash, git commit). Run it on a
target that has only python-can, msgpack and cantools: ``python3 NODE.pyz --bus
socketcan:can0``; ``python3 NODE.pyz --manifest`` checks every part and prints the
manifest. ``--micropython`` (local nodes) writes ``DIR/NODE_mpy/`` instead: the
frame-level local compiled to ``.mpy`` (:mod:`hil.deploy.mpy_frames`; see README,
"Deploy to a target").

``golden --node NODE`` (or ``all``): the frozen frame-level golden vectors
``tests/golden/NODE.jsonl`` from the CPython frame-level ECUs on the offline runner's
sensor frames with injected faults (:mod:`hil.sim.golden`); the one command that
regenerates them after an ECU semantics change (review the diff).

``bench``: worst-case and p99 ECU step time over random-input steps, peak memory
(tracemalloc) and bundle size; for local nodes also the MicroPython run when Node and
the npm package are available.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.cli import UserError


def register(subparsers: Any) -> None:
    """Add the ``firmware`` subcommand."""
    from hil.deploy.build import bundle_nodes

    nodes = bundle_nodes()
    p = subparsers.add_parser(
        "firmware", help="build and bench deployable firmware bundles of a controller node",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="write DIR/NODE.pyz (or the MicroPython files)")
    b.add_argument("--node", required=True, choices=nodes, metavar="NODE",
                   help=f"controller node: {', '.join(nodes)}")
    b.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    b.add_argument("--calibration", type=Path, metavar="FILE",
                   help="calibration JSON to freeze in (default: the shipped one)")
    b.add_argument("--params", metavar="FILE",
                   help="vehicle parameters the calibration must be for (default: the paper set)")
    keys = b.add_mutually_exclusive_group()
    keys.add_argument("--keys", type=Path, metavar="FILE",
                      help="SecOC key file whose keys of this node's pairs are provisioned "
                           "(required: `fourwics keys --out FILE` makes one)")
    keys.add_argument("--development-keys", action="store_true",
                      help="provision the public development keys instead (for tests; the "
                           "manifest and the bundle's start-up say so)")
    b.add_argument("--micropython", action="store_true",
                   help="local nodes: write DIR/NODE_mpy/ (.mpy by mpy-cross, main.py: "
                        "inputs.jsonl -> outputs.jsonl, frames in and out)")
    b.set_defaults(func=run_build)
    c = sub.add_parser("bench", help="step time, peak memory and bundle size of a node")
    c.add_argument("--node", required=True, choices=nodes, metavar="NODE",
                   help=f"controller node: {', '.join(nodes)}")
    c.add_argument("--steps", type=int, default=100_000, metavar="N",
                   help="random-input steps (default 100000)")
    c.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    c.add_argument("--json", type=Path, metavar="OUT", help="also write the figures as JSON")
    c.set_defaults(func=run_bench)
    # hil.sim.golden is imported only when the command runs (every node process parses
    # this command line)
    g = sub.add_parser("golden", help="write the frozen frame-level golden vectors of a node")
    g.add_argument("--node", required=True, metavar="NODE",
                   help="center, local_fr, local_fl, local_rr, local_rl, centralized, "
                        "wheel_fr (it stands for the four wheels: one class) or all")
    g.add_argument("--steps", type=int, metavar="N",
                   help="instants per file (default and minimum 2000)")
    g.add_argument("--out", type=Path, metavar="FILE",
                   help="output file (one node; default tests/golden/NODE.jsonl; with "
                        "--node all: a folder)")
    g.set_defaults(func=run_golden)


def run_build(args: argparse.Namespace) -> int:
    from hil.rig.calibration import vehicle_of

    if args.calibration is not None and not args.calibration.is_file():
        raise UserError(f"no such calibration: {args.calibration}")
    vehicle = vehicle_of(args.params)  # the calibration must be for this vehicle
    from firmware_py.comm.keys import development_keys, load_keys

    if args.keys is None and not args.development_keys:
        raise UserError("a bundle needs its keys: --keys FILE (`fourwics keys --out FILE` "
                        "makes one), or --development-keys for the public test set")
    ring = development_keys() if args.development_keys else load_keys(args.keys)
    if args.micropython:
        from hil.deploy.mpy_frames import build_frame_micropython

        if not args.node.startswith("local_"):
            raise UserError(f"--micropython builds local nodes only (local_fr, local_fl, "
                            f"local_rr, local_rl), not {args.node!r}")
        mpy = build_frame_micropython(args.node, args.out, ring, args.calibration, vehicle[0])
        print(f"wrote {mpy.package_dir} ({mpy.files} files, sources compiled by mpy-cross)")
        return 0
    from hil.deploy.build import build_bundle

    res = build_bundle(args.node, args.out, args.calibration, vehicle, keys=ring)
    m = res.manifest
    print(f"wrote {res.path} ({res.size_bytes / 1024:.1f} KiB): calibration "
          f"{m['calibration']['id']}, DBC sha256 {m['dbc']['sha256'][:12]}, "
          f"keys {m['keys']['name']!r} ({len(m['keys']['pairs'])} pairs"
          f"{', PUBLIC development keys' if m['keys']['development'] else ''}), "
          f"commit {m['git_commit'][:12]}")
    return 0


def run_golden(args: argparse.Namespace) -> int:
    from hil.sim.golden import (
        DEFAULT_STEPS,
        GOLDEN_DIR,
        GOLDEN_NODES,
        MIN_STEPS,
        configuration,
        generate,
        write_golden,
    )

    steps = DEFAULT_STEPS if args.steps is None else args.steps
    if steps < MIN_STEPS:
        raise UserError(f"--steps must be >= {MIN_STEPS}, got {steps}")
    if args.node != "all" and args.node not in GOLDEN_NODES:
        raise UserError(f"no golden file for node {args.node!r}; nodes: "
                        f"{', '.join(GOLDEN_NODES)} or all")
    nodes = GOLDEN_NODES if args.node == "all" else (args.node,)
    folder = args.out if args.node == "all" and args.out is not None else GOLDEN_DIR
    by_config: dict[str, Any] = {}
    for name in nodes:
        config = configuration(name)
        if config not in by_config:  # one bus run gives every node of a configuration
            by_config[config] = generate(config, steps)
        path = args.out if args.node != "all" and args.out is not None else (
            folder / f"{name}.jsonl")
        write_golden(path, by_config[config][name])
        print(f"wrote {path} ({steps} steps, {path.stat().st_size / 1e6:.2f} MB)")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    from hil.bench.firmware import bench_node

    if args.steps < 1:
        raise UserError(f"--steps must be >= 1, got {args.steps}")
    res = bench_node(args.node, args.steps, args.seed)
    for key, value in res.items():
        if isinstance(value, dict):
            print(f"{key}:")
            for k, v in value.items():
                print(f"  {k}: {v}")
        else:
            print(f"{key}: {value}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0
