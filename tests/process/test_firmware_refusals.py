"""A firmware bundle refuses to start (exit 2, one line on stderr) when it is not what its
manifest says, is for another vehicle, or another node already sends its IDs."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from firmware_py.comm.codec import get_database
from firmware_py.comm.keys import development_keys, load_keys
from hil.deploy.build import build_bundle
from hil.deploy.manifest import CALIBRATION_NAME, DBC_NAME, MANIFEST_NAME

pytestmark = [pytest.mark.process]


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_bundle("local_fr", tmp_path_factory.mktemp("bundle"),
                        keys=development_keys()).path


def _rewrite(src: Path, dst: Path, name: str, data: bytes) -> Path:
    """A copy of bundle ``src`` with member ``name`` replaced by ``data``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, data if item.filename == name else zin.read(item))
    return dst


def _run(bundle: Path, *args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(bundle), "--bus", "virtual:refusals", *args],
                          capture_output=True, text=True, timeout=timeout)


def _refused(res: subprocess.CompletedProcess[str], *words: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("local_fr: refused to start: ")
    for w in words:
        assert w in lines[0]


def test_a_changed_dbc_is_refused(bundle: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(bundle) as z:
        dbc = z.read(DBC_NAME)
    changed = dbc.replace(b"GenMsgCycleTime", b"GenMsgCycleTime", 1) + b"\n"
    bad = _rewrite(bundle, tmp_path / "bad.pyz", DBC_NAME, changed)
    _refused(_run(bad), "DBC", "manifest hash")


def test_a_changed_calibration_is_refused(bundle: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(bundle) as z:
        cal = json.loads(z.read(CALIBRATION_NAME))
    cal["limits"]["force_max_N"] = 1e5
    bad = _rewrite(bundle, tmp_path / "bad.pyz", CALIBRATION_NAME, json.dumps(cal).encode())
    _refused(_run(bad), "calibration", "manifest hash")
    # the manifest check (--manifest) says the same
    _refused(_run(bad, "--manifest"), "calibration")


def test_a_changed_code_file_is_refused(bundle: Path, tmp_path: Path) -> None:
    name = "firmware_py/ecu/local.py"
    with zipfile.ZipFile(bundle) as z:
        src = z.read(name)
    bad = _rewrite(bundle, tmp_path / "bad.pyz", name, src + b"\n# patched\n")
    _refused(_run(bad), name, "manifest hash")


def test_a_calibration_for_another_vehicle_is_refused(bundle: Path, tmp_path: Path) -> None:
    # the target names its vehicle: not the one the bundle was built for
    _refused(_run(bundle, "--vehicle", "0" * 64), "vehicle")
    # the manifest (not hashed itself) claims another vehicle than the calibration's
    with zipfile.ZipFile(bundle) as z:
        manifest = json.loads(z.read(MANIFEST_NAME))
    manifest["vehicle_fingerprint"] = "f" * 64
    bad = _rewrite(bundle, tmp_path / "bad.pyz", MANIFEST_NAME, json.dumps(manifest).encode())
    _refused(_run(bad), "designed for vehicle", "paper")


def test_build_refuses_a_calibration_for_another_vehicle(tmp_path: Path) -> None:
    # the shipped calibration is for the paper car, not the paper car with four occupants
    res = subprocess.run([sys.executable, "-m", "hil.cli", "firmware", "build", "--node",
                          "local_fr", "--params", "paper-loaded", "--development-keys", "--out",
                          str(tmp_path / "b")],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "designed for vehicle" in res.stderr
    assert not (tmp_path / "b" / "local_fr.pyz").exists()


def test_a_bus_already_carrying_its_ids_is_refused(bundle: Path, tmp_path: Path) -> None:
    """A stand-in sender of Status_LOCAL_FR on a udp_multicast bus (the bundle, a process,
    cannot share a python-can virtual bus)."""
    import can

    from hil.can.bus import DEFAULT_UDP_IPV4_GROUP, open_bus, udp_spec
    from hil.harness.orchestrator import pick_udp_port

    spec = udp_spec(pick_udp_port(), DEFAULT_UDP_IPV4_GROUP)
    fid = get_database().spec("Status_LOCAL_FR").frame_id
    proc = subprocess.Popen([sys.executable, str(bundle), "--bus", spec, "--listen-s", "3"],
                            stderr=subprocess.PIPE, text=True)
    with open_bus(spec) as bus:
        time.sleep(1.0)  # the bundle is listening by now (3 s window)
        for _ in range(40):
            if proc.poll() is not None:
                break
            bus.send(can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False))
            time.sleep(0.1)
    _, err = proc.communicate(timeout=10)
    _refused(subprocess.CompletedProcess(proc.args, proc.returncode, "", err),
             "another node already sends Status_LOCAL_FR")


def _with_keys(src: Path, dst: Path, data: dict) -> Path:
    """A copy of ``src`` whose keys.json is ``data``, the manifest hash updated to match
    (a bundle provisioned with bad keys, not a tampered one)."""
    from hil.deploy.manifest import KEYS_NAME, sha256

    raw = json.dumps(data).encode()
    with zipfile.ZipFile(src) as z:
        manifest = json.loads(z.read(MANIFEST_NAME))
    manifest["parts"][KEYS_NAME] = sha256(raw)
    tmp = _rewrite(src, dst.with_suffix(".tmp"), KEYS_NAME, raw)
    return _rewrite(tmp, dst, MANIFEST_NAME, json.dumps(manifest).encode())


def test_a_missing_or_wrong_key_is_refused(bundle: Path, tmp_path: Path) -> None:
    from hil.deploy.manifest import KEYS_NAME

    with zipfile.ZipFile(bundle) as z:
        keys = json.loads(z.read(KEYS_NAME))
        manifest = json.loads(z.read(MANIFEST_NAME))
    assert manifest["keys"]["name"] == "development"  # built with the development keys
    assert manifest["keys"]["development"] is True
    assert manifest["keys"]["pairs"] == ["BODY->LOCAL_FR", "CENTER->LOCAL_FR",
                                         "LOCAL_FR->WHEEL_FR", "WHEEL_FR->LOCAL_FR"]
    assert {e["sender"] + "->" + e["receiver"] for e in keys["keys"]} == set(
        manifest["keys"]["pairs"])  # only this node's pairs are provisioned
    missing = {**keys, "keys": [e for e in keys["keys"] if e["receiver"] == "LOCAL_FR"]}
    _refused(_run(_with_keys(bundle, tmp_path / "a.pyz", missing)), "keys",
             "no key for LOCAL_FR->WHEEL_FR")
    wrong = json.loads(json.dumps(keys))
    wrong["keys"][0]["key"] = "00" * 16
    _refused(_run(_with_keys(bundle, tmp_path / "b.pyz", wrong)), "keys", "wrong key")


def test_build_provisions_the_key_file_and_refuses_a_bad_one(tmp_path: Path) -> None:
    from firmware_py.comm.keys import random_key_data
    from hil.deploy.manifest import KEYS_NAME

    data = random_key_data("car 7")
    (tmp_path / "k.json").write_text(json.dumps(data))
    built = build_bundle("local_fr", tmp_path / "ok", keys=load_keys(tmp_path / "k.json"))
    with zipfile.ZipFile(built.path) as z:
        provisioned = json.loads(z.read(KEYS_NAME))
    assert provisioned["name"] == "car 7" and built.manifest["keys"]["name"] == "car 7"
    mine = [e for e in data["keys"] if "LOCAL_FR" in (e["sender"], e["receiver"])]
    assert sorted(provisioned["keys"], key=str) == sorted(mine, key=str)
    data["keys"][0]["kcv"] = "123456"
    (tmp_path / "bad.json").write_text(json.dumps(data))
    res = subprocess.run([sys.executable, "-m", "hil.cli", "firmware", "build", "--node",
                          "local_fr", "--keys", str(tmp_path / "bad.json"), "--out",
                          str(tmp_path / "b")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "wrong key" in res.stderr, res.stderr
    res = subprocess.run([sys.executable, "-m", "hil.cli", "firmware", "build", "--node",
                          "local_fr", "--out", str(tmp_path / "c")], capture_output=True,
                         text=True, timeout=60)  # no keys at all: refused, one line
    assert res.returncode == 2 and "a bundle needs its keys" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "c").exists()
    assert len(res.stderr.strip().splitlines()) == 1
