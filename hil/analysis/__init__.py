"""Offline and log-based analysis: ride metrics, timing, chains, schedule slots, faults, stats."""
