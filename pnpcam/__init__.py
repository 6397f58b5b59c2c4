"""pnpcam: pick-and-place CAM for rasterized 3D structures.

Pipeline (each stage a pure function, see ``docs/algorithms.md``)::

    mesh/voxel file --load--> VoxelGrid --align/classify--> Scene --plan--> Plan
      --toolpath--> Toolpath --timing--> TimedToolpath --post--> G-code text
      --verify--> Report              (and the serial streamer sends G-code)
"""

__version__ = "0.3.0"
