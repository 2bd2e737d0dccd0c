"""Pictures and summaries of frames for people (``cowin inspect``); nothing here feeds the model."""

from cowin.viz.bev import render_bev
from cowin.viz.summary import FrameSummary, InstanceSummary, instance_mask_cells, summarize_frame

__all__ = [
    "FrameSummary",
    "InstanceSummary",
    "instance_mask_cells",
    "render_bev",
    "summarize_frame",
]
