"""Pictures of structures and plans (isometric voxel views, the paper's Fig. 10 stage sheet).

Needs Pillow (``pip install "pnpcam[preview]"``): it draws the polygons and writes the PNG.
"""
