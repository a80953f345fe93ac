"""Fault injection for HIL runs: spec grammar, pure fault engine, bus wrapper, rogue nodes."""
