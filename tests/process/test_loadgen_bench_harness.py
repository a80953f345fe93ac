"""The HIL benchmark harness at tiny sizes (a load generator process and the logger)."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.process


def test_bench_harness_smoke(tmp_path) -> None:  # noqa: ANN001 - pytest fixture
    """Tiny sizes: the harness runs and its frame accounting adds up (no speed target)."""
    from hil.bench.hil import LARGE_LOG_FORMATS, analyze_big_log, logger_throughput

    r = logger_throughput(400.0, 0.5, logger="inprocess", rcvbuf=1 << 20)
    assert r["frames_sent"] == 200
    assert 0 <= r["frames_logged"] <= r["frames_sent"]
    assert r["lost"] == r["frames_sent"] - r["frames_logged"]
    a = analyze_big_log(2000, directory=tmp_path)
    assert set(a["formats"]) == set(LARGE_LOG_FORMATS)
    for fmt, f in a["formats"].items():  # every format analysed to the same frame count
        assert f["frames_analysed"] == 2000, fmt
        assert 0 < f["peak_rss_mib"] < 4096 and f["analyze_cpu_s"] > 0, fmt
