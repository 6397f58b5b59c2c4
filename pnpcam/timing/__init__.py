"""Jerk-limited timing of toolpaths with ruckig (community edition, state-to-state)."""
