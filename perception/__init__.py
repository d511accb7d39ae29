"""RGB-D perception for long-term SLAM: point clouds, supervoxel segmentation, VFH, matching, scoring.

This package does not import PyBullet or ``lt_env``: it runs on logged or real data as well.
"""

from pathlib import Path

from perception.kernel_cache import drop_stale_kernel_caches

# numba's caches go stale across modules (a kernel inlines others' code): see perception.kernel_cache
drop_stale_kernel_caches(Path(__file__).resolve().parent)
