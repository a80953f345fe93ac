"""firmware_py stays portable: no host-only imports, no I/O, no clocks in control code.

Every module under firmware_py is parsed (ast) and checked for forbidden imports and
I/O calls. The exceptions are listed below with the reason each one is acceptable;
an exception that no longer matches anything fails too, so the list stays honest.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware_py"
FORBIDDEN_IMPORTS = ("plant_sim", "hil", "design", "scipy", "control", "matplotlib", "numpy",
                     "time", "socket", "can")
IO_CALLS = ("open", "print", "input")  # builtins
IO_METHODS = ("read_text", "write_text", "read_bytes", "write_bytes", "load_file", "sendto",
              "recv", "send")

# (module path, finding) -> why it is allowed
ALLOWED: dict[tuple[str, str], str] = {
    ("firmware_py/comm/codec.py", "call load_file"):
        "cantools reads the DBC schema once per path (cached) when the codec is built: "
        "start-up configuration, not I/O in a step function",
    ("firmware_py/comm/codec.py", "call read_bytes"):
        "the same DBC's bytes, once per path, for the compiled-DBC cache's key (its "
        "SHA-256), from package data inside a zip archive (a firmware bundle) too",
    ("firmware_py/comm/dbc_cache.py", "call open"):
        "the compiled-DBC cache, read once per process when the codec is built (host "
        "only, never from a step function)",
    ("firmware_py/calibration.py", "call read_text"):
        "load_calibration reads the calibration JSON once at start-up (like parameters in "
        "flash); the controllers receive frozen calibration objects and never call it",
    ("firmware_py/comm/nvstate.py", "call read_text"):
        "the node's non-volatile SecOC state file (its runner asks for it)",
    ("firmware_py/comm/keys.py", "call read_text"):
        "load_keys reads the SecOC key file once at start-up (keys provisioned in flash); "
        "the codec gets a frozen KeyRing and never calls it",
}


def _modules() -> list[Path]:
    return sorted(FIRMWARE.rglob("*.py"))


def _findings(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""] if node.level == 0 else []
        else:
            names = []
        for name in names:
            top = name.split(".")[0]
            if top in FORBIDDEN_IMPORTS:
                out.append(f"import {top}")
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in IO_CALLS:
                out.append(f"call {f.id}")
            elif isinstance(f, ast.Attribute) and f.attr in IO_METHODS:
                out.append(f"call {f.attr}")
    return out


def test_every_firmware_module_is_parsed() -> None:
    rel = {p.relative_to(ROOT).as_posix() for p in _modules()}
    assert {"firmware_py/controllers/center_layer.py", "firmware_py/lti.py",
            "firmware_py/comm/codec.py"} <= rel


def test_no_forbidden_imports_or_io_outside_the_listed_exceptions() -> None:
    bad = []
    used = set()
    for path in _modules():
        rel = path.relative_to(ROOT).as_posix()
        for finding in _findings(path):
            key = (rel, finding)
            if key in ALLOWED:
                used.add(key)
            else:
                bad.append(f"{rel}: {finding}")
    assert bad == [], "firmware purity violations:\n" + "\n".join(bad)
    assert used == set(ALLOWED), f"stale exceptions: {sorted(set(ALLOWED) - used)}"


def test_detector_catches_violations(tmp_path: Path) -> None:
    sample = tmp_path / "bad.py"
    sample.write_text("import numpy as np\nfrom time import perf_counter\nimport can.interface\n"
                      "from .x import y\nprint(1)\nopen('f')\nPath('p').write_text('x')\n")
    assert _findings(sample) == ["import numpy", "import time", "import can", "call print",
                                 "call open", "call write_text"]


def test_cantools_is_not_mistaken_for_can(tmp_path: Path) -> None:
    sample = tmp_path / "ok.py"
    sample.write_text("import cantools\nimport math\n")
    assert _findings(sample) == []


def test_importing_the_controllers_loads_no_forbidden_package() -> None:
    code = (
        "import json, sys\n"
        "before = set(sys.modules)\n"
        "import firmware_py.controllers.center_layer\n"
        "import firmware_py.controllers.local_layer\n"
        "import firmware_py.controllers.centralized\n"
        "new = sorted(set(sys.modules) - before)\n"
        "print(json.dumps(new))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, check=True)
    new = json.loads(proc.stdout)
    assert "firmware_py.controllers.center_layer" in new
    # ``time`` is preloaded by the interpreter itself, so only new imports are meaningful;
    # the AST check above covers ``import time`` in the source.
    bad = [m for m in new if m.split(".")[0] in FORBIDDEN_IMPORTS + ("cantools", "slycot")]
    assert bad == []


def test_ecu_applications_are_parsed_and_use_no_dataclasses() -> None:
    """The ECU applications are meant for MicroPython too: no dataclasses there."""
    ecu = sorted((FIRMWARE / "ecu").glob("*.py"))
    assert {p.name for p in ecu} >= {"center.py", "local.py", "wheel.py", "centralized.py"}
    for path in ecu:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "dataclasses":
                raise AssertionError(f"{path.relative_to(ROOT)} imports dataclasses")
            if isinstance(node, ast.Import):
                assert "dataclasses" not in [a.name for a in node.names], path
