"""Toolpaths: each planned move as operations in work coordinates (mm), by the profile's clearance mode
(:mod:`pnpcam.toolpath.generate`, :mod:`pnpcam.toolpath.registry`)."""
