"""Pytest glue for ``vcan``-marked tests (imported by tests only; needs pytest)."""

from __future__ import annotations

import pytest

from hil.vm import probe


def require_vcan(name: str = "vcan0") -> str:
    """Return ``name`` if that SocketCAN interface is up; otherwise fail the test.

    A test selected with ``-m vcan`` must not pass silently without vcan: it fails with a
    clear message, unless ``FOURWICS_ALLOW_NO_VCAN=1`` turns the failure into a skip.
    """
    if probe.vcan_available(name):
        return name
    message = probe.missing_vcan_message(name)
    if probe.allow_no_vcan():
        pytest.skip(message)
    pytest.fail(message, pytrace=False)
