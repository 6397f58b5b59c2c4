"""pnpcam: pick-and-place CAM for rasterized 3D structures.

Pipeline (each stage a pure function, see ``docs/algorithms.md``)::

    mesh/voxel file --load--> VoxelGrid --align/classify--> Scene --plan--> Plan
      --toolpath--> Toolpath --timing--> Timing --post--> Program (G-code text)
      --verify--> Report              (and the serial streamer sends G-code)

The stages, their modules and the data each passes on: ``docs/architecture.md``.
"""

__version__ = "0.5.0"
