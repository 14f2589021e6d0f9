"""Targets the tracker drives: the wheel-level simulator and real robots."""
