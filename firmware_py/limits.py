"""The actuator force limiter (pure; no codec, so the controllers can use it alone)."""

from __future__ import annotations


def limit_force(u: float, last: float, force_max_N: float, step_max_N: float  # noqa: N803
                ) -> tuple[float, bool]:
    """Clip ``u`` to ``last +/- step_max_N`` (rate) and ``+/- force_max_N``; flag saturation.

    The one actuator force limiter: the local ECU's gate and the centralized controller
    use it (N; ``step_max_N`` = rate limit (N/s) times the cycle time).
    """
    v = min(max(u, last - step_max_N), last + step_max_N)
    v = min(max(v, -force_max_N), force_max_N)
    return v, v != u
