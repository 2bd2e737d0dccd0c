"""Co-Win: joint vehicle detection and instance segmentation in LiDAR point clouds, in BEV.

``cowin.load(checkpoint)`` returns a `cowin.inference.api.Predictor`; it is imported on first use,
so ``import cowin`` (and ``cowin --help``) does not import torch.
"""

from typing import Any

__version__ = "0.1.0.dev0"
__all__ = ["Predictor", "ScanDetections", "load"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from cowin.inference import api

        return getattr(api, name)
    raise AttributeError(f"module 'cowin' has no attribute {name!r}")
