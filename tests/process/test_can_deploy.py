"""Deploy check: cantools-generated C code agrees with the Python codec.

``cantools generate_c_source --use-round dbc/fourwics.dbc`` is compiled with gcc
(-Wall -Wextra -Werror) into a shared library together with a small shim (raw-array
wrappers for every message plus the E2E CRC in C); random frames from the Python codec
are then unpacked/packed in C through ctypes and compared byte for byte.
"""

from __future__ import annotations

import ctypes
import random
import shutil
import subprocess
import sys

import pytest
from cantools.database.can.c_source import camel_to_snake_case

from firmware_py.comm import codec
from firmware_py.comm.codec import RxCounters, TxCounters, decode, encode

GCC = shutil.which("gcc")


@pytest.fixture(autouse=True)
def _gcc(require) -> None:  # noqa: ANN001 - skipped without gcc, failed where it is required
    require("gcc", None if GCC else "gcc not found: cannot compile the C codec")


DB = codec.get_database()
SHIM_CRC = r"""
uint8_t shim_e2e_crc(uint16_t data_id, const uint8_t *p, int n, int crc_index) {
    uint8_t crc = 0xFF;
    uint8_t id[2] = {(uint8_t)(data_id & 0xFF), (uint8_t)(data_id >> 8)};
    for (int k = 0; k < 2 + n; k++) {
        if (k >= 2 && k - 2 == crc_index) continue;
        crc ^= k < 2 ? id[k] : p[k - 2];
        for (int b = 0; b < 8; b++)
            crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x1D) : (uint8_t)(crc << 1);
    }
    return crc ^ 0xFF;
}
"""


def _shim_source() -> str:
    lines = ["#include <stdint.h>", '#include "fourwics.h"', SHIM_CRC]
    for spec in DB.messages:
        m = f"fourwics_{camel_to_snake_case(spec.name)}"
        fields = [camel_to_snake_case(s.name) for s in spec.signals]
        pack = [
            f"int shim_{spec.name}_pack(uint8_t *dst, const int64_t *raw) {{",
            f"    struct {m}_t s;",
        ]
        pack += [f"    s.{f} = raw[{i}];" for i, f in enumerate(fields)]
        pack += [f"    return {m}_pack(dst, &s, {spec.dlc});", "}"]
        unpack = [
            f"int shim_{spec.name}_unpack(int64_t *raw, const uint8_t *src) {{",
            f"    struct {m}_t s;",
            f"    int r = {m}_unpack(&s, src, {spec.dlc});",
        ]
        unpack += [f"    raw[{i}] = s.{f};" for i, f in enumerate(fields)]
        unpack += ["    return r;", "}"]
        enc = [
            f"int64_t shim_{spec.name}_{s.name}_encode(double v) "
            f"{{ return (int64_t){m}_{camel_to_snake_case(s.name)}_encode(v); }}"
            for s in spec.signals
        ]
        lines += pack + unpack + enc
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def clib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    out = tmp_path_factory.mktemp("c_codec")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "cantools",
            "generate_c_source",
            "--use-round",
            "-o",
            str(out),
            str(codec.DBC_PATH),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (out / "shim.c").write_text(_shim_source())
    lib = out / "libfourwics.so"
    proc = subprocess.run(
        [
            str(GCC),
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-Wno-unused-parameter",
            "-shared",
            "-fPIC",
            "-I",
            str(out),
            str(out / "fourwics.c"),
            str(out / "shim.c"),
            "-o",
            str(lib),
            "-lm",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return ctypes.CDLL(str(lib))


def _random_values(spec: codec.MessageSpec, rng: random.Random) -> dict[str, float]:
    values: dict[str, float] = {}
    for s in spec.signals:
        if s.name in spec.app_signals:
            if s.scale == 1:
                values[s.name] = rng.randint(int(s.minimum), int(s.maximum))
            else:
                values[s.name] = rng.uniform(s.minimum, s.maximum)
    return values


@pytest.mark.parametrize("spec", DB.messages, ids=lambda s: s.name)
def test_c_matches_python(clib: ctypes.CDLL, spec: codec.MessageSpec) -> None:
    rng = random.Random(spec.frame_id)
    n = len(spec.signals)
    raw_arr = (ctypes.c_int64 * n)()
    buf = (ctypes.c_uint8 * spec.dlc)()
    unpack = getattr(clib, f"shim_{spec.name}_unpack")
    pack = getattr(clib, f"shim_{spec.name}_pack")
    clib.shim_e2e_crc.restype = ctypes.c_uint8
    tx, rx = TxCounters(), RxCounters()
    for _ in range(40):
        values = _random_values(spec, rng)
        frame_id, data = encode(spec.name, values, tx)
        expected_raw = spec.message.decode(data, scaling=False, decode_choices=False)
        # C unpack of the Python frame gives the same raw signal values.
        assert unpack(raw_arr, data) == 0
        assert {s.name: raw_arr[i] for i, s in enumerate(spec.signals)} == expected_raw
        # C pack of those raw values reproduces the frame byte for byte (incl. CRC).
        assert pack(buf, raw_arr) == spec.dlc
        assert bytes(buf) == data
        # C CRC over the frame equals the CRC the Python codec wrote.
        crc = clib.shim_e2e_crc(ctypes.c_uint16(spec.data_id), data, spec.dlc, spec.crc_byte_index)
        assert crc == data[spec.crc_byte_index]
        # C physical -> raw (with --use-round) agrees with the Python scaling.
        for s in spec.signals:
            if s.name in values:
                fn = getattr(clib, f"shim_{spec.name}_{s.name}_encode")
                fn.restype, fn.argtypes = ctypes.c_int64, [ctypes.c_double]
                assert fn(float(values[s.name])) == expected_raw[s.name], s.name
        assert decode(frame_id, bytes(buf), rx).ok
