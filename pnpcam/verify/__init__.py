"""Dry-run verification: read G-code as the firmware would and simulate it on the voxel world."""
