"""The ``.pyz`` firmware bundle (``fourwics firmware build``) reproduces the frozen
frame-level golden vectors byte for byte with ``--replay-inputs`` (no bus). The wheel
ECU has no bundle (the plant hosts it), so its file is checked by CPython only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_py.comm.keys import development_keys
from hil.deploy.build import build_bundle
from hil.sim.golden import GOLDEN_DIR

pytestmark = [pytest.mark.process]


@pytest.mark.parametrize("node", ("center", "local_fr", "local_rl", "centralized"))
def test_bundle_replays_the_golden_file(tmp_path: Path, node: str) -> None:
    golden = GOLDEN_DIR / f"{node}.jsonl"
    bundle = build_bundle(node, tmp_path, keys=development_keys()).path
    out = tmp_path / "outputs.jsonl"
    res = subprocess.run([sys.executable, str(bundle), "--replay-inputs", str(golden),
                          "--outputs", str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    want = [json.loads(line)["outputs"] for line in golden.open()]
    got = [json.loads(line) for line in out.open()]
    assert len(got) == len(want) >= 2000
    bad = [i for i, (g, w) in enumerate(zip(got, want, strict=True)) if g != w]
    assert bad == [], f"{node}: {len(bad)} lines differ, first {bad[:5]}"


def test_bad_replay_input_is_one_line(tmp_path: Path) -> None:
    bundle = build_bundle("local_fr", tmp_path, keys=development_keys()).path
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"t_ns": 0, "frames": [{"id": 144}]}\n')
    res = subprocess.run([sys.executable, str(bundle), "--replay-inputs", str(bad)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "replay" in res.stderr
