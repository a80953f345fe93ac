"""Offline and log-based analysis: ride metrics, timing, reports."""
