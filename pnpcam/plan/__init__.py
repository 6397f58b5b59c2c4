"""Planning: alignment, classification with stock, the cost of Eq. 1, the physical model and
the paper's four strategies (GOS, LOS, GSS, RSS)."""
