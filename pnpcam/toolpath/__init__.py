"""Toolpaths: each planned move as clearance-plane operations in work coordinates (mm)."""
