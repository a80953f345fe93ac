"""The codec plan runs on MicroPython: the emitted plan module (dbc/fourwics.dbc and the
CAN FD test DBC) with the portable runtime gives, under MicroPython's WebAssembly port
(Node), exactly what it gives under CPython on a few hundred random frames: decoded
values (float bits), out-of-range counts, CRCs, encoded bytes (runtime and straight-line
functions) and the saturation policy.

Skips when Node or the npm package is missing, unless ``FOURWICS_REQUIRE`` lists
``micropython`` (CI), like the portable local ECU test.
"""

from __future__ import annotations

import json
import random
import shutil
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from firmware_py.comm import codec
from firmware_py.comm import plan as rt
from firmware_py.comm import plan_build as pb
from hil.deploy.micropython import ensure_micropython, run_micropython

pytestmark = [pytest.mark.process]
FD_DBC = Path(__file__).resolve().parents[1] / "data" / "fd_test.dbc"
CASES = 400

MAIN_PY = '''\
"""Decode and encode every case of inputs.jsonl with the plan -> outputs.jsonl."""
import binascii
import json
import struct

import plan
from codec_plan import FUNCTIONS, MESSAGES, verify


def tag(v):
    if isinstance(v, float):  # exact: the bits, not a decimal repr
        return ["f", struct.unpack("<Q", struct.pack("<d", v))[0]]
    if isinstance(v, str):
        return ["s", v]
    return ["i", v]


def untag(t):
    if t[0] == "f":
        return struct.unpack("<d", struct.pack("<Q", t[1]))[0]
    return t[1]


def hexs(b):
    return binascii.hexlify(bytes(b)).decode()


def main():
    verify()
    steps = 0
    with open("inputs.jsonl") as src, open("outputs.jsonl", "w") as dst:
        for line in src:
            line = line.strip()
            if not line:
                continue
            case = json.loads(line)
            msg = MESSAGES[case["m"]]
            crc, dec, enc = FUNCTIONS[msg[plan.M_ID]]
            data = binascii.unhexlify(case["data"])
            n = len(msg[plan.M_SIGNALS])
            out = [0] * n
            out_fast = [0] * n
            bad = plan.decode_into(msg, data, out)
            bad_fast = dec(data, out_fast)
            values = [untag(t) for t in case["values"]]
            wild = [untag(t) for t in case["wild"]]
            first = plan.limit(msg, wild, case["saturate"])
            named = plan.decode(msg, data, True)
            dst.write(json.dumps({
                "decoded": [tag(v) for v in out], "decoded_fast": [tag(v) for v in out_fast],
                "bad": [bad, bad_fast, plan.out_of_range(msg, out)],
                "crc": [plan.e2e_crc(msg, data), crc(data), plan.crc_ok(msg, data)],
                "encoded": hexs(plan.encode_into(msg, values, bytearray(msg[plan.M_LEN]))),
                "encoded_fast": hexs(enc(values, bytearray(msg[plan.M_LEN]))),
                "limited": [first, [tag(v) for v in wild]],
                "named": [[k, tag(named[k])] for k in sorted(named)],
            }))
            dst.write("\\n")
            steps += 1
    with open("stats.json", "w") as f:
        json.dump({"steps": steps}, f)


main()
'''


def _bits(v: Any) -> list[Any]:
    if isinstance(v, float):
        return ["f", struct.unpack("<Q", struct.pack("<d", v))[0]]
    return ["i", v]


def _cases(plan: tuple[tuple[Any, ...], ...], seed: int = 0) -> list[dict[str, Any]]:
    rng = random.Random(seed)
    out = []
    for k in range(CASES):
        m = k % len(plan)
        msg = plan[m]
        values, wild = [], []
        for s in msg[rt.M_SIGNALS]:
            n, kind = s[rt.S_LEN], s[rt.S_KIND]
            if kind >= rt.K_FLOAT32:
                values.append(rng.uniform(s[rt.S_MIN], s[rt.S_MAX]))
            else:
                lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if s[rt.S_SIGNED] else (
                    0, (1 << n) - 1)
                raw = rng.randint(lo, hi)
                # a grid point, or a tie half a step above it (round half to even)
                tie = raw < hi and kind == rt.K_LINEAR and rng.random() < 0.3
                values.append((raw + 0.5) * s[rt.S_SCALE] + s[rt.S_OFFSET] if tie
                              else rt.physical(s, raw))
            span = s[rt.S_MAX] - s[rt.S_MIN]
            wild.append(rng.choice([s[rt.S_MIN] - span, s[rt.S_MAX] + span, s[rt.S_MIN],
                                    s[rt.S_MAX], s[rt.S_MIN] + 0.3 * span]))
        if msg[rt.M_CRC_SIGNAL] >= 0:
            values[msg[rt.M_CRC_SIGNAL]] = 0
        data = bytearray(rng.randrange(256) for _ in range(msg[rt.M_LEN]))
        if msg[rt.M_CRC] >= 0 and rng.random() < 0.5:  # half of them with a good CRC
            data[msg[rt.M_CRC]] = rt.e2e_crc(msg, data)
        out.append({"m": m, "data": bytes(data).hex(), "values": [_bits(v) for v in values],
                    "wild": [_bits(v) for v in wild], "saturate": rng.random() < 0.5})
    return out


@pytest.fixture(scope="module")
def package(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, tuple[Any, ...]]:
    pkg = tmp_path_factory.mktemp("plan_mpy")
    plan = pb.build_plan(codec.get_database().db) + pb.build_plan(codec.get_database(FD_DBC).db)
    (pkg / "codec_plan.py").write_text(pb.emit_module(plan, source="two DBCs",
                                                      specialized=True, runtime="plan"))
    shutil.copyfile(rt.__file__, pkg / "plan.py")
    (pkg / "main.py").write_text(MAIN_PY)
    return pkg, plan


def _cpython(pkg: Path, inputs: list[dict[str, Any]], work: Path) -> list[Any]:
    stage = work / "cpython"
    shutil.copytree(pkg, stage)
    (stage / "inputs.jsonl").write_text("".join(json.dumps(c) + "\n" for c in inputs))
    res = subprocess.run([sys.executable, "main.py"], cwd=stage, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return [json.loads(line) for line in (stage / "outputs.jsonl").read_text().splitlines()]


def test_plan_on_micropython_equals_cpython(package: tuple[Path, tuple[Any, ...]],
                                           tmp_path: Path,
                                           require: Callable[[str, str | None], None]) -> None:
    try:
        cache = ensure_micropython()
    except RuntimeError as exc:
        require("micropython", f"MicroPython (npm package) not available here: {exc}")
        return
    pkg, plan = package
    inputs = _cases(plan)
    want = _cpython(pkg, inputs, tmp_path)
    got, stats = run_micropython(pkg, inputs, tmp_path / "mpy", cache)
    assert "micropython" in str(stats["implementation"])
    assert stats["steps"] == len(inputs) == len(want) == len(got)
    assert {c["m"] for c in inputs} == set(range(len(plan)))  # every message
    for case, w, g in zip(inputs, want, got, strict=True):
        assert g == w, plan[case["m"]][rt.M_NAME]
    # the cases are not trivial: good and bad CRCs, out-of-range values, saturation
    assert {w["crc"][2] for w in want} == {True, False}
    assert any(w["bad"][0] for w in want) and any(w["limited"][0] >= 0 for w in want)
    assert any(w["limited"][0] == -1 for w in want)
