"""Shared fixtures."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable

import pytest

# the tests' processes keep their compiled DBCs in a cache of their own, not the user's
_CACHE = None if "FOURWICS_CACHE_DIR" in os.environ else tempfile.mkdtemp(
    prefix="fourwics-test-cache-")
if _CACHE is not None:
    os.environ["FOURWICS_CACHE_DIR"] = _CACHE

import hil.harness.orchestrator as orch  # noqa: E402 - after the cache is set


def pytest_unconfigure(config: pytest.Config) -> None:
    if _CACHE is not None:
        shutil.rmtree(_CACHE, ignore_errors=True)

# capabilities a run must have (comma-separated, e.g. "micropython,dask,gcc"; .ci/run sets
# them): a test that needs a listed one fails when it is missing instead of skipping
REQUIRE_ENV = "FOURWICS_REQUIRE"


@pytest.fixture
def require() -> Callable[[str, str | None], None]:
    """``require(capability, missing)``: ``missing`` (why the capability is not here, None
    when it is) skips the test, or fails it when :data:`REQUIRE_ENV` lists the capability."""
    def check(capability: str, missing: str | None) -> None:
        if missing is None:
            return
        wanted = {c.strip() for c in os.environ.get(REQUIRE_ENV, "").split(",")}
        if capability in wanted:
            pytest.fail(f"{capability} must run here ({REQUIRE_ENV}) but: {missing}",
                        pytrace=False)
        pytest.skip(missing)

    return check


@pytest.fixture
def no_processes(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Fail a test that starts a node process; the names it tried to start."""
    started: list[str] = []

    def refuse(name: str, *args: object, **kwargs: object) -> None:
        started.append(name)
        raise AssertionError(f"process {name} started despite bad input")

    monkeypatch.setattr(orch, "start_child", refuse)
    return started
