"""The architecture boundaries in pyproject.toml ([tool.importlinter]) hold: lint-imports
checks every import chain of the tree against them (firmware and plant independent,
nothing below the CLI imports it, the runtime and nodes below sim/reports/bench, the
deploy package only on firmware, can and runtime)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_every_import_contract_is_kept() -> None:
    lint = Path(sys.executable).parent / "lint-imports"  # the dev extra installs it
    assert lint.is_file(), "import-linter is missing: pip install -e '.[dev]'"
    proc = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    n = len(contracts["contracts"])
    assert n >= 7 and f"Contracts: {n} kept, 0 broken." in proc.stdout
