"""RGB-D perception for long-term SLAM: point clouds, supervoxel segmentation, VFH, matching, scoring.

This package does not import PyBullet or ``lt_env``: it runs on logged or real data as well.
"""
