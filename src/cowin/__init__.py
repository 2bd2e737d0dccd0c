"""Co-Win: joint vehicle detection and instance segmentation in LiDAR point clouds, in BEV."""

__version__ = "0.1.0.dev0"
