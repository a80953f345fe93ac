"""The manifest of a firmware bundle: what is inside, with the SHA-256 of every part.

``MANIFEST.json`` at the archive root: ``node``, ``dbc_node``, ``versions`` (fourwics,
the Python that built it and the runtime packages it was tested with), ``git_commit``,
``calibration`` (id, kind, vehicle, sha256), ``dbc`` (sha256), ``vehicle_fingerprint``
(the vehicle the bundle is for) and ``parts`` (archive path -> sha256 of every file but
the manifest itself).
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path
from typing import Any

MANIFEST_NAME = "MANIFEST.json"
CALIBRATION_NAME = "calibration.json"
KEYS_NAME = "keys.json"  # the node's SecOC pair keys (fourwics-keys format)
DBC_NAME = "dbc/fourwics.dbc"
FORMAT = "fourwics-firmware-bundle"
FORMAT_VERSION = 1


class BundleError(ValueError):
    """A bundle that is not what its manifest says (one-line message)."""


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_manifest(archive: str | Path) -> dict[str, Any]:
    """The manifest of ``archive`` (BundleError if it has none or it is malformed)."""
    try:
        with zipfile.ZipFile(archive) as z:
            data = json.loads(z.read(MANIFEST_NAME))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise BundleError(f"{archive}: no readable {MANIFEST_NAME} ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise BundleError(f"{archive}: {MANIFEST_NAME} is not a {FORMAT} manifest")
    return data


def verify(archive: str | Path) -> dict[str, Any]:
    """Check every part of ``archive`` against its manifest; the manifest, or BundleError
    naming the first part that differs (DBC and calibration first), is missing or extra."""
    manifest = read_manifest(archive)
    parts: dict[str, str] = manifest.get("parts", {})
    with zipfile.ZipFile(archive) as z:
        names = set(z.namelist()) - {MANIFEST_NAME}
        expect = {DBC_NAME: manifest.get("dbc", {}).get("sha256"),
                  CALIBRATION_NAME: manifest.get("calibration", {}).get("sha256")}
        for name, digest in expect.items():
            if name not in names:
                raise BundleError(f"bundle lacks its {name}")
            if sha256(z.read(name)) != digest or parts.get(name) != digest:
                what = "DBC" if name == DBC_NAME else "calibration"
                raise BundleError(f"{what} {name} does not match the manifest hash "
                                  f"(sha256 {str(digest)[:12]}...); rebuild the bundle")
        extra = sorted(names - set(parts))
        if extra:
            raise BundleError(f"bundle holds files not in its manifest: {', '.join(extra[:3])}")
        for name in sorted(parts):
            if name not in names:
                raise BundleError(f"bundle lacks {name} listed in its manifest")
            if sha256(z.read(name)) != parts[name]:
                raise BundleError(f"{name} does not match the manifest hash; rebuild the bundle")
    return manifest
