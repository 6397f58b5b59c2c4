"""Pairing and ordering by estimated machine time (the planner's strategies stay cost-based)."""
