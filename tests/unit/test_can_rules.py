"""Rule: CAN frame bytes are packed only by the codec: firmware_py/comm/codec.py, e2e.py,
the compiled plan it runs on (plan.py, plan_build.py) and its MAC step (auth.py with
secoc.py)."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCANNED = ("firmware_py", "plant_sim", "hil")
ALLOWED = {Path("firmware_py/comm/codec.py"), Path("firmware_py/comm/e2e.py"),
           Path("firmware_py/comm/plan.py"), Path("firmware_py/comm/plan_build.py"),
           # the codec's MAC step (fills and checks the MAC bytes the DBC places) and its
           # HMAC-SHA256 arithmetic
           Path("firmware_py/comm/auth.py"), Path("firmware_py/comm/secoc.py"),
           # the same codec for the MicroPython build (counters and MAC step over the plan)
           Path("firmware_py/frame_core.py")}
# Reviewed exemptions: files that pack bytes that are not CAN frames (reason required).
EXEMPT: dict[Path, str] = {
    Path("hil/mcap_log/records.py"): "MCAP container record framing (opcode/length/u64 times)",
    Path("hil/mcap_log/reader.py"): "column store of logged payload bytes read back from MCAP",
    Path("hil/sim/golden.py"): "fault injection into codec-built frames for the golden vectors "
                               "(a flipped MAC bit; the CRC redone with the codec's e2e_crc)",
    Path("hil/can/udp_stamped.py"): "socket options (hop limit, group membership) and the kernel's "
                                "struct timespec receive stamp; the frames go through "
                                "python-can's udp_multicast pack/unpack",
}

# Ways to build or take apart frame bytes by hand.
FORBIDDEN = [
    re.compile(r"^[ \t]*(import\s+struct\b|from\s+struct\s+import)", re.M),
    re.compile(r"\bstruct\.(pack|unpack|pack_into|unpack_from|Struct|iter_unpack)\b"),
    re.compile(r"\.to_bytes\("),
    re.compile(r"\bint\.from_bytes\(|\.from_bytes\("),
    re.compile(r"\bbytearray\("),
    re.compile(r"\bbytes\(\s*\["),
    re.compile(r"^[ \t]*(import\s+bitstruct\b|from\s+bitstruct\b)", re.M),
    re.compile(r"\bdata\s*=\s*\[\s*(0x|\d)"),  # can.Message(data=[0x12, ...])
]


def violations(
    root: Path, dirs: tuple[str, ...] = SCANNED, allowed: set[Path] = ALLOWED | set(EXEMPT)
) -> list[str]:
    """``path:line: text`` of every forbidden construct under ``root/dirs``."""
    found = []
    for top in dirs:
        for path in sorted((root / top).rglob("*.py")):
            rel = path.relative_to(root)
            if rel in allowed:
                continue
            text = path.read_text(encoding="utf-8")
            for pattern in FORBIDDEN:
                for m in pattern.finditer(text):
                    line = text.count("\n", 0, m.start()) + 1
                    found.append(f"{rel}:{line}: {text.splitlines()[line - 1].strip()}")
    return found


def test_no_hand_packing_outside_codec() -> None:
    found = violations(REPO)
    assert not found, "pack CAN frames with firmware_py.comm.codec only:\n" + "\n".join(found)


def test_rule_detects_violations(tmp_path: Path) -> None:
    pkg = tmp_path / "hil"
    pkg.mkdir()
    (pkg / "bad.py").write_text(
        "import struct\n"
        "x = struct.pack('<h', 5)\n"
        "y = (5).to_bytes(2, 'little')\n"
        "z = bytearray(8)\n"
        "w = int.from_bytes(b'ab', 'little')\n"
        "msg = dict(data=[0x01, 2])\n"
    )
    (pkg / "ok.py").write_text("data = encode('LocalCmd_FR', {})\nbytes(data)\n")
    found = violations(tmp_path, ("hil",), set())
    assert len(found) == 6 and all(f.startswith("hil/bad.py") for f in found)
    # The allowlist exempts exactly the listed files.
    assert violations(tmp_path, ("hil",), {Path("hil/bad.py")}) == []


def test_allowed_and_exempt_files_exist() -> None:
    # A stale entry would silently exempt a future file of the same name.
    for rel in ALLOWED | set(EXEMPT):
        assert (REPO / rel).is_file(), rel
    assert all(reason for reason in EXEMPT.values())
