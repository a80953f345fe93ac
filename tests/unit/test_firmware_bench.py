"""``fourwics firmware bench`` figures on a few cycles (loose bounds: timing is noisy)."""

from __future__ import annotations

from hil.bench.firmware import peak_memory, step_times


def test_step_times_one_per_cycle_and_positive() -> None:
    for name in ("local_fr", "center", "centralized"):
        t = step_times(name, 50)
        assert len(t) == 50 and all(v > 0 for v in t)
        assert sorted(t)[25] < 20_000_000  # a median under 20 ms: one control period


def test_peak_memory_of_stepping_is_small() -> None:
    m = peak_memory("local_fr")
    assert 0 < m["build_peak_bytes"] < 50_000_000
    assert 0 <= m["step_peak_bytes"] < 5_000_000
