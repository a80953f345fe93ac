"""Benchmarks: controller compute time, online redesign, HIL logger and analysis, sweep, timing."""
