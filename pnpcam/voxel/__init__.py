"""Voxel structures: the occupancy grid, rasterization of meshes and voxel-file readers."""

from pnpcam.voxel.grid import VoxelGrid

__all__ = ["VoxelGrid"]
