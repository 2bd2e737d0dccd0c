"""Point-cloud encoders: voxelisation (`voxelize`) and the AFN encoder of Co-Win (§3.1, `afn`)."""

from cowin.encoder.afn import AfnConfig, AfnEncoder
from cowin.encoder.voxelize import (
    VOXEL_FEATURES,
    Voxels,
    linear_index,
    roi_mask,
    scatter_to_bev,
    scatter_to_plane,
    unravel_index,
    voxel_centres,
    voxel_grid_shape,
    voxelize,
)

__all__ = [
    "VOXEL_FEATURES",
    "AfnConfig",
    "AfnEncoder",
    "Voxels",
    "linear_index",
    "roi_mask",
    "scatter_to_bev",
    "scatter_to_plane",
    "unravel_index",
    "voxel_centres",
    "voxel_grid_shape",
    "voxelize",
]
